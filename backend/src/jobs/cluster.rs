//! Shared jobs: several nodes (`serve --database ... --store ...` API nodes, `zeroscene worker`
//! workers) on one PostgreSQL database and one object store.
//!
//! - **Claims.** A worker takes the oldest queued job (then edit) with `SELECT ... FOR UPDATE
//!   SKIP LOCKED`, in the same transaction as the move to `running`, which counts an attempt and
//!   writes a lease: this node's name and an expiry.
//! - **Leases.** A heartbeat renews every lease this node holds four times per lease period. A
//!   renewal that finds the job no longer `running` under this node (cancelled from any API
//!   node, or taken over) cancels the local run. A node that dies stops renewing: when its
//!   lease runs out, the job is claimed again and resumes from its last completed stage (the
//!   checkpoint is in the object store), with a `resumed` event. Only the lease holder can
//!   finish a job, so none completes twice.
//! - **Poison.** A job (or edit) claimed [`MAX_ATTEMPTS`] times without finishing ends `failed`
//!   (`interrupted`) instead of taking down another worker.
//! - **Events.** Every event insert sends `NOTIFY zeroscene_events '<scene>'` at commit; each node
//!   LISTENs and wakes its event streams, so any API node streams any job live. Inserts of jobs
//!   and edits send `NOTIFY zeroscene_work`, which wakes idle workers (they also poll each second).
//! - **Order of edits.** An edit is claimed only when no earlier edit of its scene is queued or
//!   running, so a scene's edits run one after the other, in order, whichever nodes run them;
//!   document changes take a database lock per scene ([`super::db::Db::hold_lock`]).
//!
//! Lease expiry compares the clocks of different nodes: keep them synchronised (NTP); the
//! default lease (30 s) leaves room for ordinary drift.

use std::sync::{Arc, Weak};
use std::time::Duration;

use zeroscene_api::events::{JobEvent, StatusEvent};

use super::db::{vals, Dialect, Tx};
use super::edit_store::{edit_from_row, status_if_idle_tx, EDIT_COLUMNS};
use super::edits::EditStep;
use super::node::{Node, Table};
use super::store::{append_event_tx, now_ms, Store, StoreError, EVENTS_CHANNEL, WORK_CHANNEL};
use super::{edit_event_json, event_json, Inner, JobStatus, Jobs, MAX_ATTEMPTS};
use crate::pipeline::CancelToken;

/// A default node name: host, process id and a random part.
pub fn node_name() -> String {
    let host = std::env::var("HOSTNAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/etc/hostname").ok())
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "node".to_owned());
    format!("{host}-{}-{:06x}", std::process::id(), rand::random::<u32>() & 0xff_ffff)
}

/// What a claim got.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum Claimed {
    /// A scene job; `taken_over` when its previous holder's lease ran out.
    Job {
        id: String,
        taken_over: bool,
    },
    Edit {
        id: String,
        taken_over: bool,
    },
}

fn claimable(table: &str, order: &str, skip: &str, extra: &str) -> String {
    format!(
        "SELECT id, status, attempts FROM {table} e WHERE (e.status = 'queued' OR (e.status = 'running' AND e.lease_expires_ms < ?1)){extra}
         ORDER BY e.created_ms, e.{order} LIMIT 1{skip}"
    )
}

/// Claims the oldest claimable job, else the oldest claimable edit, for `node` (one
/// transaction); work claimed too often ends `failed` on the way.
///
/// # Errors
/// [`StoreError`] from the database.
pub(super) fn claim(store: &Store, node: &str, lease_ms: i64) -> Result<Option<Claimed>, StoreError> {
    let node = node.to_owned();
    store.db().run(move |tx| {
        let now = now_ms();
        let skip = if tx.dialect() == Dialect::Postgres { " FOR UPDATE SKIP LOCKED" } else { "" };
        let order = tx.dialect().insertion_order();
        let jobs_sql = claimable("jobs", order, skip, "");
        // No earlier edit of the same scene still to run or running (a scene's edits run in order).
        let edits_sql = claimable(
            "edits",
            order,
            skip,
            &format!(
                " AND NOT EXISTS (SELECT 1 FROM edits o WHERE o.scene_id = e.scene_id AND o.id <> e.id AND (
                    (o.status = 'running' AND o.lease_expires_ms >= ?1)
                    OR (o.status IN ('queued', 'running') AND (o.created_ms < e.created_ms OR (o.created_ms = e.created_ms AND o.{order} < e.{order})))))"
            ),
        );
        for (table, sql) in [(Table::Jobs, &jobs_sql), (Table::Edits, &edits_sql)] {
            while let Some(r) = tx.query_opt(sql, &vals![now])? {
                let (id, status, attempts) = (r.text(0)?, r.text(1)?, r.i64(2)?);
                if attempts >= MAX_ATTEMPTS {
                    give_up(tx, table, &id, attempts, now)?;
                    continue;
                }
                tx.exec(
                    &format!(
                        "UPDATE {} SET status = 'running', attempts = attempts + 1, lease_owner = ?2, lease_expires_ms = ?3, updated_ms = ?4 WHERE id = ?1",
                        table.name()
                    ),
                    &vals![&id, &node, now + lease_ms, now],
                )?;
                let taken_over = status == "running";
                return Ok(Some(match table {
                    Table::Jobs => Claimed::Job { id, taken_over },
                    Table::Edits => Claimed::Edit { id, taken_over },
                }));
            }
        }
        Ok(None)
    })
}

