//! The cluster tasks of one cell: publish its estimates and heartbeat, watch the others'.
//!
//! One supervisor connects (async-nats retries the first connection and reconnects after a
//! loss on its own), opens both buckets, and runs four loops until one of them ends (a
//! watcher whose stream broke, a bucket gone with its server's storage); then it waits a
//! second and opens everything again. Nothing here holds the cell: the publisher hears the
//! slots on the cell's broadcast (skipping ahead if it falls behind) and each put has a
//! timeout.

use super::codec::EstimateBatch;
use super::peers::Heartbeat;
use super::remote::{unix_ms, RemoteRoads};
use super::Cluster;
use crate::server::shutdown::Listener;
use crate::server::CellHandle;
use async_nats::jetstream::kv::{self, Operation, Store};
use futures_util::StreamExt;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::broadcast::error::RecvError;

/// How long a put may take before it is counted failed.
const PUT_TIMEOUT: Duration = Duration::from_secs(1);
/// How long the cell's estimates stay in the bucket unrenewed (a new cell reads them).
const ESTIMATES_MAX_AGE: Duration = Duration::from_secs(600);
/// How long a vehicle's session record outlives its last write (longer than any trip).
const SESSIONS_MAX_AGE: Duration = Duration::from_secs(6 * 3600);

pub(super) async fn run(cluster: Cluster, cell: CellHandle, mut stop: Listener) {
    let cfg = cluster.config().clone();
    // The connection gauge follows the client's events (its state watch is not updated on
    // every reconnect path).
    let connected = cluster.0.metrics.connected.clone();
    let client = match async_nats::ConnectOptions::new()
        .name(format!("agdrp-cell-{}", cfg.cell))
        .event_callback(move |event| {
            let connected = connected.clone();
            async move {
                match event {
                    async_nats::Event::Connected => connected.set(1),
                    async_nats::Event::Disconnected | async_nats::Event::Closed => connected.set(0),
                    _ => {}
                }
            }
        })
        .retry_on_initial_connect()
        .connection_timeout(Duration::from_secs(2))
        .request_timeout(Some(PUT_TIMEOUT))
        .ping_interval(Duration::from_secs(2))
        .connect(cfg.url.as_str())
        .await
    {
        Ok(c) => c,
        Err(e) => {
            tracing::error!(url = %cfg.url, error = %e, "NATS: bad address; the cell runs alone");
            return;
        }
    };
    let mut js = async_nats::jetstream::new(client.clone());
    js.set_timeout(PUT_TIMEOUT);
    let key = format!("cell-{}", cfg.cell);
    let mirror = tokio::spawn(mirror(cluster.clone()));
    let mut liveness: Option<Store> = None;
    loop {
        let opened = tokio::select! {
            o = open(&js, &cfg) => o,
            () = stop.recv() => break,
        };
        let (estimates, cells, sessions) = match opened {
            Ok(b) => b,
            Err(e) => {
                tracing::warn!(error = %e, "NATS: buckets not open yet; retrying");
                tokio::select! {
                    () = tokio::time::sleep(Duration::from_secs(1)) => continue,
                    () = stop.recv() => break,
                }
            }
        };
        tracing::info!(cell = cfg.cell, url = %cfg.url, "joined the city on NATS");
        liveness = Some(cells.clone());
        cluster.set_sessions(Some(sessions));
        tokio::select! {
            () = publish(&cluster, &cell, estimates.clone(), &key) => {},
            () = heartbeat(&cluster, &cell, cells.clone(), &key) => {},
            () = watch_estimates(&cluster, &cell, estimates) => {},
            () = watch_cells(&cluster, cells) => {},
            () = stop.recv() => break,
        }
        tracing::warn!("NATS: a cluster task ended; re-opening the buckets");
        cluster.set_sessions(None);
        tokio::select! {
            () = tokio::time::sleep(Duration::from_secs(1)) => {},
            () = stop.recv() => break,
        }
    }
    // A clean leave: the others mark this cell dead now rather than at the TTL.
    if let Some(cells) = liveness {
        let _ = tokio::time::timeout(PUT_TIMEOUT, cells.delete(&key)).await;
    }
    mirror.abort();
    cluster.0.metrics.connected.set(0);
}

