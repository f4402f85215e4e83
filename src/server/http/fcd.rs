//! `GET /api/v1/fcd`: a window of the cell's live picture as SUMO floating car data (issue
//! #26 §4), so SUMO's tools read what a running BS sees.
//!
//! The request opens a recording of the next `seconds` of model time: the response (XML,
//! chunked) starts at once and gets one `<timestep>` every `period_s`, written as the slot
//! that ends it ends, and closes after the window. Each vehicle is the BS's picture of it —
//! its external id, its last *reported* position (not the truth: the server has none) and
//! the speed of that report — in the simulator's encoding ([`crate::sim::fcd::vehicle`]). The
//! recording is a live subscriber of the cell's slot ends, as the dashboard's frames are: it
//! takes a place under the same caps (`max_event_streams`, per address too), and a reader
//! too slow for the slots skips timesteps rather than slowing the cell. A recording ends
//! early, with a well-formed document, when the server shuts down.

use super::problem::{ApiResult, Kind, Problem};
use super::query::Query;
use super::rest::{stream_refused, Peer};
use super::state::AppState;
use crate::server::cell::{CellHandle, WeakCell};
use crate::sim::fcd::{timestep, vehicle, whole_slots, FOOTER, HEADER, TIMESTEP_END};
use axum::body::{Body, Bytes};
use axum::extract::{RawQuery, State};
use axum::http::{header, HeaderValue};
use axum::response::IntoResponse;
use std::convert::Infallible;
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;

/// The longest window one request may record (model seconds).
pub const MAX_WINDOW_S: f64 = 600.0;
/// The window when `seconds` is not given.
pub const DEFAULT_WINDOW_S: f64 = 10.0;
/// The period when `period_s` is not given (rounded to whole slots, at least one).
pub const DEFAULT_PERIOD_S: f64 = 1.0;

/// A window and period, in slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub slots: u64,
    pub period: u64,
}

/// Parses `seconds` and `period_s` against slots of `slot_ms`: a window within
/// (0, [`MAX_WINDOW_S`]], a period of whole slots no longer than the window.
pub fn window(
    seconds: Option<&str>,
    period_s: Option<&str>,
    slot_ms: f64,
) -> Result<Window, Problem> {
    let slot_s = slot_ms / 1000.0;
    let number = |name: &str, v: &str| -> Result<f64, Problem> {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x > 0.0)
            .ok_or_else(|| {
                Problem::invalid(
                    name,
                    format!("{name} must be a positive number of seconds, got {v:?}"),
                )
            })
    };
    let secs = match seconds {
        Some(v) => number("seconds", v)?,
        None => DEFAULT_WINDOW_S,
    };
    if secs > MAX_WINDOW_S {
        return Err(Problem::invalid(
            "seconds",
            format!("seconds must be at most {MAX_WINDOW_S}, got {secs}"),
        ));
    }
    let slots = ((secs / slot_s).ceil() as u64).max(1);
    let period = match period_s {
        Some(v) => {
            let p = number("period_s", v)?;
            let n = whole_slots(p, slot_ms).ok_or_else(|| {
                Problem::invalid(
                    "period_s",
                    format!(
                        "period_s must be a whole number of slots ({slot_ms} ms each), got {p}"
                    ),
                )
            })?;
            if p > secs.max(slot_s) + 1e-9 {
                return Err(Problem::invalid(
                    "period_s",
                    format!("period_s ({p}) is longer than the window ({secs} s)"),
                ));
            }
            n
        }
        // The whole number of slots nearest the default, at least one, at most the window.
        None => ((DEFAULT_PERIOD_S / slot_s).round() as u64).clamp(1, slots),
    };
    Ok(Window { slots, period })
}

