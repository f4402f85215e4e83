//! The REST API's and the dashboard's views of the live cell: serialisable types, built from
//! the cell's read-only queries (`server::cell::read`), which copy out what they need under
//! one short lock.
//!
//! The server never knows the true state of the roads, so every `true_*` field is `null`.

use crate::api::convert::link_name;
use crate::api::now_ms;
use crate::model::snap::xy;
use crate::model::{IntersectionId, LinkEstimate, LinkId, Network, Position};
use crate::server::cell::read::VehicleRow;
use crate::server::cell::CellHandle;
use crate::server::cell::TripSummary;
use crate::server::config::CellError;
use serde::Serialize;
use utoipa::ToSchema;

/// A finite number or `null` (JSON has no NaN or infinity).
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The policy answering next hops now.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct PolicyView {
    /// The policy's name (an analytic router's name, or the learned policy's).
    #[schema(example = "aoi-aware")]
    pub name: String,
    /// `analytic` or `learned`.
    #[schema(example = "analytic")]
    pub kind: String,
    /// The learning algorithm of a learned policy (`sac`, `ddpg`), else null.
    pub algorithm: Option<String>,
    /// The policy file on the server, for a learned policy.
    pub file: Option<String>,
    /// SHA-256 of the policy file (hex), for a learned policy.
    pub file_sha256: Option<String>,
    /// The analytic router that answers when the learned policy cannot.
    #[schema(example = "aoi-aware")]
    pub fallback: String,
    /// The RB scheduler run every slot.
    #[schema(example = "round-robin")]
    pub scheduler: String,
    pub note: Option<String>,
    /// When this policy was put in use (ms since the Unix epoch).
    pub loaded_at_ms: i64,
    /// Latency budget of one learned decision, in ms (null for analytic policies).
    pub budget_ms: Option<f64>,
    /// How a learned policy's direction outputs pick the next hop: `residual`,
    /// `residual-aoi-aware:λ` or `argmax` (null for analytic policies).
    #[schema(example = "residual")]
    pub route_decoding: Option<String>,
    /// A residual decoding's guard, `downhill` or `none` (null for analytic and argmax
    /// policies).
    #[schema(example = "none")]
    pub route_guard: Option<String>,
    /// What runs a learned actor: `native-avx2` or `native` (plain Rust, CPU) or `libtorch`
    /// (null for analytic policies).
    #[schema(example = "native-avx2")]
    pub backend: Option<String>,
}

/// The cell at a glance.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct Summary {
    /// The current slot of the server's slot clock.
    pub slot: u64,
    /// Slot length in model time (ms).
    pub slot_ms: f64,
    /// How many times faster than real time the slot clock runs.
    pub time_scale: f64,
    /// Server wall clock when the snapshot was taken (ms since the Unix epoch).
    pub server_time_ms: i64,
    /// Vehicles attached now (the fleet).
    pub vehicles: usize,
    /// Vehicles that reached their destination since start.
    pub arrived: u64,
    /// Mean AoI of the attached vehicles, in slots (0 with none).
    pub mean_aoi_slots: f64,
    /// The same in ms of model time.
    pub mean_aoi_ms: f64,
    /// `(V/N − 1)/2`: the least mean AoI any scheduler can hold with V vehicles and N RBs.
    pub aoi_bound_slots: f64,
    /// RBs of the cell.
    pub rbs: usize,
    /// RBs granted in the current slot over the cell's RBs.
    pub rb_utilisation: f64,
    /// Mean over links of the BS's T̂, in seconds.
    pub mean_estimated_link_travel_time_s: f64,
    /// Mean over links of F̂/Ĉ.
    pub mean_congestion: f64,
    pub trips: TripSummary,
    pub policy: PolicyView,
    pub reports_accepted: u64,
    pub reports_refused: u64,
    pub next_hops: u64,
}

/// One intersection of the network.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct IntersectionView {
    pub id: usize,
    #[schema(example = "r0c0")]
    pub name: String,
    /// East, in metres.
    pub x_m: f64,
    /// North, in metres.
    pub y_m: f64,
}

