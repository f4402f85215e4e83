//! Prometheus metrics of the live cell, in a private [`Registry`] per cell.
//!
//! These are the cell's only counters. The ones that count what happens in the cell (reports,
//! decisions, fallbacks, trips, grants, swaps) are moved by its event stream: [`Metrics`] is an
//! inline observer of `server::cell::events`, so each event is counted once. The slot clock
//! times its slots and the gRPC layer counts its calls. The gauges that describe the cell's
//! state — attached vehicles, mean AoI and its bound, the per-road estimates — are read from
//! the `BsView`'s own figures (its AoI sums, its link estimates) at scrape time
//! (`CellHandle::render_metrics`, in `server::cell::tally`). A leaf: it knows nothing of the
//! cell. Every name has
//! the `agdrp_` prefix and a base unit; no label carries a vehicle id (roads are bounded by the
//! network). The list, with meanings, is in docs/API.md.

use crate::store::TripOutcome;
use prometheus::{
    Encoder, Gauge, GaugeVec, Histogram, HistogramOpts, IntCounter, IntCounterVec, IntGauge,
    IntGaugeVec, Opts, Registry, TextEncoder,
};

/// Why a report was refused (the `reason` label of `agdrp_reports_refused_total`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefusalReason {
    /// The sequence number is not above the last accepted one.
    StaleSeq,
    /// The vehicle timestamp is outside the report window.
    TimestampWindow,
    /// The report names a slot that has not started.
    SlotNotStarted,
    /// The slot's grants are older than the grant grace.
    GrantExpired,
    /// The granted RB was already reported on.
    GrantUsed,
    /// The RB index is beyond the cell's RBs.
    NoSuchRb,
    /// The RB was not granted to this vehicle in that slot.
    NoGrant,
    /// The sequence number jumps too far above the last accepted one.
    SeqJump,
    /// The position is farther than the vehicle can have gone since its last accepted one.
    Implausible,
}

impl RefusalReason {
    pub const ALL: [RefusalReason; 9] = [
        RefusalReason::StaleSeq,
        RefusalReason::TimestampWindow,
        RefusalReason::SlotNotStarted,
        RefusalReason::GrantExpired,
        RefusalReason::GrantUsed,
        RefusalReason::NoSuchRb,
        RefusalReason::NoGrant,
        RefusalReason::SeqJump,
        RefusalReason::Implausible,
    ];

    /// The label value.
    pub fn label(self) -> &'static str {
        match self {
            RefusalReason::StaleSeq => "stale_seq",
            RefusalReason::TimestampWindow => "timestamp_window",
            RefusalReason::SlotNotStarted => "slot_not_started",
            RefusalReason::GrantExpired => "grant_expired",
            RefusalReason::GrantUsed => "grant_used",
            RefusalReason::NoSuchRb => "no_such_rb",
            RefusalReason::NoGrant => "no_grant",
            RefusalReason::SeqJump => "seq_jump",
            RefusalReason::Implausible => "implausible_position",
        }
    }
}

/// The gRPC methods of `agdrp.v1.BaseStation` and `agdrp.v1.Admin` (the `method` label).
pub const GRPC_METHODS: [&str; 10] = [
    "Attach",
    "Resume",
    "Grants",
    "Report",
    "ReportStream",
    "NextHop",
    "Detach",
    "Clock",
    "GetPolicy",
    "SetPolicy",
];

/// The canonical name of a gRPC status code (the `code` label).
pub fn grpc_code_name(code: tonic::Code) -> &'static str {
    use tonic::Code::*;
    match code {
        Ok => "OK",
        Cancelled => "CANCELLED",
        Unknown => "UNKNOWN",
        InvalidArgument => "INVALID_ARGUMENT",
        DeadlineExceeded => "DEADLINE_EXCEEDED",
        NotFound => "NOT_FOUND",
        AlreadyExists => "ALREADY_EXISTS",
        PermissionDenied => "PERMISSION_DENIED",
        ResourceExhausted => "RESOURCE_EXHAUSTED",
        FailedPrecondition => "FAILED_PRECONDITION",
        Aborted => "ABORTED",
        OutOfRange => "OUT_OF_RANGE",
        Unimplemented => "UNIMPLEMENTED",
        Internal => "INTERNAL",
        Unavailable => "UNAVAILABLE",
        DataLoss => "DATA_LOSS",
        Unauthenticated => "UNAUTHENTICATED",
    }
}

