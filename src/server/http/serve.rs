//! Serving the HTTP listener connection by connection, with the transport limits
//! `axum::serve` has no knobs for (docs/OVERLOAD.md).
//!
//! [`Serve::run`] accepts connections and serves the router on each with hyper's HTTP/1
//! server: a client must send each request's whole header within the header timeout, or the
//! connection is closed (slowloris: a few hundred connections that dribble a header byte a
//! minute would otherwise hold a task and a socket each for ever; counted as
//! `agdrp_http_shed_total{reason="header_timeout"}` unless the connection was merely idle
//! after a request). A connection beyond the connection cap is accepted and closed at once
//! (`reason="connections"`): shed, not left to wait in the kernel's backlog. The peer's address
//! reaches the handlers as `ConnectInfo<SocketAddr>` (the admin API throttles by it, the event
//! streams are capped by it). On the stop signal the listener closes, every connection is
//! told to finish its request in flight and close, and [`Serve::run`] returns when all have;
//! dropping its future (the server's grace ran out) closes them all.

use axum::extract::ConnectInfo;
use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use prometheus::{IntCounter, IntGauge};
use std::future::Future;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio::task::JoinSet;
use tower_service::Service;

/// How the HTTP listener is served.
pub struct Serve {
    header_timeout: Duration,
    max_connections: usize,
    refused: IntCounter,
    header_timeouts: IntCounter,
    open: IntGauge,
}

impl Serve {
    /// With the limits of `t`, counting in the cell's `m`.
    pub fn new(
        t: &crate::server::limits::TransportLimits,
        m: &crate::server::metrics::Metrics,
    ) -> Self {
        Serve {
            header_timeout: t.http_header_timeout,
            max_connections: t.http_max_connections,
            refused: m.http_shed.with_label_values(&["connections"]),
            header_timeouts: m.http_shed.with_label_values(&["header_timeout"]),
            open: m.http_connections.clone(),
        }
    }

    /// Serves `app` on `listener` until `stop` resolves and every connection has closed.
    pub async fn run(
        self,
        listener: TcpListener,
        app: Router,
        stop: impl Future<Output = ()>,
    ) -> std::io::Result<()> {
        let mut h1 = hyper::server::conn::http1::Builder::new();
        h1.timer(TokioTimer::new())
            .header_read_timeout(self.header_timeout);
        let (tx, rx) = watch::channel(false);
        let mut conns = JoinSet::new();
        let mut stop = std::pin::pin!(stop);
        loop {
            let (stream, peer) = tokio::select! {
                () = &mut stop => break,
                r = listener.accept() => match r {
                    Ok(c) => c,
                    Err(e) => {
                        accept_failed(e).await;
                        continue;
                    }
                },
            };
            while conns.try_join_next().is_some() {}
            if conns.len() >= self.max_connections {
                self.refused.inc();
                tracing::debug!(%peer, cap = self.max_connections, "HTTP connection refused");
                drop(stream);
                continue;
            }
            let c = Connection {
                stream,
                peer,
                app: app.clone(),
                h1: h1.clone(),
                stop: rx.clone(),
                header_timeouts: self.header_timeouts.clone(),
                open: OpenGuard::new(&self.open),
            };
            conns.spawn(c.serve());
        }
        drop(listener); // refuse new connections from here
        let _ = tx.send(true);
        while conns.join_next().await.is_some() {}
        Ok(())
    }
}

/// What `axum::serve` does with a failed accept: a per-connection error is skipped; anything
/// else (out of file descriptors) is logged and the loop pauses before the next try.
async fn accept_failed(e: std::io::Error) {
    use std::io::ErrorKind::*;
    if matches!(
        e.kind(),
        ConnectionRefused | ConnectionAborted | ConnectionReset
    ) {
        return;
    }
    tracing::error!(error = %e, "HTTP accept failed");
    tokio::time::sleep(Duration::from_secs(1)).await;
}

/// Counts a connection in `agdrp_http_connections_open` while it lives.
struct OpenGuard(IntGauge);

impl OpenGuard {
    fn new(g: &IntGauge) -> Self {
        g.inc();
        OpenGuard(g.clone())
    }
}

impl Drop for OpenGuard {
    fn drop(&mut self) {
        self.0.dec();
    }
}

/// One accepted connection.
struct Connection {
    stream: TcpStream,
    peer: SocketAddr,
    app: Router,
    h1: hyper::server::conn::http1::Builder,
    stop: watch::Receiver<bool>,
    header_timeouts: IntCounter,
    open: OpenGuard,
}

impl Connection {
    async fn serve(self) {
        let Connection {
            stream,
            peer,
            app,
            h1,
            mut stop,
            header_timeouts,
            open: _open,
        } = self;
        // Small answers and SSE frames: do not wait for the peer's delayed ACK.
        let _ = stream.set_nodelay(true);
        let served = Arc::new(AtomicBool::new(false));
        let seen = served.clone();
        let svc = hyper::service::service_fn(move |mut req: http::Request<Incoming>| {
            seen.store(true, Ordering::Relaxed);
            req.extensions_mut().insert(ConnectInfo(peer));
            app.clone().call(req)
        });
        let mut conn = std::pin::pin!(h1.serve_connection(TokioIo::new(stream), svc));
        let stopping = async move {
            // The watch's guard is dropped here, before the connection is awaited again.
            let _ = stop.wait_for(|s| *s).await.map(|_| ());
        };
        let r = tokio::select! {
            r = conn.as_mut() => r,
            () = stopping => {
                conn.as_mut().graceful_shutdown();
                conn.await
            }
        };
        if let Err(e) = r {
            // A timeout after a request is an idle keep-alive connection closing, not an attack.
            if e.is_timeout() && !served.load(Ordering::Relaxed) {
                header_timeouts.inc();
                tracing::debug!(%peer, "HTTP connection closed: no full header in time");
            } else {
                tracing::debug!(%peer, error = %e, "HTTP connection ended with an error");
            }
        }
    }
}
