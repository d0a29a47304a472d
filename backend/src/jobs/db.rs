//! The database under [`super::store::Store`]: SQLite (one connection, the embedded default) or
//! PostgreSQL (a small pool of connections, each on its own thread), behind one transaction
//! interface so that every query is written once.
//!
//! Queries are written with SQLite's numbered parameters (`?1`, `?2`, ...); the PostgreSQL side
//! rewrites them to `$1`, `$2`, ... . Values cross the interface as [`Val`]. The few places
//! where the dialects differ are methods of [`Tx`] ([`Tx::lock`], [`Tx::notify`]) or
//! [`Dialect`] (the insertion-order column, the DDL of each migration).
//!
//! PostgreSQL's synchronous client runs its own small runtime, which must never be entered from
//! inside an async task; so every PostgreSQL transaction runs on one of the pool's threads and
//! the caller waits for it on a channel. That is safe from any context: a worker thread, a
//! `spawn_blocking` closure or an async handler (which blocks for the query's duration, as the
//! SQLite store always has).

use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use super::store_error::StoreError;

/// A value passed to or read from a query.
#[derive(Debug, Clone, PartialEq)]
pub enum Val {
    Null,
    I64(i64),
    Text(String),
    Blob(Vec<u8>),
}

impl From<i64> for Val {
    fn from(v: i64) -> Self {
        Val::I64(v)
    }
}
impl From<&str> for Val {
    fn from(v: &str) -> Self {
        Val::Text(v.to_owned())
    }
}
impl From<String> for Val {
    fn from(v: String) -> Self {
        Val::Text(v)
    }
}
impl From<&String> for Val {
    fn from(v: &String) -> Self {
        Val::Text(v.clone())
    }
}
impl From<Vec<u8>> for Val {
    fn from(v: Vec<u8>) -> Self {
        Val::Blob(v)
    }
}
impl<T: Into<Val>> From<Option<T>> for Val {
    fn from(v: Option<T>) -> Self {
        v.map_or(Val::Null, Into::into)
    }
}

/// `vals![a, b, ...]`: query parameters.
macro_rules! vals {
    // Cloned: the transaction closures that use them may run again (see `Db::run`).
    ($($v:expr),* $(,)?) => { [$($crate::jobs::db::Val::from(::std::clone::Clone::clone(&$v))),*] };
}
pub(crate) use vals;

/// One result row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row(pub Vec<Val>);

fn column_error(i: usize, want: &str) -> StoreError {
    StoreError::Sql(format!("column {i}: expected {want}"))
}

impl Row {
    /// # Errors
    /// [`StoreError::Sql`] when column `i` is not an integer.
    pub fn i64(&self, i: usize) -> Result<i64, StoreError> {
        match self.0.get(i) {
            Some(Val::I64(v)) => Ok(*v),
            _ => Err(column_error(i, "an integer")),
        }
    }
    /// # Errors
    /// [`StoreError::Sql`] when column `i` is not text.
    pub fn text(&self, i: usize) -> Result<String, StoreError> {
        self.opt_text(i)?.ok_or_else(|| column_error(i, "text"))
    }
    /// # Errors
    /// [`StoreError::Sql`] when column `i` is neither text nor NULL.
    pub fn opt_text(&self, i: usize) -> Result<Option<String>, StoreError> {
        match self.0.get(i) {
            Some(Val::Text(v)) => Ok(Some(v.clone())),
            Some(Val::Null) => Ok(None),
            _ => Err(column_error(i, "text or NULL")),
        }
    }
    /// # Errors
    /// [`StoreError::Sql`] when column `i` is neither bytes nor NULL.
    pub fn opt_blob(&self, i: usize) -> Result<Option<Vec<u8>>, StoreError> {
        match self.0.get(i) {
            Some(Val::Blob(v)) => Ok(Some(v.clone())),
            Some(Val::Null) => Ok(None),
            _ => Err(column_error(i, "bytes or NULL")),
        }
    }
}

/// Which database a transaction runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    Sqlite,
    Postgres,
}

impl Dialect {
    /// The column that breaks ties of `created_ms` in insertion order.
    pub fn insertion_order(self) -> &'static str {
        match self {
            Dialect::Sqlite => "rowid",
            Dialect::Postgres => "n",
        }
    }
}