/// The `api` label of `agdrp_admin_auth_failures_total`.
pub const ADMIN_APIS: [&str; 2] = ["grpc", "rest"];

/// The `reason` label of `agdrp_admin_auth_failures_total`: no bearer token, a wrong one, the
/// admin API disabled (no token configured), the peer throttled after repeated failures.
pub const ADMIN_AUTH_REASONS: [&str; 4] = ["missing", "wrong", "disabled", "throttled"];

/// The `reason` label of `agdrp_grpc_shed_total` (docs/OVERLOAD.md): the connection's or the
/// server's running calls at their cap, the `Clock` or `ReportStream` streams at theirs, a
/// unary call cut at the server's request timeout.
pub const GRPC_SHED_REASONS: [&str; 5] = [
    "connection_in_flight",
    "server_in_flight",
    "clock_streams",
    "report_streams",
    "timeout",
];

/// The `reason` label of `agdrp_http_shed_total` (docs/OVERLOAD.md): running requests at their
/// cap, a request cut at the request timeout, a connection over the connection cap, a
/// connection closed for not sending its header in time, the event streams at their total or
/// per-address cap.
pub const HTTP_SHED_REASONS: [&str; 6] = [
    "in_flight",
    "timeout",
    "connections",
    "header_timeout",
    "events_total",
    "events_per_ip",
];

/// Buckets of the next-hop latency, in seconds: 50 µs … 100 ms.
pub const NEXT_HOP_BUCKETS: [f64; 12] = [
    50e-6, 100e-6, 200e-6, 350e-6, 500e-6, 750e-6, 1e-3, 2e-3, 5e-3, 10e-3, 25e-3, 100e-3,
];

/// Buckets of a slot's tick duration, in seconds: 10 µs … 1 s.
pub const SLOT_BUCKETS: [f64; 14] = [
    10e-6, 25e-6, 50e-6, 100e-6, 250e-6, 500e-6, 1e-3, 2.5e-3, 5e-3, 10e-3, 25e-3, 100e-3, 250e-3,
    1.0,
];

/// Every metric of one cell.
pub struct Metrics {
    registry: Registry,
    pub attached: IntGauge,
    /// Records in the cell's durable queue (in front of the database writer), at the scrape.
    pub durable_queue_depth: IntGauge,
    pub reports_accepted: IntCounter,
    pub reports_refused: IntCounterVec,
    pub next_hop_duration: Histogram,
    pub decisions: IntCounterVec,
    pub policy_fallbacks: IntCounterVec,
    pub policy_swaps: IntCounter,
    pub road_aoi: GaugeVec,
    pub road_flow: GaugeVec,
    pub road_travel_time: GaugeVec,
    pub rb_utilisation: Gauge,
    pub slot_duration: Histogram,
    pub slot_overruns: IntCounter,
    /// Roads the cell's estimates say have slowed (`model::watch`), now and ever.
    pub roads_slowed: IntGauge,
    pub road_slowdowns: IntCounter,
    pub grants: IntCounter,
    pub grants_dropped: IntCounter,
    pub grant_errors: IntCounter,
    pub trips_started: IntCounter,
    /// Trips resumed after a restart (`Resume`).
    pub trips_resumed: IntCounter,
    pub trips_ended: IntCounterVec,
    pub mean_aoi: Gauge,
    pub aoi_bound: Gauge,
    pub grpc_requests: IntCounterVec,
    pub calls_refused: IntCounterVec,
    /// Refused admin calls, by API (`grpc`, `rest`) and reason (`ADMIN_AUTH_REASONS`).
    pub admin_auth_failures: IntCounterVec,
    /// Rows a crash left open that the start-up reconciliation closed, by kind.
    pub reconciled: IntCounterVec,
    /// Rows retention deleted, by table.
    pub pruned: IntCounterVec,
    /// gRPC calls answered early by a transport limit, by reason (`GRPC_SHED_REASONS`).
    pub grpc_shed: IntCounterVec,
    /// `Clock` and `ReportStream` streams open now, by method.
    pub grpc_streams_open: IntGaugeVec,
    /// HTTP requests and connections answered early by a transport limit, by reason
    /// (`HTTP_SHED_REASONS`).
    pub http_shed: IntCounterVec,
    /// HTTP connections open now.
    pub http_connections: IntGauge,
    /// Handovers between cells of a city, by direction (`out`, `in`) and outcome
    /// (`HANDOVER_OUTCOMES`).
    pub handovers: IntCounterVec,
    /// Redirect sent → vehicle taken at the target (observed by the target).
    pub handover_duration: Histogram,
}

