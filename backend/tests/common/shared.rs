//! Real PostgreSQL and S3 servers for the shared-jobs tests, on loopback:
//! - PostgreSQL from the machine's packages (Debian's `postgresql`: `/usr/lib/postgresql/*/bin`,
//!   or `pg_config --bindir`), a fresh cluster in a temporary folder (`initdb`, run as the
//!   `postgres` user when the tests run as root, which initdb refuses), trust auth on loopback;
//! - an S3-compatible server, `s3s-fs` (crates.io: S3 over a folder) with signature checks,
//!   served by this test process.
//!
//! A watchdog stops PostgreSQL when the test process ends, however it ends.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

pub const S3_ACCESS_KEY: &str = "zeroscene-test";
pub const S3_SECRET_KEY: &str = "zeroscene-test-secret";
pub const S3_BUCKET: &str = "zeroscene-test";

fn pg_bin_dir() -> PathBuf {
    if let Ok(out) = Command::new("pg_config").arg("--bindir").output() {
        let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
        if dir.join("initdb").is_file() && dir.join("postgres").is_file() {
            return dir;
        }
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path().join("bin"))).filter(|b| b.join("initdb").is_file()).collect()
        })
        .unwrap_or_default();
    found.sort();
    found.pop().expect("PostgreSQL is not installed (scripts/setup.sh installs Debian's postgresql)")
}

/// Runs `f` on a thread of its own (the synchronous PostgreSQL client must not run inside an
/// async runtime, which the tests are).
pub fn off_runtime<R: Send + 'static>(f: impl FnOnce() -> R + Send + 'static) -> R {
    std::thread::spawn(f).join().unwrap()
}

/// True when the server at `url` answers (checked off the runtime: the client's drop blocks too).
pub fn answers(url: &str) -> bool {
    let url = url.to_owned();
    off_runtime(move || postgres::Client::connect(&url, postgres::NoTls).is_ok())
}

