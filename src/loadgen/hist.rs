//! Latency histograms (HDR, microsecond resolution) and per-status error counts.

use hdrhistogram::Histogram;
use std::collections::BTreeMap;
use std::time::Duration;

/// Latencies of one call kind, 1 µs … 60 s at 3 significant digits.
#[derive(Clone, Debug)]
pub struct Latency {
    h: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        Latency {
            h: Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid HDR bounds"),
        }
    }
}

impl Latency {
    pub fn record(&mut self, d: Duration) {
        // Values past the top bound are clamped into it rather than lost.
        self.h.saturating_record((d.as_micros() as u64).max(1));
    }

    pub fn merge(&mut self, other: &Latency) {
        // Same bounds on both sides: adding cannot fail.
        let _ = self.h.add(&other.h);
    }

    pub fn count(&self) -> u64 {
        self.h.len()
    }

    /// The `q`-quantile in milliseconds (0 when nothing was recorded).
    pub fn quantile_ms(&self, q: f64) -> f64 {
        if self.h.is_empty() {
            0.0
        } else {
            self.h.value_at_quantile(q) as f64 / 1000.0
        }
    }

    /// p50 / p99 / p99.9 / max in ms, for the report.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count(),
            p50_ms: self.quantile_ms(0.5),
            p99_ms: self.quantile_ms(0.99),
            p999_ms: self.quantile_ms(0.999),
            max_ms: if self.h.is_empty() {
                0.0
            } else {
                self.h.max() as f64 / 1000.0
            },
        }
    }
}

/// Quantiles of one call kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub p999_ms: f64,
    pub max_ms: f64,
}

/// Failed calls by `Method:CODE`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Errors(pub BTreeMap<String, u64>);

impl Errors {
    pub fn add(&mut self, method: &str, code: tonic::Code) {
        *self.0.entry(format!("{method}:{code:?}")).or_default() += 1;
    }
    pub fn total(&self) -> u64 {
        self.0.values().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_come_from_the_recorded_latencies() {
        let mut l = Latency::default();
        for us in 1..=1000u64 {
            l.record(Duration::from_micros(us));
        }
        let s = l.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50_ms - 0.5).abs() < 0.01, "{s:?}");
        assert!((s.p99_ms - 0.99).abs() < 0.01, "{s:?}");
        assert!(s.max_ms >= s.p999_ms && s.p999_ms >= s.p99_ms);
    }

    #[test]
    fn an_empty_histogram_reports_zeros() {
        assert_eq!(Latency::default().summary(), LatencySummary::default());
    }
}
