//! The multi-cell metrics of one cell, registered in the cell's own registry.
//!
//! Labels are cell ids of the plan (bounded by it) or a fixed kind; the names and meanings
//! are listed in docs/API.md with the rest.

use prometheus::{
    GaugeVec, Histogram, HistogramOpts, IntCounterVec, IntGauge, IntGaugeVec, Opts, Registry,
};

/// Counters and gauges of the cluster tasks.
#[derive(Clone, Debug)]
pub struct ClusterMetrics {
    /// 1 while the NATS connection is up.
    pub connected: IntGauge,
    /// Messages and bytes this cell put, by kind (`estimates`, `heartbeat`).
    pub published: IntCounterVec,
    pub published_bytes: IntCounterVec,
    /// Puts that failed (NATS down or slow), by kind: the next one supersedes them.
    pub publish_failed: IntCounterVec,
    /// Estimate batches and bytes read from other cells, and batches refused as malformed.
    pub received: IntCounterVec,
    pub received_bytes: IntCounterVec,
    pub refused: IntCounterVec,
    /// Published → received of the newest batch from each cell (s).
    pub estimate_lag: GaugeVec,
    /// Published → received of every batch from every cell (s): the propagation delay.
    pub estimate_delay: Histogram,
    /// 1 while a cell's heartbeat is fresh, by cell.
    pub peer_alive: IntGaugeVec,
}

impl ClusterMetrics {
    /// Registers the metrics in `registry` (the cell's).
    pub fn register(registry: &Registry) -> prometheus::Result<Self> {
        let m = ClusterMetrics {
            connected: IntGauge::new(
                "agdrp_cluster_nats_connected",
                "1 while the cell's NATS connection is up",
            )?,
            published: IntCounterVec::new(
                Opts::new(
                    "agdrp_cluster_published_total",
                    "NATS messages this cell put, by kind",
                ),
                &["kind"],
            )?,
            published_bytes: IntCounterVec::new(
                Opts::new(
                    "agdrp_cluster_published_bytes_total",
                    "Payload bytes this cell put on NATS, by kind",
                ),
                &["kind"],
            )?,
            publish_failed: IntCounterVec::new(
                Opts::new(
                    "agdrp_cluster_publish_failed_total",
                    "NATS puts that failed or timed out, by kind",
                ),
                &["kind"],
            )?,
            received: IntCounterVec::new(
                Opts::new(
                    "agdrp_cluster_received_total",
                    "Estimate batches read from other cells, by cell",
                ),
                &["cell"],
            )?,
            received_bytes: IntCounterVec::new(
                Opts::new(
                    "agdrp_cluster_received_bytes_total",
                    "Bytes of estimate batches read from other cells, by cell",
                ),
                &["cell"],
            )?,
            refused: IntCounterVec::new(
                Opts::new(
                    "agdrp_cluster_refused_total",
                    "Messages from the buckets refused as malformed, by kind",
                ),
                &["kind"],
            )?,
            estimate_lag: GaugeVec::new(
                Opts::new(
                    "agdrp_cluster_estimate_lag_seconds",
                    "Published to received, of the newest estimate batch of each cell",
                ),
                &["cell"],
            )?,
            estimate_delay: Histogram::with_opts(
                HistogramOpts::new(
                    "agdrp_cluster_estimate_delay_seconds",
                    "Published to received of every estimate batch read from another cell",
                )
                .buckets(vec![
                    0.000_5, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 5.0,
                ]),
            )?,
            peer_alive: IntGaugeVec::new(
                Opts::new(
                    "agdrp_cluster_peer_alive",
                    "1 while a cell's liveness heartbeat is fresh",
                ),
                &["cell"],
            )?,
        };
        registry.register(Box::new(m.connected.clone()))?;
        registry.register(Box::new(m.published.clone()))?;
        registry.register(Box::new(m.published_bytes.clone()))?;
        registry.register(Box::new(m.publish_failed.clone()))?;
        registry.register(Box::new(m.received.clone()))?;
        registry.register(Box::new(m.received_bytes.clone()))?;
        registry.register(Box::new(m.refused.clone()))?;
        registry.register(Box::new(m.estimate_lag.clone()))?;
        registry.register(Box::new(m.estimate_delay.clone()))?;
        registry.register(Box::new(m.peer_alive.clone()))?;
        Ok(m)
    }

    /// Creates every series of a city of `cells` seen from cell `me`, so that dashboards and
    /// alerts find them before the first event (a lag not yet measured is NaN, a peer not
    /// yet heard is not alive).
    pub fn precreate(&self, cells: usize, me: u32) {
        for kind in ["estimates", "heartbeat"] {
            self.published.with_label_values(&[kind]);
            self.published_bytes.with_label_values(&[kind]);
            self.publish_failed.with_label_values(&[kind]);
            self.refused.with_label_values(&[kind]);
        }
        for c in (0..cells as u32).filter(|&c| c != me) {
            let c = c.to_string();
            self.received.with_label_values(&[&c]);
            self.received_bytes.with_label_values(&[&c]);
            self.peer_alive.with_label_values(&[&c]);
            self.estimate_lag.with_label_values(&[&c]).set(f64::NAN);
        }
    }
}