/// Ends work that was claimed `attempts` times without finishing.
fn give_up(tx: &mut dyn Tx, table: Table, id: &str, attempts: i64, now: i64) -> Result<(), StoreError> {
    let reason = format!("the worker running it stopped {attempts} times; not retried again");
    tx.exec(
        &format!(
            "UPDATE {} SET status = 'failed', updated_ms = ?2, error = ?3, error_code = 'interrupted', lease_owner = NULL WHERE id = ?1",
            table.name()
        ),
        &vals![id, now, &reason],
    )?;
    match table {
        Table::Jobs => {
            append_event_tx(tx, id, &event_json(&JobEvent::Status(StatusEvent::failed(reason, "interrupted"))))?;
        }
        Table::Edits => {
            if let Some(r) = tx.query_opt(&format!("SELECT {EDIT_COLUMNS} FROM edits WHERE id = ?1"), &vals![id])? {
                let row = edit_from_row(&r)?;
                let step = EditStep {
                    stage: "restart".to_owned(),
                    fraction: 0.0,
                    message: reason,
                    implementation: None,
                    file: None,
                };
                append_event_tx(tx, &row.scene_id, &edit_event_json(&row, JobStatus::Failed, &step))?;
                status_if_idle_tx(tx, &row.scene_id)?;
            }
        }
    }
    Ok(())
}

/// Renews this node's lease on `id`; false when the work is no longer running under it.
fn renew(store: &Store, table: Table, id: &str, node: &str, lease_ms: i64) -> Result<bool, StoreError> {
    let p = vals![id, node, now_ms() + lease_ms];
    let sql = format!(
        "UPDATE {} SET lease_expires_ms = ?3 WHERE id = ?1 AND lease_owner = ?2 AND status = 'running'",
        table.name()
    );
    Ok(store.db().run(move |tx| tx.exec(&sql, &p))? > 0)
}

/// Starts this node's claiming workers (`config.workers` of them), its heartbeat and its
/// listener.
///
/// # Errors
/// [`StoreError::Io`] when a thread cannot be started.
impl Jobs {
    pub(super) fn start_cluster_threads(&self) -> Result<(), StoreError> {
        start_threads(self)
    }
}

fn start_threads(jobs: &Jobs) -> Result<(), StoreError> {
    let spawn = |name: String, f: Box<dyn FnOnce() + Send>| {
        std::thread::Builder::new()
            .name(name)
            .spawn(f)
            .map(|_| ())
            .map_err(|source| StoreError::Io { path: "<cluster thread>".into(), source })
    };
    for i in 0..jobs.0.config.workers {
        let weak = Arc::downgrade(&jobs.0);
        spawn(format!("zs-claim-{i}"), Box::new(move || claim_loop(&weak)))?;
    }
    let weak = Arc::downgrade(&jobs.0);
    spawn("zs-lease".to_owned(), Box::new(move || heartbeat(&weak)))?;
    if let Some(url) = jobs.0.store.db().postgres_url().map(str::to_owned) {
        let weak = Arc::downgrade(&jobs.0);
        spawn("zs-listen".to_owned(), Box::new(move || listen(&weak, &url)))?;
    }
    Ok(())
}

