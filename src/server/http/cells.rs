//! `GET /api/v1/cells`: the city this cell is one of, as this cell knows it.
//!
//! Every cell of the plan with its site, RBs and roads, whether its heartbeat is fresh, how
//! many vehicles it said it serves, and how late its newest estimates arrived here
//! (`server::cluster`). A single-cell server lists itself alone.

use super::problem::{json, ApiResult};
use super::query::Query;
use super::state::AppState;
use crate::server::cluster::CellView;
use axum::extract::{RawQuery, State};
use serde::Serialize;
use utoipa::ToSchema;

/// The answer of `GET /api/v1/cells`.
#[derive(Debug, Serialize, ToSchema)]
pub struct CellList {
    /// This server's cell id (0 for a single cell).
    pub this: u32,
    /// The NATS bucket prefix of the city (null: a single cell, no NATS).
    pub city: Option<String>,
    /// How old a heartbeat may be before its cell counts as dead (s; null: single cell).
    pub ttl_s: Option<f64>,
    pub cells: Vec<CellView>,
    /// The cell that serves each link, by link id (as in `/api/v1/network`).
    pub link_cells: Vec<u32>,
}

#[utoipa::path(
    get,
    path = "/api/v1/cells",
    tag = "cell",
    summary = "The cells of the city",
    description = "Every cell of the city's plan: its BS site, RBs, roads served, liveness \
        (its heartbeat younger than the TTL), the vehicles it reports, and the lag of its \
        newest estimates here. A single-cell server lists only itself.",
    responses(
        (status = 200, description = "The cells, by id", body = CellList),
        (status = 400, description = "A query parameter was given", body = super::problem::Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn cells(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    let here = app.cell.attached();
    let list = match app.cell.cluster() {
        Some(c) => CellList {
            this: c.config().cell,
            city: Some(c.config().name.clone()),
            ttl_s: Some(c.config().ttl.as_secs_f64()),
            cells: c.view(here, app.cell.trips().handovers()),
            link_cells: (0..app.cell.network().num_links())
                .map(|l| c.config().plan.owner(crate::model::LinkId::from_index(l)))
                .collect(),
        },
        None => {
            let net = app.cell.network();
            let (x0, y0, x1, y1) = net.bounds();
            CellList {
                this: 0,
                city: None,
                ttl_s: None,
                cells: vec![CellView {
                    id: 0,
                    x_m: (x0 + x1) / 2.0,
                    y_m: (y0 + y1) / 2.0,
                    rbs: app.cell.rbs(),
                    roads: net.num_roads(),
                    this: true,
                    alive: true,
                    heard_s_ago: None,
                    grpc: None,
                    vehicles: Some(here),
                    handovers: Some(0),
                    estimate_lag_s: None,
                }],
                link_cells: vec![0; net.num_links()],
            }
        }
    };
    Ok(json(&list))
}