#[utoipa::path(
    get,
    path = "/api/v1/fcd",
    tag = "live",
    summary = "Record a window as SUMO floating car data",
    description = "Records the next `seconds` (default 10, at most 600; model time) of the cell \
        as SUMO FCD XML (`fcd_file.xsd`): a `<timestep>` every `period_s` (default 1 s; whole \
        slots) with every attached vehicle at its last reported position (`x`, `y`, and on a \
        link `edge` = `FROM->TO`, `lane`, `pos`, `angle`) and its last report's `speed`. The \
        body streams as the slots end. Shares the live-stream caps with `/api/v1/events`.",
    params(
        ("seconds" = Option<f64>, Query, description = "Window length, model seconds (0 < s ≤ 600; default 10)"),
        ("period_s" = Option<f64>, Query, description = "Seconds between timesteps, whole slots (default 1)"),
    ),
    responses(
        (status = 200, description = "The FCD document, streamed", content_type = "application/xml"),
        (status = 400, description = "A bad parameter, named", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Too many live streams open from this address", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Too many live streams open, or shutting down", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn fcd(
    State(app): State<AppState>,
    Peer(peer): Peer,
    RawQuery(q): RawQuery,
) -> ApiResult {
    let q = Query::parse(q.as_deref(), &["seconds", "period_s"])?;
    let w = window(
        q.get("seconds"),
        q.get("period_s"),
        app.cell.config().slot_ms,
    )?;
    let place = match app.hub.take_place(peer.map(|p| p.ip())) {
        Ok(p) => p,
        Err(r) => return stream_refused(r),
    };
    let Some(slots) = app.cell.subscribe_slots() else {
        return Err(Problem::new(
            Kind::Unavailable,
            "the cell has closed (the server is shutting down)",
        ));
    };
    let (tx, rx) = mpsc::channel::<Result<Bytes, Infallible>>(4);
    let weak = app.cell.downgrade();
    tokio::spawn(async move {
        let _place = place;
        record(weak, slots, w, tx).await;
    });
    let mut r = Body::from_stream(ReceiverStream::new(rx)).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/xml; charset=utf-8"),
    );
    Ok(r)
}

/// Writes the document to `tx`: the header, a timestep every `w.period` slot ends for
/// `w.slots` slots, the footer. Returns early (footer still sent) when the cell closes, and
/// at once when the client goes away.
async fn record(
    weak: WeakCell,
    mut slots: broadcast::Receiver<crate::server::cell::events::SlotEnded>,
    w: Window,
    tx: mpsc::Sender<Result<Bytes, Infallible>>,
) {
    if tx
        .send(Ok(Bytes::from_static(HEADER.as_bytes())))
        .await
        .is_err()
    {
        return;
    }
    let mut first: Option<u64> = None;
    loop {
        let ended = match slots.recv().await {
            Ok(e) => e,
            Err(broadcast::error::RecvError::Lagged(n)) => {
                tracing::debug!(skipped = n, "FCD recording skipped slots");
                continue;
            }
            Err(broadcast::error::RecvError::Closed) => break,
        };
        let start = *first.get_or_insert(ended.slot);
        let k = ended.slot.saturating_sub(start);
        if k >= w.slots {
            break;
        }
        if k % w.period != 0 {
            continue;
        }
        let Some(cell) = weak.upgrade() else { break };
        match timestep_xml(&cell, ended.slot) {
            Ok(buf) => {
                if tx.send(Ok(Bytes::from(buf))).await.is_err() {
                    return;
                }
            }
            Err(e) => {
                tracing::warn!(error = %e, "FCD recording ended early");
                break;
            }
        }
    }
    let _ = tx.send(Ok(Bytes::from_static(FOOTER.as_bytes()))).await;
}

/// One `<timestep>` of every attached vehicle as the cell knows it after `slot`.
fn timestep_xml(cell: &CellHandle, slot: u64) -> Result<Vec<u8>, crate::server::CellError> {
    let (rows, _, _) = cell.vehicles_after(None, usize::MAX)?;
    let net = cell.network();
    let time_s = (slot + 1) as f64 * cell.config().slot_ms / 1000.0;
    let mut buf = Vec::with_capacity(64 + rows.len() * 160);
    let io = |e: std::io::Error| crate::server::CellError::Internal(format!("FCD: {e}"));
    timestep(&mut buf, time_s).map_err(io)?;
    for r in &rows {
        vehicle(&mut buf, net, &r.id, r.reported, Some(r.speed_mps)).map_err(io)?;
    }
    buf.extend_from_slice(TIMESTEP_END.as_bytes());
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_and_period_are_whole_slots_within_the_limits() {
        assert_eq!(
            window(None, None, 100.0).unwrap(),
            Window {
                slots: 100,
                period: 10
            }
        );
        assert_eq!(
            window(Some("2.5"), Some("0.5"), 100.0).unwrap(),
            Window {
                slots: 25,
                period: 5
            }
        );
        // Slots longer than the default period: one slot.
        assert_eq!(
            window(Some("10"), None, 2000.0).unwrap(),
            Window {
                slots: 5,
                period: 1
            }
        );
    }

    #[test]
    fn a_bad_window_or_period_is_refused_naming_the_parameter() {
        for (s, p, name) in [
            (Some("0"), None, "seconds"),
            (Some("-1"), None, "seconds"),
            (Some("nan"), None, "seconds"),
            (Some("601"), None, "seconds"),
            (Some("x"), None, "seconds"),
            (None, Some("0.15"), "period_s"),
            (None, Some("0"), "period_s"),
            (Some("1"), Some("2"), "period_s"),
        ] {
            let e = window(s, p, 100.0).unwrap_err();
            assert!(format!("{e:?}").contains(name), "{s:?} {p:?}: {e:?}");
        }
    }

    proptest::proptest! {
        /// Any query values: a window within the limits in whole slots, or a 400 naming the
        /// parameter that was wrong.
        #[test]
        fn any_window_is_in_whole_slots_or_refused_by_name(
            secs in proptest::option::of("[-0-9.e]{0,8}|[0-9]{1,3}(\\.[0-9]{1,2})?"),
            period in proptest::option::of("[-0-9.e]{0,8}|[0-9]{1,2}(\\.[0-9])?"),
            slot_ms in 1.0f64..5000.0,
        ) {
            match window(secs.as_deref(), period.as_deref(), slot_ms) {
                Ok(w) => {
                    proptest::prop_assert!(w.slots >= 1 && w.period >= 1 && w.period <= w.slots);
                    let slot_s = slot_ms / 1000.0;
                    proptest::prop_assert!(w.slots as f64 * slot_s <= MAX_WINDOW_S + slot_s);
                }
                Err(e) => {
                    let e = format!("{e:?}");
                    proptest::prop_assert!(e.contains("seconds") || e.contains("period_s"), "{}", e);
                }
            }
        }
    }
}
