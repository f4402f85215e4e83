//! A real `nats-server` with JetStream for the multi-cell tests: its own free port and a fresh
//! store directory per test, killed when dropped. The binary is Debian's `nats-server`
//! (scripts/install-test-deps), or `AGDRP_NATS_SERVER`.

use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Nats {
    child: Option<Child>,
    pub port: u16,
    store: tempfile::TempDir,
}

/// The nats-server binary.
pub fn nats_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("AGDRP_NATS_SERVER") {
        return p.into();
    }
    for p in ["/usr/sbin/nats-server", "/usr/bin/nats-server"] {
        if std::path::Path::new(p).exists() {
            return p.into();
        }
    }
    "nats-server".into()
}

impl Nats {
    /// Starts one on a free port and waits (bounded) until it accepts connections.
    pub fn start() -> Nats {
        let mut n = Nats {
            child: None,
            port: super::serve::free_port(),
            store: tempfile::tempdir().expect("a store dir"),
        };
        n.launch();
        n
    }

    fn launch(&mut self) {
        let child = Command::new(nats_bin())
            .args([
                "-js",
                "-a",
                "127.0.0.1",
                "-p",
                &self.port.to_string(),
                "-sd",
            ])
            .arg(self.store.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("nats-server starts (scripts/install-test-deps installs it)");
        self.child = Some(child);
        let deadline = Instant::now() + Duration::from_secs(10);
        while TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(
                Instant::now() < deadline,
                "nats-server did not listen within 10 s"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    /// Kills it (SIGKILL) and leaves it down.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Starts it again on the same port and store (its buckets come back).
    pub fn restart(&mut self) {
        self.kill();
        self.launch();
    }
}

impl Drop for Nats {
    fn drop(&mut self) {
        self.kill();
    }
}