/// One transaction.
pub trait Tx {
    fn dialect(&self) -> Dialect;
    /// Runs a statement; returns the rows it changed.
    ///
    /// # Errors
    /// [`StoreError`] from the database.
    fn exec(&mut self, sql: &str, params: &[Val]) -> Result<u64, StoreError>;
    /// Runs a query; returns its rows.
    ///
    /// # Errors
    /// [`StoreError`] from the database.
    fn query(&mut self, sql: &str, params: &[Val]) -> Result<Vec<Row>, StoreError>;
    /// Serialises this transaction with every other one that locks `key`, until it ends
    /// (PostgreSQL: a transaction-scoped advisory lock; SQLite: writers are serialised anyway).
    ///
    /// # Errors
    /// [`StoreError`] from the database.
    fn lock(&mut self, key: &str) -> Result<(), StoreError>;
    /// Sends `payload` on `channel` to every listening node when the transaction commits
    /// (PostgreSQL `NOTIFY`; SQLite: one process, nothing to send).
    ///
    /// # Errors
    /// [`StoreError`] from the database.
    fn notify(&mut self, channel: &str, payload: &str) -> Result<(), StoreError>;

    /// The first row of a query, if any.
    ///
    /// # Errors
    /// [`StoreError`] from the database.
    fn query_opt(&mut self, sql: &str, params: &[Val]) -> Result<Option<Row>, StoreError> {
        Ok(self.query(sql, params)?.into_iter().next())
    }
    /// The integer in the first column of the first row (a `COUNT`, a `MAX`).
    ///
    /// # Errors
    /// [`StoreError`] from the database, or no row.
    fn query_i64(&mut self, sql: &str, params: &[Val]) -> Result<i64, StoreError> {
        self.query_opt(sql, params)?.ok_or_else(|| StoreError::Sql("no row".to_owned()))?.i64(0)
    }
}

// --- SQLite ---------------------------------------------------------------------------------

struct SqliteTx<'a>(rusqlite::Transaction<'a>);

fn sqlite_params(params: &[Val]) -> Vec<rusqlite::types::Value> {
    use rusqlite::types::Value;
    params
        .iter()
        .map(|v| match v {
            Val::Null => Value::Null,
            Val::I64(i) => Value::Integer(*i),
            Val::Text(t) => Value::Text(t.clone()),
            Val::Blob(b) => Value::Blob(b.clone()),
        })
        .collect()
}

impl Tx for SqliteTx<'_> {
    fn dialect(&self) -> Dialect {
        Dialect::Sqlite
    }
    fn exec(&mut self, sql: &str, params: &[Val]) -> Result<u64, StoreError> {
        let mut stmt = self.0.prepare_cached(sql)?;
        Ok(stmt.execute(rusqlite::params_from_iter(sqlite_params(params)))? as u64)
    }
    fn query(&mut self, sql: &str, params: &[Val]) -> Result<Vec<Row>, StoreError> {
        use rusqlite::types::ValueRef;
        let mut stmt = self.0.prepare_cached(sql)?;
        let n = stmt.column_count();
        let rows = stmt.query_map(rusqlite::params_from_iter(sqlite_params(params)), |r| {
            (0..n)
                .map(|i| {
                    Ok(match r.get_ref(i)? {
                        ValueRef::Null => Val::Null,
                        ValueRef::Integer(v) => Val::I64(v),
                        ValueRef::Real(v) => Val::I64(v as i64),
                        ValueRef::Text(t) => Val::Text(String::from_utf8_lossy(t).into_owned()),
                        ValueRef::Blob(b) => Val::Blob(b.to_vec()),
                    })
                })
                .collect::<rusqlite::Result<Vec<_>>>()
                .map(Row)
        })?;
        Ok(rows.collect::<rusqlite::Result<Vec<_>>>()?)
    }
    fn lock(&mut self, _key: &str) -> Result<(), StoreError> {
        Ok(())
    }
    fn notify(&mut self, _channel: &str, _payload: &str) -> Result<(), StoreError> {
        Ok(())
    }
}

// --- PostgreSQL -----------------------------------------------------------------------------