fn is_root() -> bool {
    Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// `cmd args...`, as the `postgres` user when running as root.
fn pg_command(bin: &Path, args: &[&str]) -> Command {
    if is_root() {
        let mut c = Command::new("runuser");
        c.args(["-u", "postgres", "--"]).arg(bin).args(args);
        c
    } else {
        let mut c = Command::new(bin);
        c.args(args);
        c
    }
}

/// A PostgreSQL server of its own.
pub struct TestPostgres {
    /// `postgres://zs@127.0.0.1:PORT/postgres` (the superuser `zs`, no password).
    pub admin_url: String,
    pub port: u16,
    dir: PathBuf,
    bin: PathBuf,
}

impl TestPostgres {
    pub fn start() -> Self {
        let bin = pg_bin_dir();
        let dir = std::env::temp_dir().join(format!("zs-pg-{:016x}", rand::random::<u64>()));
        let data = dir.join("data");
        std::fs::create_dir_all(&dir).unwrap();
        if is_root() {
            assert!(Command::new("chown").args(["-R", "postgres:postgres"]).arg(&dir).status().unwrap().success());
        }
        let data_s = data.to_string_lossy().into_owned();
        let out =
            pg_command(&bin.join("initdb"), &["-D", &data_s, "-U", "zs", "-A", "trust", "-E", "UTF8", "--no-sync"])
                .output()
                .unwrap();
        assert!(out.status.success(), "initdb: {}", String::from_utf8_lossy(&out.stderr));
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let opts =
            format!("-p {port} -k {} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200", dir.display());
        let log = dir.join("log").to_string_lossy().into_owned();
        let out =
            pg_command(&bin.join("pg_ctl"), &["-D", &data_s, "-o", &opts, "-l", &log, "-w", "start"]).output().unwrap();
        assert!(out.status.success(), "pg_ctl start: {}", String::from_utf8_lossy(&out.stderr));
        // A watchdog that stops the server and removes its folder when this process is gone,
        // however it ends.
        let script = r#"
            while [ -d "/proc/$3" ]; do sleep 1; done
            "$1" -D "$2" stop -m immediate >/dev/null 2>&1
            rm -rf "$4"
        "#;
        let dir_s = dir.to_string_lossy().into_owned();
        let pg_ctl = bin.join("pg_ctl").to_string_lossy().into_owned();
        let pid = std::process::id().to_string();
        let sh = PathBuf::from("/bin/sh");
        let mut watchdog = pg_command(&sh, &["-c", script, "sh", &pg_ctl, &data_s, &pid, &dir_s])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // Reaped by a thread of its own: it lives as long as this process.
        std::thread::spawn(move || watchdog.wait());
        let admin_url = format!("postgres://zs@127.0.0.1:{port}/postgres");
        let start = Instant::now();
        while !answers(&admin_url) {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "PostgreSQL did not start: {}",
                std::fs::read_to_string(dir.join("log")).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        Self { admin_url, port, dir, bin }
    }

    /// Stops the server (`-m fast`: open connections are dropped) and starts it again on the
    /// same data and port, waiting until it answers.
    pub fn restart(&self) {
        let data = self.dir.join("data").to_string_lossy().into_owned();
        // `-l`: the new server's output goes to the log, not to pg_ctl's pipes (which would
        // then never close).
        let log = self.dir.join("log").to_string_lossy().into_owned();
        let out = pg_command(&self.bin.join("pg_ctl"), &["-D", &data, "-l", &log, "-m", "fast", "-w", "restart"])
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        assert!(out.status.success(), "pg_ctl restart: {}", String::from_utf8_lossy(&out.stderr));
        let start = Instant::now();
        while !answers(&self.admin_url) {
            assert!(start.elapsed() < Duration::from_secs(30), "PostgreSQL did not come back");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// A new, empty database; returns its URL.
    pub fn create_database(&self, name: &str) -> String {
        let (url, sql) = (self.admin_url.clone(), format!("CREATE DATABASE {name}"));
        off_runtime(move || postgres::Client::connect(&url, postgres::NoTls).unwrap().batch_execute(&sql).unwrap());
        format!("postgres://zs@127.0.0.1:{}/{name}", self.port)
    }
}

impl Drop for TestPostgres {
    fn drop(&mut self) {
        let data = self.dir.join("data").to_string_lossy().into_owned();
        let _ = pg_command(&self.bin.join("pg_ctl"), &["-D", &data, "stop", "-m", "immediate"]).output();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// An S3-compatible server (s3s-fs) on loopback, run by this process.
pub struct TestS3 {
    pub endpoint: String,
    root: PathBuf,
    rt: Option<tokio::runtime::Runtime>,
}

impl TestS3 {
    pub fn start() -> Self {
        use hyper_util::rt::{TokioExecutor, TokioIo};
        let root = std::env::temp_dir().join(format!("zs-s3-{:016x}", rand::random::<u64>()));
        std::fs::create_dir_all(root.join(S3_BUCKET)).unwrap();
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        let fs = s3s_fs::FileSystem::new(&root).unwrap();
        let mut b = s3s::service::S3ServiceBuilder::new(fs);
        b.set_auth(s3s::auth::SimpleAuth::from_single(S3_ACCESS_KEY, S3_SECRET_KEY));
        let service = b.build();
        let std_listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        std_listener.set_nonblocking(true).unwrap();
        let endpoint = format!("http://{}", std_listener.local_addr().unwrap());
        let listener = {
            let _in = rt.enter();
            tokio::net::TcpListener::from_std(std_listener).unwrap()
        };
        rt.spawn(async move {
            let http = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new());
            while let Ok((socket, _)) = listener.accept().await {
                let conn = http.serve_connection(TokioIo::new(socket), service.clone()).into_owned();
                tokio::spawn(async move {
                    let _ = conn.await;
                });
            }
        });
        Self { endpoint, root, rt: Some(rt) }
    }

    /// The environment a node needs to reach this server.
    pub fn env(&self) -> Vec<(&'static str, String)> {
        vec![
            ("AWS_ACCESS_KEY_ID", S3_ACCESS_KEY.to_owned()),
            ("AWS_SECRET_ACCESS_KEY", S3_SECRET_KEY.to_owned()),
            ("AWS_REGION", "us-east-1".to_owned()),
        ]
    }

    /// Every object under `prefix` of the bucket (relative keys).
    pub fn keys(&self, prefix: &str) -> Vec<String> {
        fn walk(dir: &Path, base: &Path, out: &mut Vec<String>) {
            for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
                let p = e.path();
                if p.is_dir() {
                    walk(&p, base, out);
                } else if let Ok(rel) = p.strip_prefix(base) {
                    out.push(rel.to_string_lossy().into_owned());
                }
            }
        }
        let base = self.root.join(S3_BUCKET);
        let mut out = Vec::new();
        walk(&base.join(prefix), &base, &mut out);
        out
    }
}

impl Drop for TestS3 {
    fn drop(&mut self) {
        // Dropped from async tests too: no blocking shutdown.
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// The servers of one test process, started on first use and kept until it ends (the
/// in-process API suite with `ZEROSCENE_TEST_SHARED=1`).
pub struct SharedServers {
    pub postgres: TestPostgres,
    pub s3: TestS3,
}

pub fn servers() -> &'static SharedServers {
    static SERVERS: OnceLock<SharedServers> = OnceLock::new();
    SERVERS.get_or_init(|| {
        let s3 = TestS3::start();
        // The in-process servers read the credentials from the environment; set once, before
        // the first server starts.
        for (k, v) in s3.env() {
            std::env::set_var(k, v);
        }
        SharedServers { postgres: TestPostgres::start(), s3 }
    })
}
