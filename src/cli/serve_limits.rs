//! The transport-limit flags of `agdrp serve` (`crate::server::limits`, docs/OVERLOAD.md):
//! how many calls, streams and connections each listener takes on, and how long it waits,
//! before it sheds. Each has an environment variable; docs/DEPLOY.md lists them.

use crate::server::limits::TransportLimits;
use clap::Args;
use std::time::Duration;

/// Overload limits of the gRPC and HTTP listeners.
#[derive(Debug, Args)]
pub struct TransportArgs {
    /// HTTP/2 streams one gRPC connection may have open (its Grants streams included).
    #[arg(
        long,
        env = "AGDRP_GRPC_MAX_CONCURRENT_STREAMS",
        default_value_t = 1024
    )]
    pub grpc_max_concurrent_streams: u32,
    /// gRPC calls running at once on one connection; more are RESOURCE_EXHAUSTED.
    #[arg(
        long,
        env = "AGDRP_GRPC_MAX_IN_FLIGHT_PER_CONNECTION",
        default_value_t = 512
    )]
    pub grpc_max_in_flight_per_connection: usize,
    /// gRPC calls running at once on the server; more are UNAVAILABLE (default: 2× the
    /// vehicle cap, at least 1024).
    #[arg(long, env = "AGDRP_GRPC_MAX_IN_FLIGHT")]
    pub grpc_max_in_flight: Option<usize>,
    /// Streams a gRPC client may reset before the server accepted them, per connection, before
    /// the connection is closed (ENHANCE_YOUR_CALM: HTTP/2 rapid reset). A client cancelling
    /// queued calls at their deadline resets such streams when the server is behind.
    #[arg(long, env = "AGDRP_GRPC_MAX_PENDING_RESETS", default_value_t = 512)]
    pub grpc_max_pending_resets: usize,
    /// Seconds a unary gRPC call may run before it is DEADLINE_EXCEEDED (streams are not
    /// cut; 0: no server timeout).
    #[arg(long, env = "AGDRP_GRPC_REQUEST_TIMEOUT_S", default_value_t = 30.0)]
    pub grpc_request_timeout_s: f64,
    /// Seconds between HTTP/2 keepalive pings on an idle gRPC connection (0: none).
    #[arg(long, env = "AGDRP_GRPC_KEEPALIVE_INTERVAL_S", default_value_t = 60.0)]
    pub grpc_keepalive_interval_s: f64,
    /// Seconds a keepalive ping may go unanswered before the connection is closed.
    #[arg(long, env = "AGDRP_GRPC_KEEPALIVE_TIMEOUT_S", default_value_t = 20.0)]
    pub grpc_keepalive_timeout_s: f64,
    /// Seconds of idleness before TCP keepalive probes a gRPC connection (0: off).
    #[arg(long, env = "AGDRP_TCP_KEEPALIVE_S", default_value_t = 60.0)]
    pub tcp_keepalive_s: f64,
    /// Clock streams open at once; more are RESOURCE_EXHAUSTED (default: the vehicle cap).
    #[arg(long, env = "AGDRP_MAX_CLOCK_STREAMS")]
    pub max_clock_streams: Option<usize>,
    /// ReportStream streams open at once; more are RESOURCE_EXHAUSTED (default: the vehicle
    /// cap).
    #[arg(long, env = "AGDRP_MAX_REPORT_STREAMS")]
    pub max_report_streams: Option<usize>,
    /// Seconds an HTTP client has to send a request's header (slowloris); also the idle
    /// keep-alive timeout.
    #[arg(long, env = "AGDRP_HTTP_HEADER_TIMEOUT_S", default_value_t = 10.0)]
    pub http_header_timeout_s: f64,
    /// Seconds an HTTP request may run before it is answered 503 (/api/v1/events excepted;
    /// 0: no timeout).
    #[arg(long, env = "AGDRP_HTTP_REQUEST_TIMEOUT_S", default_value_t = 30.0)]
    pub http_request_timeout_s: f64,
    /// HTTP requests running at once; more are 503 (events, /metrics, /healthz, /readyz
    /// excepted).
    #[arg(long, env = "AGDRP_HTTP_MAX_IN_FLIGHT", default_value_t = 256)]
    pub http_max_in_flight: usize,
    /// HTTP connections open at once; more are closed as soon as they are accepted.
    #[arg(long, env = "AGDRP_HTTP_MAX_CONNECTIONS", default_value_t = 1024)]
    pub http_max_connections: usize,
    /// /api/v1/events streams open at once; more are 503.
    #[arg(long, env = "AGDRP_MAX_EVENT_STREAMS", default_value_t = 256)]
    pub max_event_streams: usize,
    /// /api/v1/events streams open from one IP address; more are 429.
    #[arg(long, env = "AGDRP_MAX_EVENT_STREAMS_PER_IP", default_value_t = 16)]
    pub max_event_streams_per_ip: usize,
}

fn seconds(name: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s).map_err(|_| anyhow::anyhow!("--{name} = {s} is out of range"))
}

impl TransportArgs {
    /// The limits these flags describe (checked by `ServerConfig::validate`).
    pub fn limits(&self) -> anyhow::Result<TransportLimits> {
        Ok(TransportLimits {
            grpc_max_concurrent_streams: self.grpc_max_concurrent_streams,
            grpc_max_in_flight_per_connection: self.grpc_max_in_flight_per_connection,
            grpc_max_in_flight: self.grpc_max_in_flight,
            grpc_max_pending_resets: self.grpc_max_pending_resets,
            grpc_request_timeout: seconds("grpc-request-timeout-s", self.grpc_request_timeout_s)?,
            grpc_keepalive_interval: seconds(
                "grpc-keepalive-interval-s",
                self.grpc_keepalive_interval_s,
            )?,
            grpc_keepalive_timeout: seconds(
                "grpc-keepalive-timeout-s",
                self.grpc_keepalive_timeout_s,
            )?,
            tcp_keepalive: seconds("tcp-keepalive-s", self.tcp_keepalive_s)?,
            max_clock_streams: self.max_clock_streams,
            max_report_streams: self.max_report_streams,
            http_header_timeout: seconds("http-header-timeout-s", self.http_header_timeout_s)?,
            http_request_timeout: seconds("http-request-timeout-s", self.http_request_timeout_s)?,
            http_max_in_flight: self.http_max_in_flight,
            http_max_connections: self.http_max_connections,
            max_event_streams: self.max_event_streams,
            max_event_streams_per_ip: self.max_event_streams_per_ip,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        t: TransportArgs,
    }

    #[test]
    fn the_flag_defaults_are_the_library_defaults() {
        let cli = Cli::try_parse_from(["agdrp"]).unwrap();
        assert_eq!(cli.t.limits().unwrap(), TransportLimits::default());
    }

    #[test]
    fn a_negative_timeout_is_refused_with_its_flag() {
        let cli = Cli::try_parse_from(["agdrp", "--http-header-timeout-s=-1"]).unwrap();
        let e = cli.t.limits().unwrap_err().to_string();
        assert!(e.contains("--http-header-timeout-s"), "{e}");
    }
}