/// Mirrors the peers' liveness into the gauges, whatever the buckets are doing.
async fn mirror(cluster: Cluster) {
    let cfg = &cluster.0.cfg;
    let m = &cluster.0.metrics;
    let mut every = tokio::time::interval(cfg.heartbeat.min(Duration::from_millis(250)));
    loop {
        every.tick().await;
        let now = Instant::now();
        for c in cfg.plan.cells() {
            let alive = c.id == cfg.cell || cluster.0.peers.alive(c.id, now);
            m.peer_alive
                .with_label_values(&[&c.id.to_string()])
                .set(i64::from(alive));
        }
    }
}

async fn open(
    js: &async_nats::jetstream::Context,
    cfg: &super::ClusterConfig,
) -> Result<(Store, Store, Store), async_nats::Error> {
    let bucket = |name: String, max_age| kv::Config {
        bucket: name,
        history: 1,
        max_age,
        storage: async_nats::jetstream::stream::StorageType::File,
        ..Default::default()
    };
    let e = get_or_create(
        js,
        bucket(format!("{}_estimates", cfg.name), ESTIMATES_MAX_AGE),
    )
    .await?;
    let c = get_or_create(js, bucket(format!("{}_cells", cfg.name), cfg.ttl)).await?;
    let s = get_or_create(
        js,
        bucket(format!("{}_sessions", cfg.name), SESSIONS_MAX_AGE),
    )
    .await?;
    Ok((e, c, s))
}

/// Opens the bucket, creating it if it is missing. Created as the stream a KV bucket is
/// (`KV_{bucket}` on `$KV.{bucket}.>`, one message per key, rollups, direct gets): async-nats'
/// own `create_key_value` first reads account fields that NATS 2.9 does not send.
async fn get_or_create(
    js: &async_nats::jetstream::Context,
    config: kv::Config,
) -> Result<Store, async_nats::Error> {
    use async_nats::jetstream::stream;
    if let Ok(s) = js.get_key_value(config.bucket.clone()).await {
        return Ok(s);
    }
    let created = js
        .create_stream(stream::Config {
            name: format!("KV_{}", config.bucket),
            subjects: vec![format!("$KV.{}.>", config.bucket)],
            max_messages_per_subject: config.history.max(1),
            max_bytes: -1,
            max_message_size: -1,
            max_age: config.max_age,
            storage: config.storage,
            allow_rollup: true,
            deny_delete: true,
            allow_direct: true,
            num_replicas: 1,
            discard: stream::DiscardPolicy::New,
            ..Default::default()
        })
        .await;
    // Another cell may have created it in between; if not, say why creating failed.
    match js.get_key_value(config.bucket).await {
        Ok(s) => Ok(s),
        Err(e) => Err(match created {
            Err(c) => c.into(),
            Ok(_) => e.into(),
        }),
    }
}

/// Puts the cell's own links' estimates after every slot.
async fn publish(cluster: &Cluster, cell: &CellHandle, store: Store, key: &str) {
    let own = cluster.0.cfg.plan.links_of(cluster.0.cfg.cell);
    let Some(mut slots) = cell.subscribe_slots() else {
        return std::future::pending().await;
    };
    let m = &cluster.0.metrics;
    loop {
        let ended = match slots.recv().await {
            Ok(e) => e,
            Err(RecvError::Lagged(_)) => continue,
            Err(RecvError::Closed) => return std::future::pending().await,
        };
        let batch = EstimateBatch {
            cell: cluster.0.cfg.cell,
            slot: ended.slot,
            published_unix_ms: unix_ms(),
            links: own
                .iter()
                .filter_map(|&l| ended.estimates.get(l.index()).map(|e| (l, *e)))
                .collect(),
        };
        let bytes = batch.encode();
        put(m, &store, key, bytes, "estimates").await;
    }
}

/// One put with its timeout, counted by `kind` (published, or failed: the next supersedes it).
async fn put(
    m: &super::metrics::ClusterMetrics,
    store: &Store,
    key: &str,
    bytes: Vec<u8>,
    kind: &str,
) {
    let n = bytes.len() as u64;
    match tokio::time::timeout(PUT_TIMEOUT, store.put(key, bytes.into())).await {
        Ok(Ok(_)) => {
            m.published.with_label_values(&[kind]).inc();
            m.published_bytes.with_label_values(&[kind]).inc_by(n);
        }
        _ => m.publish_failed.with_label_values(&[kind]).inc(),
    }
}