impl postgres::types::ToSql for Val {
    fn to_sql(
        &self,
        ty: &postgres::types::Type,
        out: &mut bytes::BytesMut,
    ) -> Result<postgres::types::IsNull, Box<dyn std::error::Error + Sync + Send>> {
        use postgres::types::Type;
        match self {
            Val::Null => Ok(postgres::types::IsNull::Yes),
            Val::I64(v) if *ty == Type::INT4 => i32::try_from(*v)?.to_sql(ty, out),
            Val::I64(v) => v.to_sql(ty, out),
            Val::Text(t) => t.as_str().to_sql(ty, out),
            Val::Blob(b) => b.as_slice().to_sql(ty, out),
        }
    }
    fn accepts(_: &postgres::types::Type) -> bool {
        true
    }
    postgres::types::to_sql_checked!();
}

/// `?1` -> `$1` (SQLite's numbered parameters in PostgreSQL's spelling).
pub fn postgres_sql(sql: &str) -> String {
    let mut out = String::with_capacity(sql.len());
    let mut chars = sql.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '?' && chars.peek().is_some_and(char::is_ascii_digit) {
            out.push('$');
        } else {
            out.push(c);
        }
    }
    out
}

fn pg_err(e: postgres::Error) -> StoreError {
    // The server's message (never the connection string, which may carry a password).
    let message = match e.as_db_error() {
        Some(db) => format!("postgres: {} ({})", db.message(), db.code().code()),
        None => format!("postgres: {e}"),
    };
    // A lost connection: closed, an I/O error, the server shutting down (class 57P) or a
    // connection exception (class 08). The transaction did not commit.
    let code = e.code().map(|c| c.code().to_owned()).unwrap_or_default();
    let io = std::error::Error::source(&e).is_some_and(|s| s.downcast_ref::<std::io::Error>().is_some());
    if e.is_closed() || io || code.starts_with("57P") || code.starts_with("08") {
        StoreError::Connection(message)
    } else {
        StoreError::Sql(message)
    }
}

fn pg_row(r: &postgres::Row) -> Result<Row, StoreError> {
    use postgres::types::Type;
    let mut out = Vec::with_capacity(r.len());
    for (i, col) in r.columns().iter().enumerate() {
        let ty = col.type_();
        let v = if *ty == Type::INT8 {
            r.try_get::<_, Option<i64>>(i).map_err(pg_err)?.map_or(Val::Null, Val::I64)
        } else if *ty == Type::INT4 {
            r.try_get::<_, Option<i32>>(i).map_err(pg_err)?.map_or(Val::Null, |v| Val::I64(i64::from(v)))
        } else if *ty == Type::BOOL {
            r.try_get::<_, Option<bool>>(i).map_err(pg_err)?.map_or(Val::Null, |v| Val::I64(i64::from(v)))
        } else if *ty == Type::BYTEA {
            r.try_get::<_, Option<Vec<u8>>>(i).map_err(pg_err)?.map_or(Val::Null, Val::Blob)
        } else if *ty == Type::VOID {
            Val::Null
        } else {
            r.try_get::<_, Option<String>>(i).map_err(pg_err)?.map_or(Val::Null, Val::Text)
        };
        out.push(v);
    }
    Ok(Row(out))
}

struct PgTx<'a>(postgres::Transaction<'a>);

fn pg_params(params: &[Val]) -> Vec<&(dyn postgres::types::ToSql + Sync)> {
    params.iter().map(|p| p as &(dyn postgres::types::ToSql + Sync)).collect()
}

impl Tx for PgTx<'_> {
    fn dialect(&self) -> Dialect {
        Dialect::Postgres
    }
    fn exec(&mut self, sql: &str, params: &[Val]) -> Result<u64, StoreError> {
        self.0.execute(postgres_sql(sql).as_str(), &pg_params(params)).map_err(pg_err)
    }
    fn query(&mut self, sql: &str, params: &[Val]) -> Result<Vec<Row>, StoreError> {
        self.0.query(postgres_sql(sql).as_str(), &pg_params(params)).map_err(pg_err)?.iter().map(pg_row).collect()
    }
    fn lock(&mut self, key: &str) -> Result<(), StoreError> {
        self.0.execute("SELECT pg_advisory_xact_lock(hashtext($1))", &[&key]).map_err(pg_err)?;
        Ok(())
    }
    fn notify(&mut self, channel: &str, payload: &str) -> Result<(), StoreError> {
        self.0.execute("SELECT pg_notify($1, $2)", &[&channel, &payload]).map_err(pg_err)?;
        Ok(())
    }
}

