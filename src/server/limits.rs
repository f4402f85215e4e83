//! Transport limits: how much the server takes on before it sheds (docs/OVERLOAD.md).
//!
//! Overload is shed, not queued: a call or connection over one of these limits is answered at
//! once — RESOURCE_EXHAUSTED, UNAVAILABLE or DEADLINE_EXCEEDED on gRPC, 429 or 503 on HTTP —
//! and counted by reason (`agdrp_grpc_shed_total`, `agdrp_http_shed_total`), instead of
//! waiting in a queue that grows until every caller times out. [`TransportLimits`] holds every
//! number; `crate::server::shed` applies the gRPC ones, `crate::server::http::serve` and
//! `crate::server::http::guard` the HTTP ones. The defaults follow what Envoy, etcd and
//! PostgreSQL ship with, scaled to the cell's vehicle cap where a limit counts vehicles.

use super::config::ServerError;
use std::time::Duration;

/// Every transport limit of the two listeners.
#[derive(Clone, Debug, PartialEq)]
pub struct TransportLimits {
    /// HTTP/2 streams one gRPC connection may have open (`SETTINGS_MAX_CONCURRENT_STREAMS`;
    /// the peer waits for a free one). A load generator multiplexes ~100–160 vehicles, each
    /// with an open `Grants` stream, on one connection; hyper's 200 was close to that.
    pub grpc_max_concurrent_streams: u32,
    /// gRPC calls one connection may have running at once (streams excepted: they have their
    /// own caps); more are RESOURCE_EXHAUSTED at once.
    pub grpc_max_in_flight_per_connection: usize,
    /// gRPC calls running at once on the whole server (streams excepted); more are
    /// UNAVAILABLE at once. None: twice the vehicle cap, at least 1024.
    pub grpc_max_in_flight: Option<usize>,
    /// Streams a client may reset before the server accepted them, per connection, before the
    /// connection is closed with ENHANCE_YOUR_CALM (h2's guard against HTTP/2 rapid reset,
    /// CVE-2023-44487). h2's default of 20 closed the connections of a client that cancels its
    /// queued calls at their deadline while the server is behind (benches/overload rate): every
    /// call on them failed at once. The per-connection in-flight cap bounds it instead.
    pub grpc_max_pending_resets: usize,
    /// A unary gRPC call still running after this is answered DEADLINE_EXCEEDED (a client's
    /// shorter `grpc-timeout` wins). Streams (`Grants`, `Clock`, `ReportStream`, health
    /// `Watch`, reflection) are not cut. Zero: no server timeout.
    pub grpc_request_timeout: Duration,
    /// The server pings an idle gRPC connection this often (HTTP/2 PING; zero: never) …
    pub grpc_keepalive_interval: Duration,
    /// … and closes it when the ping is not answered within this.
    pub grpc_keepalive_timeout: Duration,
    /// TCP keepalive of accepted gRPC connections: idle time before the first probe (zero:
    /// off). Frees the streams of a vehicle whose network vanished without a FIN.
    pub tcp_keepalive: Duration,
    /// `Clock` streams open at once on the server; more are RESOURCE_EXHAUSTED. None: the
    /// vehicle cap.
    pub max_clock_streams: Option<usize>,
    /// `ReportStream` streams open at once on the server; more are RESOURCE_EXHAUSTED. None:
    /// the vehicle cap.
    pub max_report_streams: Option<usize>,
    /// An HTTP client must send a request's whole header within this (slowloris); an idle
    /// keep-alive connection is closed after it too.
    pub http_header_timeout: Duration,
    /// An HTTP request still running after this is answered 503 (`/api/v1/events` excepted).
    /// Zero: no timeout.
    pub http_request_timeout: Duration,
    /// HTTP requests running at once (`/api/v1/events`, `/metrics`, `/healthz`, `/readyz`
    /// excepted); more are 503 with `Retry-After` at once.
    pub http_max_in_flight: usize,
    /// HTTP connections open at once; one more is accepted and closed at once.
    pub http_max_connections: usize,
    /// `GET /api/v1/events` streams open at once; more are 503.
    pub max_event_streams: usize,
    /// `GET /api/v1/events` streams open from one IP address; more are 429. Behind a proxy
    /// every client has the proxy's address: raise it there.
    pub max_event_streams_per_ip: usize,
}