/// Renews the cell's heartbeat.
async fn heartbeat(cluster: &Cluster, cell: &CellHandle, store: Store, key: &str) {
    let cfg = &cluster.0.cfg;
    let m = &cluster.0.metrics;
    let mut every = tokio::time::interval(cfg.heartbeat);
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        every.tick().await;
        let beat = Heartbeat {
            cell: cfg.cell,
            grpc: cfg.advertise_grpc.clone(),
            http: cfg.advertise_http.clone(),
            started_unix_ms: cluster.0.started_unix_ms,
            slot: cell.slot().unwrap_or(0),
            vehicles: cell.attached(),
            handovers: cell.trips().handovers(),
        };
        let Ok(bytes) = serde_json::to_vec(&beat) else {
            continue;
        };
        put(m, &store, key, bytes, "heartbeat").await;
    }
}

/// Keeps the newest batch of every other cell for the cell to plan with.
async fn watch_estimates(cluster: &Cluster, cell: &CellHandle, store: Store) {
    let Ok(mut w) = store.watch_all().await else {
        return;
    };
    let (own, links) = (cluster.0.cfg.cell, cell.network().num_links());
    let m = &cluster.0.metrics;
    while let Some(entry) = w.next().await {
        let Ok(entry) = entry else { return };
        if entry.operation != Operation::Put {
            continue;
        }
        let batch = match EstimateBatch::decode(&entry.value, links) {
            Ok(b) if entry.key == format!("cell-{}", b.cell) => b,
            Ok(_) | Err(_) => {
                m.refused.with_label_values(&["estimates"]).inc();
                continue;
            }
        };
        let id = batch.cell;
        if id == own || cluster.0.cfg.plan.cell(id).is_none() {
            continue;
        }
        let label = id.to_string();
        m.received.with_label_values(&[&label]).inc();
        m.received_bytes
            .with_label_values(&[&label])
            .inc_by(entry.value.len() as u64);
        let lag = (unix_ms() - batch.published_unix_ms).max(0) as f64 / 1000.0;
        m.estimate_lag.with_label_values(&[&label]).set(lag);
        m.estimate_delay.observe(lag);
        cluster.0.remote.send_modify(|roads| {
            let mut next = RemoteRoads::clone(roads);
            if let (Some(slot), Some(l)) = (
                next.by_cell.get_mut(id as usize),
                next.lag_s.get_mut(id as usize),
            ) {
                *slot = Some(Arc::new(batch));
                *l = Some(lag);
            }
            *roads = Arc::new(next);
        });
    }
}

/// Follows the other cells' heartbeats. A healthy watch hears this cell's own heartbeat every
/// `--cell-heartbeat-ms`; one silent for the TTL is stuck (seen once under load: the estimates
/// flowing, no heartbeat delivered for seconds), so it ends and the buckets are re-opened.
async fn watch_cells(cluster: &Cluster, store: Store) {
    let Ok(mut w) = store.watch_all().await else {
        return;
    };
    let silent = cluster.0.cfg.ttl;
    loop {
        let Ok(next) = tokio::time::timeout(silent, w.next()).await else {
            tracing::warn!(
                ?silent,
                "NATS: the cells watch heard nothing, not even this cell; re-opening it"
            );
            return;
        };
        let Some(entry) = next else { return };
        let Ok(entry) = entry else { return };
        let id = entry
            .key
            .strip_prefix("cell-")
            .and_then(|s| s.parse::<u32>().ok());
        match entry.operation {
            Operation::Put => match serde_json::from_slice::<Heartbeat>(&entry.value) {
                Ok(beat) if Some(beat.cell) == id => {
                    // Heard when the server stored it, not when this watch replayed it.
                    let age_ns = (time_now_ns() - entry.created.unix_timestamp_nanos()).max(0);
                    let age = Duration::from_nanos(age_ns.min(u64::MAX as i128) as u64);
                    let now = Instant::now();
                    cluster
                        .0
                        .peers
                        .heard(beat, now.checked_sub(age).unwrap_or(now));
                }
                _ => cluster
                    .0
                    .metrics
                    .refused
                    .with_label_values(&["heartbeat"])
                    .inc(),
            },
            Operation::Delete | Operation::Purge => {
                if let Some(id) = id {
                    cluster.0.peers.left(id);
                }
            }
        }
    }
}

fn time_now_ns() -> i128 {
    i128::from(unix_ms()) * 1_000_000
}