/// The `outcome` label values of `agdrp_handovers_total` (pre-created at 0 for `out` and `in`):
/// `ok`; `out`: `timeout` (the target did not take it in time: kept), `no_stream` (no grants
/// stream to tell it on), `conflict` (its record was another cell's), `nats` (the sessions
/// bucket failed); `in`: `refused` (no open handover of it here, or wrong tokens), `full`
/// (this cell could not admit it), `nats`, `rehomed` (taken from a cell that died: the
/// vehicle's own `Resume`, no redirect).
pub const HANDOVER_OUTCOMES: [&str; 8] = [
    "ok",
    "timeout",
    "no_stream",
    "conflict",
    "nats",
    "refused",
    "full",
    "rehomed",
];

/// Buckets of `agdrp_handover_seconds`: 1 ms to 5 s.
const HANDOVER_BUCKETS: [f64; 12] = [
    0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0,
];

fn reg<M: prometheus::core::Collector + Clone + 'static>(r: &Registry, m: M) -> M {
    r.register(Box::new(m.clone()))
        .expect("metric names are unique and valid");
    m
}

impl Metrics {
    /// Registers every metric; `policy` is the router's name (pre-created at 0, as are every
    /// refusal reason, every road and every gRPC method × OK).
    pub fn new(roads: &[String], policy: &str) -> Self {
        let r = Registry::new();
        let counter =
            |name: &str, help: &str| reg(&r, IntCounter::new(name, help).expect("valid metric"));
        let counter_vec = |name: &str, help: &str, labels: &[&str]| {
            reg(
                &r,
                IntCounterVec::new(Opts::new(name, help), labels).expect("valid metric"),
            )
        };
        let gauge = |name: &str, help: &str| reg(&r, Gauge::new(name, help).expect("valid metric"));
        let road_gauge = |name: &str, help: &str| {
            reg(
                &r,
                GaugeVec::new(Opts::new(name, help), &["road"]).expect("valid metric"),
            )
        };
        let histogram = |name: &str, help: &str, buckets: &[f64]| {
            reg(
                &r,
                Histogram::with_opts(HistogramOpts::new(name, help).buckets(buckets.to_vec()))
                    .expect("valid metric"),
            )
        };
        let m = Metrics {
            attached: reg(
                &r,
                IntGauge::new("agdrp_attached_vehicles", "Vehicles attached to the cell now.")
                    .expect("valid metric"),
            ),
            durable_queue_depth: reg(
                &r,
                IntGauge::new(
                    "agdrp_durable_queue_depth",
                    "Records waiting in the cell's durable queue for the database writer (bounded by --store-queue; full: trip calls are shed).",
                )
                .expect("valid metric"),
            ),
            reports_accepted: counter(
                "agdrp_reports_accepted_total",
                "Position reports accepted (each reset the vehicle's AoI).",
            ),
            reports_refused: counter_vec(
                "agdrp_reports_refused_total",
                "Position reports refused, by reason.",
                &["reason"],
            ),
            next_hop_duration: histogram(
                "agdrp_next_hop_duration_seconds",
                "Time to answer a next-hop request inside the cell (routing and estimates).",
                &NEXT_HOP_BUCKETS,
            ),
            decisions: counter_vec(
                "agdrp_decisions_total",
                "Next-hop routing decisions made, by the policy that made them.",
                &["policy"],
            ),
            policy_fallbacks: counter_vec(
                "agdrp_policy_fallbacks_total",
                "Next hops the learned policy could not answer (queue full, over its latency budget, error), answered by the analytic fallback router, by reason.",
                &["reason"],
            ),
            policy_swaps: counter(
                "agdrp_policy_swaps_total",
                "Next-hop policies swapped in at run time (admin API).",
            ),
            road_aoi: road_gauge(
                "agdrp_road_aoi_slots",
                "Road AoI as the BS sees it: sum of the AoI of the CVs it places on the road (both directions), in slots.",
            ),
            road_flow: road_gauge(
                "agdrp_road_estimated_flow",
                "Estimated flow F-hat of the road: CVs the BS places on it (both directions).",
            ),
            road_travel_time: road_gauge(
                "agdrp_road_estimated_travel_time_seconds",
                "Estimated travel time T-hat of the road, mean of its two directions, in seconds.",
            ),
            rb_utilisation: gauge(
                "agdrp_rb_utilisation_ratio",
                "RBs granted in the last slot over the cell's RBs.",
            ),
            slot_duration: histogram(
                "agdrp_slot_duration_seconds",
                "Wall time of one slot's work (advance, schedule, check, push grants).",
                &SLOT_BUCKETS,
            ),
            slot_overruns: counter(
                "agdrp_slot_overruns_total",
                "Slots that started more than one period late or took longer than one period.",
            ),
            roads_slowed: reg(
                &r,
                IntGauge::new(
                    "agdrp_roads_slowed",
                    "Roads whose estimated travel time reached 2x free flow and has not yet stayed under 1.5x for 5 s: the incidents (and jams) the BS has seen (GET /api/v1/incidents).",
                )
                .expect("valid metric"),
            ),
            road_slowdowns: counter(
                "agdrp_road_slowdowns_total",
                "Times a road's estimated travel time reached 2x free flow.",
            ),
            grants: counter(
                "agdrp_grants_total",
                "RBs granted, over all slots.",
            ),
            grants_dropped: counter(
                "agdrp_grants_dropped_total",
                "Grants not pushed because the vehicle's grant stream was full.",
            ),
            grant_errors: counter(
                "agdrp_grant_errors_total",
                "Slots whose scheduler broke C1/C2 (those slots granted nothing).",
            ),
            trips_started: counter(
                "agdrp_trips_started_total",
                "Trips begun (attaches).",
            ),
            trips_resumed: counter(
                "agdrp_trips_resumed_total",
                "Trips the last run left open that their vehicles resumed after a restart (Resume).",
            ),
            trips_ended: counter_vec(
                "agdrp_trips_ended_total",
                "Trips ended, by outcome (arrived, detached, silent, shutdown, interrupted).",
                &["outcome"],
            ),
            mean_aoi: gauge(
                "agdrp_mean_aoi_slots",
                "Mean AoI of the attached vehicles, in slots.",
            ),
            aoi_bound: gauge(
                "agdrp_aoi_bound_slots",
                "Least mean AoI any scheduler can hold with the attached vehicles and the cell's RBs, (V/N - 1)/2, in slots.",
            ),
            grpc_requests: counter_vec(
                "agdrp_grpc_requests_total",
                "agdrp.v1.BaseStation and agdrp.v1.Admin calls, by method and status code.",
                &["method", "code"],
            ),
            calls_refused: counter_vec(
                "agdrp_calls_refused_total",
                "Vehicle calls refused before they changed anything, by method and reason (missing_token, wrong_token, certificate, cell_full, peer_full, peer_attach_rate, store_behind).",
                &["method", "reason"],
            ),
            admin_auth_failures: counter_vec(
                "agdrp_admin_auth_failures_total",
                "Admin calls refused before they ran, by API (grpc, rest) and reason (missing or wrong token, admin API disabled, peer throttled after repeated failures).",
                &["api", "reason"],
            ),
            reconciled: counter_vec(
                "agdrp_store_reconciled_total",
                "Rows the last run left open (a crash) that the start-up reconciliation closed, by kind (trip: ended as interrupted; policy_version: unloaded).",
                &["kind"],
            ),
            pruned: counter_vec(
                "agdrp_store_pruned_total",
                "Rows deleted by retention (older than the table's --retain-*-days), by table.",
                &["table"],
            ),
            grpc_shed: counter_vec(
                "agdrp_grpc_shed_total",
                "gRPC calls answered early by a transport limit instead of queued, by reason (connection_in_flight, server_in_flight, clock_streams, report_streams, timeout).",
                &["reason"],
            ),
            grpc_streams_open: reg(
                &r,
                IntGaugeVec::new(
                    Opts::new(
                        "agdrp_grpc_streams_open",
                        "Clock and ReportStream streams open now, by method.",
                    ),
                    &["method"],
                )
                .expect("valid metric"),
            ),
            http_shed: counter_vec(
                "agdrp_http_shed_total",
                "HTTP requests and connections answered early by a transport limit, by reason (in_flight, timeout, connections, header_timeout, events_total, events_per_ip).",
                &["reason"],
            ),
            http_connections: reg(
                &r,
                IntGauge::new("agdrp_http_connections_open", "HTTP connections open now.")
                    .expect("valid metric"),
            ),
            handovers: counter_vec(
                "agdrp_handovers_total",
                "Handovers of vehicles between cells of a city, by direction (out: redirected from here, in: taken here) and outcome.",
                &["direction", "outcome"],
            ),
            handover_duration: histogram(
                "agdrp_handover_seconds",
                "Handover latency: the source's redirect to the vehicle taken here (wall clocks of two cells).",
                &HANDOVER_BUCKETS,
            ),
            registry: r,
        };
        for reason in GRPC_SHED_REASONS {
            m.grpc_shed.with_label_values(&[reason]);
        }
        for method in ["Clock", "ReportStream"] {
            m.grpc_streams_open.with_label_values(&[method]);
        }
        for reason in HTTP_SHED_REASONS {
            m.http_shed.with_label_values(&[reason]);
        }
        for reason in RefusalReason::ALL {
            m.reports_refused.with_label_values(&[reason.label()]);
        }
        m.decisions.with_label_values(&[policy]);
        for direction in ["out", "in"] {
            for outcome in HANDOVER_OUTCOMES {
                m.handovers.with_label_values(&[direction, outcome]);
            }
        }
        for kind in ["trip", "policy_version"] {
            m.reconciled.with_label_values(&[kind]);
        }
        for t in [
            "route_decisions",
            "road_snapshots",
            "trips",
            "trip_segments",
            "policy_versions",
        ] {
            m.pruned.with_label_values(&[t]);
        }
        for why in super::policy::Fallback::ALL {
            m.policy_fallbacks.with_label_values(&[why.label()]);
        }
        for road in roads {
            m.road_aoi.with_label_values(&[road.as_str()]);
            m.road_flow.with_label_values(&[road.as_str()]);
            m.road_travel_time.with_label_values(&[road.as_str()]);
        }
        for method in GRPC_METHODS {
            m.grpc_requests.with_label_values(&[method, "OK"]);
        }
        for api in ADMIN_APIS {
            for reason in ADMIN_AUTH_REASONS {
                m.admin_auth_failures.with_label_values(&[api, reason]);
            }
        }
        for outcome in TripOutcome::ALL {
            m.trips_ended.with_label_values(&[outcome.as_str()]);
        }
        m
    }

