//! `agdrp loadgen --journal FILE`: one line per trip start or end the server acknowledged.
//!
//! What a vehicle was told is what the server promised to keep: the crash campaign
//! (`tests/crash.rs`, docs/PERSISTENCE.md) compares these lines with the database after a
//! SIGKILL. Each line is written with one `write` call on a file opened for appending, right
//! after the answer arrives, so a line is either whole or absent, whatever kills the process:
//!
//! ```text
//! <ms since the epoch> <attach|arrived|detached> <vehicle id> <session id>
//! ```

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::Path;

/// What the server acknowledged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Acked {
    Attach,
    Arrived,
    Detached,
}

impl Acked {
    pub fn word(self) -> &'static str {
        match self {
            Acked::Attach => "attach",
            Acked::Arrived => "arrived",
            Acked::Detached => "detached",
        }
    }

    pub fn parse(word: &str) -> Option<Self> {
        [Acked::Attach, Acked::Arrived, Acked::Detached]
            .into_iter()
            .find(|a| a.word() == word)
    }
}

/// One line of a journal.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    pub at_ms: i64,
    pub what: Acked,
    pub vehicle: String,
    pub session: String,
}

impl Entry {
    /// Parses one line (None for a malformed one).
    pub fn parse(line: &str) -> Option<Entry> {
        let mut w = line.split(' ');
        let e = Entry {
            at_ms: w.next()?.parse().ok()?,
            what: Acked::parse(w.next()?)?,
            vehicle: w.next()?.to_owned(),
            session: w.next()?.to_owned(),
        };
        w.next().is_none().then_some(e)
    }
}

/// Reads every well-formed line of the journal at `path`.
pub fn read(path: &Path) -> std::io::Result<Vec<Entry>> {
    Ok(std::fs::read_to_string(path)?
        .lines()
        .filter_map(Entry::parse)
        .collect())
}

/// An open journal (appending).
pub struct Journal(File);

impl Journal {
    pub fn open(path: &Path) -> std::io::Result<Self> {
        OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map(Journal)
    }

    /// Appends one line (an error is logged, not fatal: the load goes on).
    pub fn log(&mut self, what: Acked, vehicle: &str, session: &str) {
        let line = format!(
            "{} {} {vehicle} {session}\n",
            crate::api::now_ms(),
            what.word()
        );
        if let Err(e) = self.0.write_all(line.as_bytes()) {
            tracing::warn!(error = %e, "journal write failed");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_journal_line_round_trips_and_a_torn_one_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("j");
        let mut j = Journal::open(&p).unwrap();
        j.log(Acked::Attach, "v-1", "abc-1");
        j.log(Acked::Arrived, "v-1", "abc-1");
        std::fs::OpenOptions::new()
            .append(true)
            .open(&p)
            .unwrap()
            .write_all(b"17 attach v-2")
            .unwrap();
        let e = read(&p).unwrap();
        assert_eq!(e.len(), 2);
        assert_eq!((e[0].what, e[1].what), (Acked::Attach, Acked::Arrived));
        assert_eq!(
            (e[1].vehicle.as_str(), e[1].session.as_str()),
            ("v-1", "abc-1")
        );
    }
}
