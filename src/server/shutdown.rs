//! One shutdown signal for every task of the server (as mini-redis does it).
//!
//! [`Shutdown::fire`] broadcasts it once; each task holds a [`Listener`] and ends when it
//! hears it (or holds a [`Done`] when it ends by other means, like the persistence task, which
//! ends when the cell's durable queue closes). Every `Listener` and `Done` carries a clone of
//! one `mpsc::Sender`; [`Shutdown::complete`] drops the original and waits until the channel
//! reports that every clone is gone: every task has finished.

use std::time::Duration;
use tokio::sync::{broadcast, mpsc};

/// The signal and the completion channel.
pub struct Shutdown {
    notify: broadcast::Sender<()>,
    done_tx: mpsc::Sender<()>,
    done_rx: mpsc::Receiver<()>,
}

/// Hears the signal; its task counts as running while it exists.
pub struct Listener {
    fired: bool,
    notify: broadcast::Receiver<()>,
    _done: mpsc::Sender<()>,
}

/// Held by a task that ends by other means than the signal, so that shutdown waits for it.
pub struct Done(#[allow(dead_code)] mpsc::Sender<()>);

impl Default for Shutdown {
    fn default() -> Self {
        Self::new()
    }
}

impl Shutdown {
    pub fn new() -> Self {
        let (done_tx, done_rx) = mpsc::channel(1);
        Shutdown {
            notify: broadcast::channel(1).0,
            done_tx,
            done_rx,
        }
    }

    /// A listener for one task.
    pub fn listener(&self) -> Listener {
        Listener {
            fired: false,
            notify: self.notify.subscribe(),
            _done: self.done_tx.clone(),
        }
    }

    /// A completion guard for one task.
    pub fn done(&self) -> Done {
        Done(self.done_tx.clone())
    }

    /// Tells every listener (more than once is harmless).
    pub fn fire(&self) {
        let _ = self.notify.send(());
    }

    /// Fires, then waits up to `grace` for every task to finish; whether they all did.
    pub async fn complete(self, grace: Duration) -> bool {
        let Shutdown {
            notify,
            done_tx,
            mut done_rx,
        } = self;
        let _ = notify.send(());
        drop(done_tx);
        tokio::time::timeout(grace, done_rx.recv()).await.is_ok()
    }
}

impl Listener {
    /// Resolves once the signal has been given (at once if it was heard before).
    pub async fn recv(&mut self) {
        if self.fired {
            return;
        }
        // An error is a closed or lagged channel: the signal was given either way.
        let _ = self.notify.recv().await;
        self.fired = true;
    }
}
