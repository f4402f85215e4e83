//! The real binary, `agdrp serve --scenario tiny` on 127.0.0.1:0 with its stderr captured line
//! by line, for the tests that must see what it logs (the abuse tests: no secret in any line).

use super::server::within;
use super::vehicles::Vehicles;
use agdrp::api::pb::admin_client::AdminClient;
use agdrp::api::pb::base_station_client::BaseStationClient;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use tonic::transport::Channel;

pub const LIMIT: Duration = Duration::from_secs(20);

/// The `agdrp` binary under test: this build's, or `AGDRP_TEST_BIN` (a long campaign runs a
/// copy, so that a rebuild meanwhile does not swap the binary under it).
pub fn agdrp_bin() -> std::path::PathBuf {
    std::env::var_os("AGDRP_TEST_BIN")
        .map(Into::into)
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_agdrp").into())
}

/// `agdrp serve --scenario tiny` on free ports, with its stderr kept line by line.
pub struct Serve {
    child: Child,
    pub grpc: SocketAddr,
    pub http: SocketAddr,
    log: Arc<Mutex<Vec<String>>>,
}

/// Starts `agdrp serve` (on `tiny` unless `args` name a scenario) with `args` and `AGDRP_ADMIN_TOKEN=token`; the child and its log.
pub fn spawn(
    token: Option<&str>,
    args: &[&str],
) -> (Child, mpsc::Receiver<String>, Arc<Mutex<Vec<String>>>) {
    let mut cmd = Command::new(agdrp_bin());
    cmd.arg("serve");
    if !args.contains(&"--scenario") {
        cmd.args(["--scenario", "tiny"]);
    }
    // Defaults the caller's own flags replace.
    for (flag, value) in [
        ("--grpc", "127.0.0.1:0"),
        ("--http", "127.0.0.1:0"),
        ("--database", "none"),
        ("--time-scale", "10"),
    ] {
        if !args.contains(&flag) {
            cmd.args([flag, value]);
        }
    }
    cmd.args(args)
        .env("AGDRP_LOG", "info")
        .env_remove("AGDRP_ADMIN_TOKEN")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if let Some(t) = token {
        cmd.env("AGDRP_ADMIN_TOKEN", t);
    }
    let mut child = cmd.spawn().expect("agdrp serve starts");
    let stderr = child.stderr.take().expect("a stderr pipe");
    let (tx, rx) = mpsc::channel();
    let log = Arc::new(Mutex::new(Vec::new()));
    let keep = log.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            keep.lock().unwrap().push(line.clone());
            let _ = tx.send(line);
        }
    });
    (child, rx, log)
}

/// The address after `key=` in `line`.
fn addr_after(line: &str, key: &str) -> Option<SocketAddr> {
    line.split(key)
        .nth(1)?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

impl Drop for Serve {
    /// A test that fails (or forgets to stop it) leaves no server behind.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Serve {
    /// Starts it and waits (bounded) until it serves.
    pub fn start(token: Option<&str>, args: &[&str]) -> Serve {
        let (child, rx, log) = spawn(token, args);
        let (mut grpc, mut http, mut serving) = (None, None, false);
        while grpc.is_none() || !serving {
            let line = rx.recv_timeout(LIMIT).expect("a log line within 20 s");
            if line.contains("agdrp serve") {
                grpc = addr_after(&line, "grpc=");
                http = addr_after(&line, "http=");
            }
            serving |= line.contains("serving");
        }
        Serve {
            child,
            grpc: grpc.expect("the gRPC address"),
            http: http.expect("the HTTP address"),
            log,
        }
    }

    pub async fn admin(&self) -> AdminClient<Channel> {
        within(AdminClient::connect(format!("http://{}", self.grpc)))
            .await
            .expect("connected")
    }

    /// A vehicle client (it keeps the session tokens its attaches get).
    pub async fn vehicles(&self) -> Vehicles {
        Vehicles::new(
            within(BaseStationClient::connect(format!("http://{}", self.grpc)))
                .await
                .expect("connected"),
        )
    }

    /// Its log so far.
    pub fn log(&self) -> Vec<String> {
        self.log.lock().unwrap().clone()
    }

    /// Kills it with SIGKILL (no shutdown of any kind runs) and reaps it; returns its log.
    pub fn kill(mut self) -> Vec<String> {
        self.child.kill().expect("SIGKILL");
        let _ = self.child.wait();
        let log = self.log.lock().unwrap().clone();
        log
    }

    /// Stops it with SIGTERM; it must exit 0. Returns its whole log.
    pub fn stop(mut self) -> Vec<String> {
        let kill = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let deadline = Instant::now() + LIMIT;
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "serve did not exit on SIGTERM");
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(status.success(), "{status:?}");
        std::thread::sleep(Duration::from_millis(100)); // the reader thread's last lines
        let log = self.log.lock().unwrap().clone();
        log
    }
}

/// The value of the sample `name{labels}` in a Prometheus scrape.
pub fn sample(scrape: &str, series: &str) -> f64 {
    scrape
        .lines()
        .find(|l| l.starts_with(series) && l[series.len()..].starts_with(' '))
        .and_then(|l| l.rsplit_once(' '))
        .and_then(|(_, v)| v.parse().ok())
        .unwrap_or_else(|| panic!("no sample {series} in the scrape"))
}

/// A TCP port free now (for a server that must come back on the same address).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("a free port")
        .local_addr()
        .expect("its address")
        .port()
}

/// `agdrp serve` flags that lift the admission limits, for a load generator's fleet.
pub const OPEN_LIMITS: [&str; 6] = [
    "--max-vehicles",
    "1000",
    "--max-vehicles-per-peer",
    "1000",
    "--attach-rate-per-peer",
    "1000",
];