type PgJob = Box<dyn FnOnce(&mut Option<postgres::Client>) + Send>;

/// A pool of PostgreSQL connections, each owned by one thread that runs the transactions sent
/// to it (connected lazily, reconnected after a failure).
struct PgPool {
    url: String,
    jobs: Mutex<mpsc::Sender<PgJob>>,
}

impl PgPool {
    fn start(url: &str, threads: usize) -> Result<Arc<Self>, StoreError> {
        let (tx, rx) = mpsc::channel::<PgJob>();
        let rx = Arc::new(Mutex::new(rx));
        for i in 0..threads.max(1) {
            let (rx, url) = (Arc::clone(&rx), url.to_owned());
            std::thread::Builder::new()
                .name(format!("zs-pg-{i}"))
                .spawn(move || {
                    let mut client: Option<postgres::Client> = None;
                    loop {
                        let job = match rx.lock() {
                            Ok(guard) => guard.recv(),
                            Err(_) => return,
                        };
                        let Ok(job) = job else { return };
                        if client.as_ref().is_none_or(postgres::Client::is_closed) {
                            client = postgres::Client::connect(&url, postgres::NoTls).ok();
                        }
                        job(&mut client);
                    }
                })
                .map_err(|e| StoreError::Sql(format!("starting a database thread: {e}")))?;
        }
        Ok(Arc::new(Self { url: url.to_owned(), jobs: Mutex::new(tx) }))
    }

    /// Runs `f` in one transaction on a pool thread. A transaction that fails because the
    /// connection is gone (the server restarted, a network cut) never committed: it runs again
    /// on a new connection, up to [`RECONNECT_TRIES`] times over about 2 s, so a short outage
    /// loses no event.
    fn run<R: Send + 'static>(
        &self,
        f: impl Fn(&mut dyn Tx) -> Result<R, StoreError> + Send + 'static,
    ) -> Result<R, StoreError> {
        let (tx, rx) = mpsc::sync_channel(1);
        let url = self.url.clone();
        let job: PgJob = Box::new(move |client| {
            let mut result = Err(StoreError::Sql("postgres: cannot connect to the database".to_owned()));
            for attempt in 0..RECONNECT_TRIES {
                if attempt > 0 {
                    std::thread::sleep(std::time::Duration::from_millis(100 * u64::from(attempt)));
                }
                if client.as_ref().is_none_or(postgres::Client::is_closed) {
                    *client = postgres::Client::connect(&url, postgres::NoTls).ok();
                }
                let Some(c) = client.as_mut() else {
                    result = Err(StoreError::Connection("postgres: cannot connect to the database".to_owned()));
                    continue;
                };
                result = match c.transaction() {
                    Err(e) => Err(pg_err(e)),
                    Ok(t) => {
                        let mut t = PgTx(t);
                        match f(&mut t) {
                            Ok(r) => t.0.commit().map(|()| r).map_err(pg_err),
                            Err(e) => Err(e),
                        }
                    }
                };
                // Only a lost connection is tried again (not the query's own errors), on a new one.
                match &result {
                    Err(StoreError::Connection(_)) => *client = None,
                    _ => break,
                }
            }
            let _ = tx.send(result);
        });
        self.jobs.lock().map_err(|_| StoreError::Poisoned)?.send(job).map_err(|_| StoreError::Poisoned)?;
        rx.recv().map_err(|_| StoreError::Sql("postgres: the database thread stopped".to_owned()))?
    }
}

/// Tries of a transaction whose connection was lost (see [`PgPool::run`]).
const RECONNECT_TRIES: u32 = 6;

/// A PostgreSQL URL with its password (if any) replaced by `***`, for messages and logs.
pub fn redact_url(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(s), Some(at)) if at > s => {
            let userinfo = &url[s + 3..at];
            match userinfo.split_once(':') {
                Some((user, _)) => format!("{}{user}:***{}", &url[..s + 3], &url[at..]),
                None => url.to_owned(),
            }
        }
        _ => url.to_owned(),
    }
}

/// The database of a store.
#[derive(Clone)]
pub enum Db {
    Sqlite(Arc<Mutex<rusqlite::Connection>>),
    Postgres(Arc<PgPoolHandle>),
}

/// A PostgreSQL pool (opaque).
pub struct PgPoolHandle(Arc<PgPool>);