    /// Trips ended as `outcome`.
    pub fn trips_ended(&self, outcome: TripOutcome) -> u64 {
        self.trips_ended
            .with_label_values(&[outcome.as_str()])
            .get()
    }

    /// Reports refused, all reasons.
    pub fn reports_refused_total(&self) -> u64 {
        RefusalReason::ALL
            .iter()
            .map(|r| self.reports_refused.with_label_values(&[r.label()]).get())
            .sum()
    }

    /// Next hops decided, by every policy.
    pub fn next_hops_total(&self) -> u64 {
        use prometheus::core::Collector;
        self.decisions
            .collect()
            .iter()
            .flat_map(|f| f.get_metric())
            .map(|m| m.get_counter().get_value() as u64)
            .sum()
    }

    /// Slots run (the slot-duration histogram's count).
    pub fn slots_total(&self) -> u64 {
        self.slot_duration.get_sample_count()
    }

    /// The registry every metric of the cell lives in (the store's writer adds its own).
    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    /// Counts a call's outcome (its status code, OK on success) and passes it through.
    pub fn counted<T>(
        &self,
        method: &'static str,
        r: Result<T, tonic::Status>,
    ) -> Result<T, tonic::Status> {
        let code = match &r {
            Ok(_) => tonic::Code::Ok,
            Err(s) => s.code(),
        };
        self.grpc(method, code);
        r
    }

    /// Counts one gRPC call that ended with `code`.
    pub fn grpc(&self, method: &'static str, code: tonic::Code) {
        self.grpc_requests
            .with_label_values(&[method, grpc_code_name(code)])
            .inc();
    }

    /// The registry's text exposition.
    pub fn encode(&self) -> String {
        let mut buf = Vec::new();
        // Encoding our own well-formed families into a Vec cannot fail.
        let _ = TextEncoder::new().encode(&self.registry.gather(), &mut buf);
        String::from_utf8(buf).unwrap_or_default()
    }
}