/// One directed link of the network (static facts only).
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct NetworkLink {
    pub id: usize,
    #[schema(example = "r0c0->r0c1")]
    pub name: String,
    /// The road the link belongs to (a two-way road has two links, a one-way road one).
    pub road: String,
    /// Index of `from` in `intersections`.
    pub from: usize,
    pub to: usize,
    pub length_m: f64,
    pub free_flow_s: f64,
    pub capacity: f64,
}

/// A turn the network forbids: a vehicle arriving on link `from` may not leave its end by
/// link `to` (a SUMO junction without that connection). The BS never routes one.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct BannedTurnView {
    /// Link id (as in `links`) the vehicle arrives on.
    pub from: usize,
    /// Link id it may not take next.
    pub to: usize,
}

/// Where the dashboard draws the base station.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct BaseStationView {
    /// A single cell covers the whole network and has no BS coordinates: the BS is placed at
    /// the centre of the network's bounding box. One cell of a city is at its plan's site.
    pub x_m: f64,
    pub y_m: f64,
}

/// The road network, for drawing the map.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct NetworkView {
    /// The scenario's name.
    pub scenario: String,
    pub intersections: Vec<IntersectionView>,
    pub links: Vec<NetworkLink>,
    /// The turns the network bans, in link order (empty where every turn is allowed).
    pub banned_turns: Vec<BannedTurnView>,
    /// `[min_x, min_y, max_x, max_y]` in metres.
    pub bounds: [f64; 4],
    pub base_station: BaseStationView,
}

/// One directed link as the BS sees it now.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct RoadView {
    /// Link index (also accepted by `/api/v1/roads/{id}`).
    pub id: usize,
    /// `FROM->TO` (intersection names).
    #[schema(example = "r0c0->r0c1")]
    pub name: String,
    pub road: String,
    pub from: String,
    pub to: String,
    pub length_m: f64,
    pub free_flow_s: f64,
    /// Nominal BPR capacity C.
    pub capacity: f64,
    /// F̂: vehicles whose last report places them on the link.
    pub estimated_flow: f64,
    /// Ĉ: the BS's (AoI-noisy) capacity estimate.
    pub estimated_capacity: f64,
    /// T̂ in seconds, for the nominal vehicle.
    pub estimated_travel_time_s: f64,
    /// One standard deviation of T̂ (s).
    pub estimated_travel_time_sd_s: f64,
    /// F̂/Ĉ.
    pub congestion: Option<f64>,
    /// Link AoI: Σ AoI (slots) of the vehicles the BS places on the link.
    pub aoi_sum_slots: f64,
    /// Mean AoI of those vehicles, in seconds (0 with none).
    pub mean_aoi_s: f64,
    /// The true vehicle count: the server never knows it, always null.
    #[schema(value_type = Option<u32>)]
    pub true_flow: Option<u32>,
    /// The true travel time: the server never knows it, always null.
    #[schema(value_type = Option<f64>)]
    pub true_travel_time_s: Option<f64>,
}

/// Every link as the BS sees it now.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct RoadList {
    pub slot: u64,
    pub roads: Vec<RoadView>,
}

/// A position as the BS last received it.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct PositionView {
    /// `at_intersection` or `on_link`.
    #[schema(example = "on_link")]
    pub kind: &'static str,
    /// The intersection's name, when `at_intersection`.
    pub intersection: Option<String>,
    /// The link's `FROM->TO`, when `on_link`.
    pub link: Option<String>,
    /// Metres from the link's start, when `on_link`.
    pub offset_m: Option<f64>,
    /// The position on the map (metres east).
    pub x_m: f64,
    /// The position on the map (metres north).
    pub y_m: f64,
}