impl Db {
    /// Opens the SQLite database at `path` (WAL, full sync).
    ///
    /// # Errors
    /// [`StoreError`] when it cannot be opened.
    pub fn sqlite(path: &std::path::Path) -> Result<Self, StoreError> {
        let conn = rusqlite::Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        Ok(Db::Sqlite(Arc::new(Mutex::new(conn))))
    }

    /// Connects to PostgreSQL at `url` (`postgres://USER@HOST[:PORT]/DB`; the password from
    /// the URL or the `PGPASSWORD` environment variable) with `threads` connections.
    ///
    /// # Errors
    /// [`StoreError::Sql`] when the first connection fails.
    pub fn postgres(url: &str, threads: usize) -> Result<Self, StoreError> {
        let url = with_env_password(url);
        // Fail now, with a clear message, rather than on the first job (on a thread of its own:
        // the synchronous client must not run on a thread of an async runtime, `spawn_blocking`
        // ones included).
        let probe = url.clone();
        std::thread::spawn(move || postgres::Client::connect(&probe, postgres::NoTls).map(drop).map_err(pg_err))
            .join()
            .map_err(|_| StoreError::Sql("postgres: the connection check panicked".to_owned()))?
            .map_err(|e| StoreError::Sql(format!("connecting to {}: {e}", redact_url(&url))))?;
        Ok(Db::Postgres(Arc::new(PgPoolHandle(PgPool::start(&url, threads)?))))
    }

    pub fn dialect(&self) -> Dialect {
        match self {
            Db::Sqlite(_) => Dialect::Sqlite,
            Db::Postgres(_) => Dialect::Postgres,
        }
    }

    /// The PostgreSQL URL (for a listener's own connection).
    pub fn postgres_url(&self) -> Option<&str> {
        match self {
            Db::Postgres(p) => Some(&p.0.url),
            Db::Sqlite(_) => None,
        }
    }

    /// Runs `f` in one transaction: committed when it returns `Ok`, rolled back otherwise
    /// (PostgreSQL: run again on a new connection when the connection was lost, so `f` is
    /// `Fn`).
    ///
    /// # Errors
    /// `f`'s error or the database's.
    pub fn run<R: Send + 'static>(
        &self,
        f: impl Fn(&mut dyn Tx) -> Result<R, StoreError> + Send + 'static,
    ) -> Result<R, StoreError> {
        match self {
            Db::Sqlite(conn) => {
                let mut conn = conn.lock().map_err(|_| StoreError::Poisoned)?;
                let mut tx = SqliteTx(conn.transaction()?);
                let r = f(&mut tx)?;
                tx.0.commit()?;
                Ok(r)
            }
            Db::Postgres(pool) => pool.0.run(f),
        }
    }
}

/// A lock held across nodes until dropped (see [`Db::hold_lock`]).
pub struct HeldLock {
    _release: Option<mpsc::SyncSender<()>>,
}

impl Db {
    /// Holds the lock named `key` until the guard is dropped. PostgreSQL: a session advisory lock
    /// on a connection of its own (so other nodes wait for it); SQLite: nothing to share (the
    /// callers' in-process locks suffice).
    ///
    /// # Errors
    /// [`StoreError::Sql`] when the lock cannot be taken.
    pub fn hold_lock(&self, key: &str) -> Result<HeldLock, StoreError> {
        let Db::Postgres(pool) = self else { return Ok(HeldLock { _release: None }) };
        let (url, key) = (pool.0.url.clone(), key.to_owned());
        let (acquired_tx, acquired_rx) = mpsc::sync_channel::<Result<(), StoreError>>(1);
        let (release_tx, release_rx) = mpsc::sync_channel::<()>(1);
        std::thread::Builder::new()
            .name("zs-pg-lock".to_owned())
            .spawn(move || {
                let mut client = match postgres::Client::connect(&url, postgres::NoTls) {
                    Ok(c) => c,
                    Err(e) => {
                        let _ = acquired_tx.send(Err(pg_err(e)));
                        return;
                    }
                };
                if let Err(e) = client.execute("SELECT pg_advisory_lock(hashtext($1))", &[&key]) {
                    let _ = acquired_tx.send(Err(pg_err(e)));
                    return;
                }
                let _ = acquired_tx.send(Ok(()));
                // Until the guard is dropped (or its holder is gone).
                let _ = release_rx.recv();
                let _ = client.execute("SELECT pg_advisory_unlock(hashtext($1))", &[&key]);
            })
            .map_err(|e| StoreError::Sql(format!("starting a lock thread: {e}")))?;
        acquired_rx.recv().map_err(|_| StoreError::Sql("postgres: the lock thread stopped".to_owned()))??;
        Ok(HeldLock { _release: Some(release_tx) })
    }
}