fn claim_loop(weak: &Weak<Inner>) {
    loop {
        let Some(inner) = weak.upgrade() else { return };
        let jobs = Jobs(inner);
        let Some(node) = jobs.0.cluster.as_ref() else { return };
        let seen = node.generation();
        match claim(&jobs.0.store, &node.name, node.lease_ms()) {
            Ok(Some(Claimed::Job { id, taken_over })) => jobs.run_claimed_job(&id, taken_over),
            Ok(Some(Claimed::Edit { id, taken_over })) => jobs.run_claimed_edit(&id, taken_over),
            Ok(None) => {
                // Hold no strong reference while idle, so a dropped job system stops.
                let node_wait = |jobs: &Jobs| {
                    if let Some(n) = jobs.0.cluster.as_ref() {
                        n.wait(seen, Duration::from_secs(1));
                    }
                };
                node_wait(&jobs);
            }
            Err(e) => {
                eprintln!("zeroscene: claiming work: {e}");
                drop(jobs);
                std::thread::sleep(Duration::from_secs(1));
            }
        }
    }
}

fn heartbeat(weak: &Weak<Inner>) {
    loop {
        let period = match weak.upgrade() {
            Some(inner) => inner.cluster.as_ref().map_or(Duration::from_secs(1), |n| n.lease / 4),
            None => return,
        };
        std::thread::sleep(period.max(Duration::from_millis(250)));
        let Some(inner) = weak.upgrade() else { return };
        let Some(node) = inner.cluster.as_ref() else { return };
        let held: Vec<(String, Table, CancelToken)> = node
            .held
            .lock()
            .map(|h| h.iter().map(|(id, (t, tok))| (id.clone(), *t, tok.clone())).collect())
            .unwrap_or_default();
        for (id, table, token) in held {
            match renew(&inner.store, table, &id, &node.name, node.lease_ms()) {
                Ok(true) => {}
                // Cancelled from an API node, or taken over: stop the local run.
                Ok(false) => token.cancel(),
                Err(e) => eprintln!("zeroscene: renewing the lease of {id}: {e}"),
            }
        }
    }
}

fn listen(weak: &Weak<Inner>, url: &str) {
    loop {
        if weak.strong_count() == 0 {
            return;
        }
        let Ok(mut client) = postgres::Client::connect(url, postgres::NoTls) else {
            std::thread::sleep(Duration::from_secs(1));
            continue;
        };
        if client.batch_execute(&format!("LISTEN {EVENTS_CHANNEL}; LISTEN {WORK_CHANNEL}")).is_err() {
            std::thread::sleep(Duration::from_secs(1));
            continue;
        }
        // Notifications may have been missed while disconnected: wake everything once.
        if let Some(inner) = weak.upgrade() {
            let _ = inner.notify.send(String::new());
            if let Some(n) = inner.cluster.as_ref() {
                n.poke();
            }
        }
        loop {
            let Some(inner) = weak.upgrade() else { return };
            let mut broken = false;
            {
                let mut notes = client.notifications();
                // Each notification is passed on as it comes; the wait ends after 500 ms of quiet.
                let mut it = notes.timeout_iter(Duration::from_millis(500));
                loop {
                    match postgres::fallible_iterator::FallibleIterator::next(&mut it) {
                        Ok(Some(n)) if n.channel() == EVENTS_CHANNEL => {
                            let _ = inner.notify.send(n.payload().to_owned());
                        }
                        Ok(Some(_)) => {
                            if let Some(node) = inner.cluster.as_ref() {
                                node.poke();
                            }
                        }
                        Ok(None) => break,
                        Err(_) => {
                            broken = true;
                            break;
                        }
                    }
                }
            }
            drop(inner);
            if broken || client.is_closed() {
                break;
            }
        }
    }
}

impl Jobs {
    /// Runs a claimed scene job (its row already `running` under this node's lease).
    /// The token that stops claimed work `id`, known to the heartbeat and to local cancels.
    fn hold_claimed(&self, node: &Node, id: &str, table: Table) -> CancelToken {
        let token = CancelToken::default();
        node.hold(id, table, token.clone());
        if let Ok(mut t) = self.0.tokens.lock() {
            t.insert(id.to_owned(), token.clone());
        }
        token
    }

    fn run_claimed_job(&self, id: &str, taken_over: bool) {
        let Some(node) = self.0.cluster.as_ref() else { return };
        let token = self.hold_claimed(node, id, Table::Jobs);
        let row = match self.0.store.get(id) {
            Ok(Some(r)) => r,
            _ => {
                node.release(id);
                return self.finish_job(id);
            }
        };
        if taken_over {
            let on = format!(" on {}", node.name);
            self.emit(id, JobEvent::Resumed(self.resumed_event(id, "the worker running this job stopped", &on)));
        }
        self.emit(
            id,
            JobEvent::Status(StatusEvent { attempt: Some(row.attempts), ..StatusEvent::new(JobStatus::Running) }),
        );
        self.run_job_body(id, &row, &token, Some(&node.name));
        node.release(id);
    }