/// One attached vehicle as the BS knows it.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct VehicleView {
    #[schema(example = "car-1")]
    pub id: String,
    /// The model's index of this attachment.
    pub index: u32,
    pub origin: String,
    pub destination: String,
    /// The last reported position (the origin until the first report).
    pub position: PositionView,
    /// AoI in slots: slots since the freshest report the BS received.
    pub aoi_slots: u64,
    /// The same in ms of model time.
    pub aoi_ms: f64,
    /// The next intersection the BS last told this vehicle to take.
    pub next_hop: Option<String>,
    /// The last accepted report's sequence number.
    pub last_seq: Option<u64>,
    /// Wall-clock ms since the vehicle was last heard from (any call).
    pub silent_ms: u64,
}

/// A page of vehicles, ordered by id.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct VehiclePage {
    pub vehicles: Vec<VehicleView>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
    /// Vehicles attached when the page was read.
    pub total: usize,
}

fn position_view(net: &Network, p: Position) -> PositionView {
    let (x_m, y_m) = xy(net, p);
    match p {
        Position::At(m) => PositionView {
            kind: "at_intersection",
            intersection: Some(net.intersection(m).name.clone()),
            link: None,
            offset_m: None,
            x_m,
            y_m,
        },
        Position::On { link, offset_m } => PositionView {
            kind: "on_link",
            intersection: None,
            link: Some(link_name(net, link)),
            offset_m: Some(offset_m),
            x_m,
            y_m,
        },
    }
}

fn road_view(net: &Network, l: LinkId, e: &LinkEstimate) -> RoadView {
    let link = net.link(l);
    RoadView {
        id: l.index(),
        name: link_name(net, l),
        road: net.road_name(net.road_of(l)).to_owned(),
        from: net.intersection(link.from).name.clone(),
        to: net.intersection(link.to).name.clone(),
        length_m: link.length_m,
        free_flow_s: link.free_flow_s,
        capacity: link.capacity,
        estimated_flow: e.flow,
        estimated_capacity: e.capacity,
        estimated_travel_time_s: e.travel_time_s,
        estimated_travel_time_sd_s: e.travel_time_std_s,
        congestion: (e.capacity > 0.0).then(|| e.flow / e.capacity),
        aoi_sum_slots: e.aoi_sum_slots,
        mean_aoi_s: e.mean_aoi_s,
        true_flow: None,
        true_travel_time_s: None,
    }
}

impl CellHandle {
    /// The policy in use, with the scheduler.
    pub(super) fn policy_view(&self) -> PolicyView {
        let info = self.policy_info();
        let scheduler = self.scheduler_name();
        PolicyView {
            name: info.name,
            kind: info.kind.to_owned(),
            algorithm: info.algorithm,
            file: info.file,
            file_sha256: info.file_sha256,
            fallback: info.fallback,
            scheduler,
            note: info.note,
            loaded_at_ms: info.loaded_at_ms,
            budget_ms: info.budget_ms,
            route_decoding: info.route_decoding.map(|r| r.to_string()),
            route_guard: info.route_guard.map(|g| g.to_string()),
            backend: info.backend.map(str::to_owned),
        }
    }

    /// The network's static layout.
    pub(super) fn network_view(&self) -> NetworkView {
        let net = self.network();
        let (x0, y0, x1, y1) = net.bounds();
        NetworkView {
            scenario: self.config().scenario.name.clone(),
            intersections: net
                .intersections()
                .iter()
                .enumerate()
                .map(|(id, i)| IntersectionView {
                    id,
                    name: i.name.clone(),
                    x_m: i.x_m,
                    y_m: i.y_m,
                })
                .collect(),
            links: net
                .links()
                .iter()
                .enumerate()
                .map(|(id, l)| {
                    let lid = LinkId::from_index(id);
                    NetworkLink {
                        id,
                        name: link_name(net, lid),
                        road: net.road_name(net.road_of(lid)).to_owned(),
                        from: l.from.index(),
                        to: l.to.index(),
                        length_m: l.length_m,
                        free_flow_s: l.free_flow_s,
                        capacity: l.capacity,
                    }
                })
                .collect(),
            banned_turns: net
                .banned_turns()
                .iter()
                .map(|&(from, to)| BannedTurnView {
                    from: from.index(),
                    to: to.index(),
                })
                .collect(),
            bounds: [x0, y0, x1, y1],
            base_station: match self
                .cluster()
                .and_then(|c| c.config().plan.cell(c.config().cell))
            {
                // One cell of a city: its own site.
                Some(site) => BaseStationView {
                    x_m: site.x_m,
                    y_m: site.y_m,
                },
                None => BaseStationView {
                    x_m: (x0 + x1) / 2.0,
                    y_m: (y0 + y1) / 2.0,
                },
            },
        }
    }

