//! The store writer's Prometheus metrics, registered in the registry the caller gives
//! [`super::StoreWriter::spawn`]. Names have the `agdrp_store_` prefix and base units; the only
//! label is the bounded `kind` ([`super::WriteKind::label`]), pre-created at 0 for every kind.

use super::WriteKind;
use prometheus::{Histogram, HistogramOpts, IntCounter, IntCounterVec, IntGauge, Opts, Registry};

/// The store's metrics.
pub(super) struct Metrics {
    pub writes: IntCounterVec,
    pub dropped: IntCounterVec,
    pub lost: IntCounterVec,
    pub errors: IntCounter,
    pub depth: IntGauge,
    pub batch_duration: Histogram,
}

/// Buckets of a batch's transaction time, in seconds: 0.5 ms … 10 s.
pub const BATCH_BUCKETS: [f64; 12] = [
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0, 2.5, 10.0,
];

fn register<M: prometheus::core::Collector + Clone + 'static>(r: &Registry, m: M) -> M {
    if let Err(e) = r.register(Box::new(m.clone())) {
        tracing::warn!(error = %e, "store metric not registered (a second writer on one registry?)");
    }
    m
}

impl Metrics {
    pub fn new(r: &Registry, capacity: usize) -> Metrics {
        let vec = |name: &str, help: &str| {
            let v = IntCounterVec::new(Opts::new(name, help), &["kind"]).expect("valid metric");
            for k in WriteKind::ALL {
                v.with_label_values(&[k.label()]);
            }
            register(r, v)
        };
        let capacity_gauge = IntGauge::new(
            "agdrp_store_queue_capacity",
            "Writes the store writer's queue holds.",
        )
        .expect("valid metric");
        capacity_gauge.set(i64::try_from(capacity).unwrap_or(i64::MAX));
        register(r, capacity_gauge);
        Metrics {
            writes: vec(
                "agdrp_store_writes_total",
                "Rows committed to the database, by kind.",
            ),
            dropped: vec(
                "agdrp_store_dropped_total",
                "Rows never accepted by the store writer, by kind: snapshots refused by a full queue, anything recorded after the writer closed.",
            ),
            lost: vec(
                "agdrp_store_lost_total",
                "Accepted rows that were not written (database unreachable after every retry, or the row refused), by kind. Should stay 0.",
            ),
            errors: register(
                r,
                IntCounter::new(
                    "agdrp_store_write_errors_total",
                    "Failed write attempts (a transaction that did not commit).",
                )
                .expect("valid metric"),
            ),
            depth: register(
                r,
                IntGauge::new(
                    "agdrp_store_queue_depth",
                    "Writes waiting in the store writer's queue.",
                )
                .expect("valid metric"),
            ),
            batch_duration: register(
                r,
                Histogram::with_opts(
                    HistogramOpts::new(
                        "agdrp_store_batch_duration_seconds",
                        "Time to write one batch in one transaction (committed batches).",
                    )
                    .buckets(BATCH_BUCKETS.to_vec()),
                )
                .expect("valid metric"),
            ),
        }
    }

    pub fn count(v: &IntCounterVec, kind: WriteKind, n: u64) {
        v.with_label_values(&[kind.label()]).inc_by(n);
    }
}