    /// Runs a claimed edit (its row already `running` under this node's lease).
    fn run_claimed_edit(&self, id: &str, taken_over: bool) {
        let Some(node) = self.0.cluster.as_ref() else { return };
        let token = self.hold_claimed(node, id, Table::Edits);
        if let Ok(Some(row)) = self.0.store.get_edit(id) {
            if taken_over {
                let step = EditStep {
                    stage: "restart".to_owned(),
                    fraction: 0.0,
                    message: format!(
                        "the worker running this edit stopped; it runs again on {} from its stored input",
                        node.name
                    ),
                    implementation: None,
                    file: None,
                };
                self.edit_progress(&row, step);
            }
            self.run_edit_body(&row, &token, row.attempts);
        }
        if let Ok(mut t) = self.0.tokens.lock() {
            t.remove(id);
        }
        node.release(id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_names_differ() {
        assert_ne!(node_name(), node_name());
    }

    /// The claim rules on the SQLite implementation of the same queries (PostgreSQL adds `SKIP
    /// LOCKED`; `backend/tests/cluster.rs` runs them on a real server).
    #[test]
    fn claims_take_queued_then_expired_work_and_give_up_on_poison() {
        use super::super::store::{new_job_id, JobParams};
        let dir = std::env::temp_dir().join(format!("zs-claim-{}", new_job_id()));
        let store = Store::open(&dir).unwrap();
        let (queued, expired, poison) = (new_job_id(), new_job_id(), new_job_id());
        for id in [&poison, &expired, &queued] {
            store.insert(id, &JobParams::default(), None).unwrap();
        }
        let set = |id: &str, attempts: i64, expires: i64| {
            let p = vals![id, attempts, expires];
            store
                .db()
                .run(move |tx| {
                    tx.exec(
                        "UPDATE jobs SET status = 'running', attempts = ?2, lease_owner = 'gone', lease_expires_ms = ?3 WHERE id = ?1",
                        &p,
                    )
                })
                .unwrap();
        };
        // Poison: claimed 3 times already, its holder gone; expired: one attempt, holder gone.
        set(&poison, MAX_ATTEMPTS, 0);
        set(&expired, 1, 0);
        let first = claim(&store, "me", 10_000).unwrap();
        assert_eq!(first, Some(Claimed::Job { id: expired.clone(), taken_over: true }));
        let row = store.get(&poison).unwrap().unwrap();
        assert_eq!((row.status, row.error_code.as_deref()), (JobStatus::Failed, Some("interrupted")));
        assert!(store.events_after(&poison, 0).unwrap().iter().any(|e| e.data["status"] == "failed"));
        assert_eq!(claim(&store, "me", 10_000).unwrap(), Some(Claimed::Job { id: queued.clone(), taken_over: false }));
        // Held and renewed: nothing left to claim; only the holder renews or finishes it.
        assert_eq!(claim(&store, "other", 10_000).unwrap(), None);
        assert!(renew(&store, Table::Jobs, &queued, "me", 10_000).unwrap());
        assert!(!renew(&store, Table::Jobs, &queued, "other", 10_000).unwrap());
        // The status and its event go together: once (the same call again, as a transaction
        // that committed but whose answer was lost runs again, changes nothing and adds no
        // event), and never for a node that does not hold the lease.
        let done = serde_json::json!({"status": "done"});
        let dones = || store.events_after(&queued, 0).unwrap().iter().filter(|e| e.data == done).count();
        assert!(!store.set_status_held(&queued, JobStatus::Done, None, None, Some("other"), Some(&done)).unwrap());
        assert_eq!(dones(), 0);
        assert!(store.set_status_held(&queued, JobStatus::Done, None, None, Some("me"), Some(&done)).unwrap());
        assert!(!store.set_status_held(&queued, JobStatus::Done, None, None, Some("me"), Some(&done)).unwrap());
        assert_eq!(dones(), 1);
        // A cancelled job's lease cannot be renewed: the holder's heartbeat stops its run.
        assert!(store.cancel(&expired).unwrap());
        assert!(!renew(&store, Table::Jobs, &expired, "me", 10_000).unwrap());
        let _ = std::fs::remove_dir_all(dir);
    }
}
