//! This node's part in shared jobs: the work it holds (with the tokens that stop it) and what
//! wakes its workers (see `cluster`).

use std::collections::HashMap;
use std::sync::{Condvar, Mutex};
use std::time::Duration;

use crate::pipeline::CancelToken;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Table {
    Jobs,
    Edits,
}

impl Table {
    pub fn name(self) -> &'static str {
        match self {
            Table::Jobs => "jobs",
            Table::Edits => "edits",
        }
    }
}

/// This node's part in shared jobs.
pub struct Node {
    pub name: String,
    pub lease: Duration,
    /// Work this node runs now, with the token that stops it.
    pub held: Mutex<HashMap<String, (Table, CancelToken)>>,
    /// Bumped (and notified) when work may be waiting.
    wake: (Mutex<u64>, Condvar),
}

impl Node {
    pub fn new(name: String, lease: Duration) -> Self {
        Self { name, lease, held: Mutex::new(HashMap::new()), wake: (Mutex::new(0), Condvar::new()) }
    }

    pub fn lease_ms(&self) -> i64 {
        i64::try_from(self.lease.as_millis()).unwrap_or(i64::MAX / 4).max(1_000)
    }

    pub fn hold(&self, id: &str, table: Table, token: CancelToken) {
        if let Ok(mut h) = self.held.lock() {
            h.insert(id.to_owned(), (table, token));
        }
    }

    pub fn release(&self, id: &str) {
        if let Ok(mut h) = self.held.lock() {
            h.remove(id);
        }
    }

    pub fn poke(&self) {
        if let Ok(mut g) = self.wake.0.lock() {
            *g = g.wrapping_add(1);
            self.wake.1.notify_all();
        }
    }

    pub fn generation(&self) -> u64 {
        self.wake.0.lock().map(|g| *g).unwrap_or(0)
    }

    /// Waits until poked after `seen`, or `timeout`.
    pub fn wait(&self, seen: u64, timeout: Duration) {
        if let Ok(g) = self.wake.0.lock() {
            let _ = self.wake.1.wait_timeout_while(g, timeout, |g| *g == seen);
        }
    }
}