impl Default for TransportLimits {
    fn default() -> Self {
        TransportLimits {
            grpc_max_concurrent_streams: 1024,
            grpc_max_in_flight_per_connection: 512,
            grpc_max_in_flight: None,
            grpc_max_pending_resets: 512,
            grpc_request_timeout: Duration::from_secs(30),
            grpc_keepalive_interval: Duration::from_secs(60),
            grpc_keepalive_timeout: Duration::from_secs(20),
            tcp_keepalive: Duration::from_secs(60),
            max_clock_streams: None,
            max_report_streams: None,
            http_header_timeout: Duration::from_secs(10),
            http_request_timeout: Duration::from_secs(30),
            http_max_in_flight: 256,
            http_max_connections: 1024,
            max_event_streams: 256,
            max_event_streams_per_ip: 16,
        }
    }
}

/// The gRPC caps with the vehicle-derived defaults filled in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GrpcCaps {
    pub in_flight_per_connection: usize,
    pub in_flight: usize,
    pub clock_streams: usize,
    pub report_streams: usize,
}

impl TransportLimits {
    /// The gRPC caps for a cell that admits `max_vehicles` vehicles.
    pub fn grpc_caps(&self, max_vehicles: usize) -> GrpcCaps {
        let v = max_vehicles.max(1);
        GrpcCaps {
            in_flight_per_connection: self.grpc_max_in_flight_per_connection,
            in_flight: self.grpc_max_in_flight.unwrap_or_else(|| (2 * v).max(1024)),
            clock_streams: self.max_clock_streams.unwrap_or(v),
            report_streams: self.max_report_streams.unwrap_or(v),
        }
    }

    /// `d`, or None for zero (the builders' "off").
    pub fn nonzero(d: Duration) -> Option<Duration> {
        (!d.is_zero()).then_some(d)
    }

    /// Checks the numbers: every cap at least 1, the header timeout positive, the keepalive
    /// timeout positive when pings are on.
    pub fn validate(&self) -> Result<(), ServerError> {
        let caps = [
            (
                "grpc_max_concurrent_streams",
                self.grpc_max_concurrent_streams as usize,
            ),
            (
                "grpc_max_in_flight_per_connection",
                self.grpc_max_in_flight_per_connection,
            ),
            ("grpc_max_in_flight", self.grpc_max_in_flight.unwrap_or(1)),
            ("grpc_max_pending_resets", self.grpc_max_pending_resets),
            ("max_clock_streams", self.max_clock_streams.unwrap_or(1)),
            ("max_report_streams", self.max_report_streams.unwrap_or(1)),
            ("http_max_in_flight", self.http_max_in_flight),
            ("http_max_connections", self.http_max_connections),
            ("max_event_streams", self.max_event_streams),
            ("max_event_streams_per_ip", self.max_event_streams_per_ip),
        ];
        if let Some((name, _)) = caps.iter().find(|(_, v)| *v == 0) {
            return Err(ServerError::Config(format!("{name} must be at least 1")));
        }
        if self.http_header_timeout.is_zero() {
            return Err(ServerError::Config(
                "http_header_timeout must be above 0 (it is what closes slowloris connections)"
                    .into(),
            ));
        }
        if !self.grpc_keepalive_interval.is_zero() && self.grpc_keepalive_timeout.is_zero() {
            return Err(ServerError::Config(
                "grpc_keepalive_timeout must be above 0 while keepalive pings are on".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_scale_the_stream_caps_with_the_vehicle_cap() {
        let l = TransportLimits::default();
        l.validate().unwrap();
        let c = l.grpc_caps(160);
        assert_eq!(
            (c.clock_streams, c.report_streams, c.in_flight),
            (160, 160, 1024)
        );
        assert_eq!(l.grpc_caps(10_000).in_flight, 20_000);
    }

    #[test]
    fn a_zero_cap_or_header_timeout_is_refused_with_its_name() {
        let mut l = TransportLimits {
            max_event_streams_per_ip: 0,
            ..TransportLimits::default()
        };
        let e = l.validate().unwrap_err().to_string();
        assert!(e.contains("max_event_streams_per_ip"), "{e}");
        l.max_event_streams_per_ip = 1;
        l.http_header_timeout = Duration::ZERO;
        assert!(l.validate().is_err());
    }
}