    /// Every link as the BS sees it now.
    pub(super) fn roads_view(&self) -> Result<RoadList, CellError> {
        let mut est = Vec::new();
        let slot = self.estimates_now(&mut est)?;
        let net = self.network();
        let roads = est
            .iter()
            .enumerate()
            .map(|(i, e)| road_view(net, LinkId::from_index(i), e))
            .collect();
        Ok(RoadList { slot, roads })
    }

    /// One link as the BS sees it now.
    pub(super) fn road_view(&self, l: LinkId) -> Result<RoadView, CellError> {
        let e = self.estimate_now(l)?;
        Ok(road_view(self.network(), l, &e))
    }

    /// The summary, with the cell's own trip statistics and counters.
    pub(super) fn summary_view(&self) -> Result<Summary, CellError> {
        let mut est = Vec::new();
        self.estimates_now(&mut est)?;
        let g = self.glance()?;
        let n = est.len().max(1) as f64;
        let cfg = self.config();
        let rbs = self.rbs();
        let m = self.metrics();
        Ok(Summary {
            slot: g.slot,
            slot_ms: cfg.slot_ms,
            time_scale: cfg.time_scale,
            server_time_ms: now_ms(),
            vehicles: g.vehicles,
            arrived: m.trips_ended(crate::store::TripOutcome::Arrived),
            mean_aoi_slots: g.mean_aoi_slots,
            mean_aoi_ms: g.mean_aoi_slots * cfg.slot_ms,
            aoi_bound_slots: finite(crate::model::aoi::aoi_bound_slots(g.vehicles, rbs))
                .unwrap_or(0.0),
            rbs,
            rb_utilisation: g.granted as f64 / rbs.max(1) as f64,
            mean_estimated_link_travel_time_s: est.iter().map(|e| e.travel_time_s).sum::<f64>() / n,
            mean_congestion: est
                .iter()
                .map(|e| {
                    if e.capacity > 0.0 {
                        e.flow / e.capacity
                    } else {
                        0.0
                    }
                })
                .sum::<f64>()
                / n,
            trips: self.trips().summary(),
            policy: self.policy_view(),
            reports_accepted: m.reports_accepted.get(),
            reports_refused: m.reports_refused_total(),
            next_hops: m.next_hops_total(),
        })
    }

    /// Up to `limit` attached vehicles with ids after `after`, in id order, whether more
    /// follow, and how many are attached.
    pub(super) fn vehicles_page(
        &self,
        after: Option<&str>,
        limit: usize,
    ) -> Result<(Vec<VehicleView>, bool, usize), CellError> {
        let (rows, more, total) = self.vehicles_after(after, limit)?;
        let views = rows.into_iter().map(|r| self.vehicle_row_view(r)).collect();
        Ok((views, more, total))
    }

    /// One attached vehicle, if it is attached.
    pub(super) fn vehicle_view(&self, id: &str) -> Result<Option<VehicleView>, CellError> {
        Ok(self.vehicle(id)?.map(|r| self.vehicle_row_view(r)))
    }

    fn vehicle_row_view(&self, r: VehicleRow) -> VehicleView {
        let net = self.network();
        let slot_ms = self.config().slot_ms;
        let name = |m: IntersectionId| net.intersection(m).name.clone();
        VehicleView {
            index: r.index.0,
            origin: name(r.origin),
            destination: name(r.destination),
            position: position_view(net, r.reported),
            aoi_slots: r.aoi_slots,
            aoi_ms: r.aoi_slots as f64 * slot_ms,
            next_hop: r.next_hop.map(name),
            last_seq: r.last_seq,
            silent_ms: r.silent.as_millis() as u64,
            id: r.id,
        }
    }
}