/// `url` with the password of `PGPASSWORD` when the URL has none (libpq's convention).
fn with_env_password(url: &str) -> String {
    let Ok(password) = std::env::var("PGPASSWORD") else { return url.to_owned() };
    let Some(s) = url.find("://") else { return url.to_owned() };
    let rest = &url[s + 3..];
    match rest.find('@') {
        Some(at) if !rest[..at].contains(':') => {
            format!("{}{}:{}{}", &url[..s + 3], &rest[..at], encode_userinfo(&password), &rest[at..])
        }
        _ => url.to_owned(),
    }
}

fn encode_userinfo(s: &str) -> String {
    s.bytes()
        .map(|b| {
            if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
                (b as char).to_string()
            } else {
                format!("%{b:02X}")
            }
        })
        .collect()
}

/// One migration: its version and the statements of each dialect.
pub struct Migration {
    pub version: i64,
    pub sqlite: &'static str,
    pub postgres: &'static str,
}

/// Applies the migrations newer than the database's `schema_version` in order, each in its own
/// transaction (PostgreSQL: under an advisory lock, so that nodes starting together do not race).
///
/// # Errors
/// [`StoreError`] from the database.
pub fn migrate(db: &Db, migrations: &'static [Migration]) -> Result<i64, StoreError> {
    db.run(move |tx| {
        tx.lock("zeroscene-migrations")?;
        tx.exec("CREATE TABLE IF NOT EXISTS schema_version (version BIGINT NOT NULL)", &[])?;
        let found = tx.query_i64("SELECT COALESCE(MAX(version), 0) FROM schema_version", &[])?;
        let mut current = found;
        for m in migrations.iter().filter(|m| m.version > found) {
            let ddl = match tx.dialect() {
                Dialect::Sqlite => m.sqlite,
                Dialect::Postgres => m.postgres,
            };
            for stmt in ddl.split(';').map(str::trim).filter(|s| !s.is_empty()) {
                tx.exec(stmt, &[])?;
            }
            tx.exec("INSERT INTO schema_version (version) VALUES (?1)", &[Val::I64(m.version)])?;
            current = m.version;
        }
        Ok(current)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_parameters_are_rewritten_for_postgres() {
        assert_eq!(
            postgres_sql("SELECT a FROM t WHERE id = ?1 AND b = ?12 AND c = '?'"),
            "SELECT a FROM t WHERE id = $1 AND b = $12 AND c = '?'"
        );
    }

    #[test]
    fn passwords_never_show() {
        assert_eq!(redact_url("postgres://zs:secret@db:5432/zs"), "postgres://zs:***@db:5432/zs");
        assert_eq!(redact_url("postgres://zs@db/zs"), "postgres://zs@db/zs");
    }

    #[test]
    fn sqlite_transactions_roll_back_on_error() {
        let dir = std::env::temp_dir().join(format!("zs-db-{:016x}", rand::random::<u64>()));
        std::fs::create_dir_all(&dir).unwrap();
        let db = Db::sqlite(&dir.join("t.sqlite3")).unwrap();
        db.run(|tx| tx.exec("CREATE TABLE t (a BIGINT, b TEXT, c BLOB)", &[])).unwrap();
        db.run(|tx| tx.exec("INSERT INTO t VALUES (?1, ?2, ?3)", &vals![1i64, "x", Some(vec![1u8, 2])])).unwrap();
        let failed: Result<(), _> = db.run(|tx| {
            tx.exec("INSERT INTO t VALUES (?1, ?2, ?3)", &vals![2i64, None::<String>, None::<Vec<u8>>])?;
            Err(StoreError::Sql("no".into()))
        });
        assert!(failed.is_err());
        let rows = db.run(|tx| tx.query("SELECT a, b, c FROM t", &[])).unwrap();
        assert_eq!(rows, vec![Row(vec![Val::I64(1), Val::Text("x".into()), Val::Blob(vec![1, 2])])]);
        let _ = std::fs::remove_dir_all(dir);
    }
}
