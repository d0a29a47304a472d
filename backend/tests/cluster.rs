//! Past one machine (issue 17): a real PostgreSQL and a real S3-compatible server on loopback,
//! 2 API nodes (`serve --workers 0`) and 3 workers (`zeroscene worker`), all separate
//! processes of the real binary. Jobs are posted alternately to both API nodes; mid-run one
//! worker is killed with SIGKILL, PostgreSQL is restarted and one API node is killed and
//! restarted. Every job must end
//! `done`, exactly once, its GLB identical from both API nodes, and an event stream opened on
//! the restarted node must see a job's later events.
//!
//! `ZEROSCENE_CLUSTER_JOBS` sets the number of jobs (default: the 30; about 12 s here).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::HashMap;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::shared::{TestPostgres, TestS3, S3_BUCKET};
use common::*;
use serde_json::Value;

/// Kills every node started when dropped, so a failing test leaves no process behind.
#[derive(Default)]
struct Reaper(std::sync::Mutex<Vec<u32>>);

impl Reaper {
    fn watch(&self, child: &Child) {
        if let Ok(mut p) = self.0.lock() {
            p.push(child.id());
        }
    }
}

impl Drop for Reaper {
    fn drop(&mut self) {
        for pid in self.0.lock().map(|p| p.clone()).unwrap_or_default() {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).output();
        }
    }
}

struct Cluster {
    reaper: Reaper,
    db: String,
    store: String,
    s3: String,
    env: Vec<(&'static str, String)>,
    data: std::path::PathBuf,
}

impl Cluster {
    fn shared_args(&self) -> Vec<String> {
        [
            "--database",
            &self.db,
            "--store",
            &self.store,
            "--s3-endpoint",
            &self.s3,
            "--lease-seconds",
            "3",
            "--layout-epochs",
            "1",
            "--layout-iterations",
            "30",
        ]
        .iter()
        .map(|s| (*s).to_owned())
        .collect()
    }

    fn api_node(&self, port: u16) -> Child {
        self.api_node_with(port, &[])
    }

    fn api_node_with(&self, port: u16, extra: &[&str]) -> Child {
        let child = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
            .arg("serve")
            .args(self.shared_args())
            .args(extra)
            .args(["--workers", "0", "--port", &port.to_string(), "--static-dir", "/nonexistent"])
            .arg("--data-dir")
            .arg(&self.data)
            .envs(self.env.iter().map(|(k, v)| (*k, v.as_str())))
            .env_remove("ZEROSCENE_TOKEN")
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        self.reaper.watch(&child);
        child
    }

    /// A worker; returns it with its node name (the first line it prints).
    fn worker(&self) -> (Child, String) {
        use std::io::BufRead;
        let mut child = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
            .arg("worker")
            .args(self.shared_args())
            .args(["--workers", "1", "--device", "cpu"])
            .arg("--data-dir")
            .arg(&self.data)
            .envs(self.env.iter().map(|(k, v)| (*k, v.as_str())))
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        self.reaper.watch(&child);
        let mut line = String::new();
        let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
        out.read_line(&mut line).unwrap();
        // "zeroscene VERSION worker NAME: N pipeline(s)"
        let name = line.split_whitespace().nth(3).expect("the worker's first line").trim_end_matches(':').to_owned();
        // Keep reading (and dropping) its output so it never blocks on a full pipe.
        std::thread::spawn(move || for _ in out.lines() {});
        (child, name)
    }
}

fn photo_form(photo: Vec<u8>) -> reqwest::multipart::Form {
    reqwest::multipart::Form::new().part("photo", reqwest::multipart::Part::bytes(photo).file_name("photo.png"))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

async fn status(client: &reqwest::Client, base: &str, id: &str) -> Option<String> {
    let v: Value = client.get(format!("{base}/api/scenes/{id}")).send().await.ok()?.json().await.ok()?;
    v["status"].as_str().map(str::to_owned)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_survive_killed_workers_and_api_nodes() {
    let jobs: usize = std::env::var("ZEROSCENE_CLUSTER_JOBS").ok().and_then(|v| v.parse().ok()).unwrap_or(30);
    let pg = TestPostgres::start();
    let s3 = TestS3::start();
    let dir = temp_dir("cluster");
    let cluster = Cluster {
        reaper: Reaper::default(),
        db: pg.create_database("zs_cluster"),
        store: format!("s3://{S3_BUCKET}/cluster"),
        s3: s3.endpoint.clone(),
        env: s3.env(),
        data: dir.join("data"),
    };
    let client = client();
    let ports = [free_port(), free_port()];
    let mut api: Vec<Child> = ports.iter().map(|&p| cluster.api_node(p)).collect();
    let bases: Vec<String> = ports.iter().map(|p| format!("http://127.0.0.1:{p}")).collect();
    for b in &bases {
        wait_up(&client, b).await;
    }
    let health: Value = client.get(format!("{}/api/health", bases[0])).send().await.unwrap().json().await.unwrap();
    assert_eq!(health["workers"], 0, "a pure API node: {health}");
    let mut workers: Vec<(Child, String)> = (0..3).map(|_| cluster.worker()).collect();

    // Jobs posted alternately to both API nodes (photos differ, so every GLB does too).
    let mut ids = Vec::new();
    for i in 0..jobs {
        let photo = scene_png(64 + 2 * (i as u32 % 5), 48);
        let r = client.post(format!("{}/api/scenes", bases[i % 2])).multipart(photo_form(photo)).send().await.unwrap();
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
        ids.push(r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned());
    }
    // Every job is visible from both nodes at once.
    for id in &ids {
        for b in &bases {
            assert!(status(&client, b, id).await.is_some(), "{id} on {b}");
        }
    }

    // Kill -9 the first worker while it holds a job.
    let victim = workers[0].1.clone();
    let start = Instant::now();
    let held = loop {
        let (url, v) = (cluster.db.clone(), victim.clone());
        let rows: Vec<String> = common::shared::off_runtime(move || {
            let mut a = postgres::Client::connect(&url, postgres::NoTls).unwrap();
            a.query("SELECT id FROM jobs WHERE status = 'running' AND lease_owner = $1", &[&v])
                .unwrap()
                .iter()
                .map(|r| r.get(0))
                .collect()
        });
        if let Some(id) = rows.into_iter().next() {
            break id;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "worker {victim} never held a job");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    workers[0].0.kill().unwrap();
    workers[0].0.wait().unwrap();

    // PostgreSQL restarts under everyone (connections dropped): the nodes reconnect, and work
    // whose last writes were lost is claimed again when its lease runs out.
    {
        let t = Instant::now();
        pg.restart();
        eprintln!("PostgreSQL restarted in {:.1} s", t.elapsed().as_secs_f64());
    }

    // Kill the second API node and start it again on the same port; a stream opened there
    // must see the later events of a job that has not finished yet.
    api[1].kill().unwrap();
    api[1].wait().unwrap();
    api[1] = cluster.api_node(ports[1]);
    wait_up(&client, &bases[1]).await;
    // A job still to finish (or, when the workers were quicker, a new one posted to the other
    // node): its events come from a worker through PostgreSQL's NOTIFY to the restarted node.
    let mut open = None;
    for id in ids.iter().rev() {
        if matches!(status(&client, &bases[1], id).await.as_deref(), Some("queued" | "running")) {
            open = Some(id.clone());
            break;
        }
    }
    let open = match open {
        Some(id) => id,
        None => {
            let r = client
                .post(format!("{}/api/scenes", bases[0]))
                .multipart(photo_form(scene_png(70, 50)))
                .send()
                .await
                .unwrap();
            let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
            ids.push(id.clone());
            id
        }
    };
    let streamed = {
        let (client, base, id) = (client.clone(), bases[1].clone(), open.clone());
        tokio::spawn(async move {
            let body = client.get(format!("{base}/api/scenes/{id}/events")).send().await.unwrap().text().await.unwrap();
            parse_sse(&body)
        })
    };

    // Everything ends done.
    let deadline = Instant::now() + Duration::from_secs(600);
    for id in &ids {
        loop {
            match status(&client, &bases[0], id).await.as_deref() {
                Some("done") => break,
                Some(s @ ("failed" | "cancelled")) => panic!("{id} ended {s}"),
                _ => {}
            }
            assert!(Instant::now() < deadline, "{id} did not finish");
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    // Exactly one completion per job; the killed worker's job was taken over and resumed.
    let mut done_counts: HashMap<String, usize> = HashMap::new();
    for id in &ids {
        let events = parse_sse(
            &client.get(format!("{}/api/scenes/{id}/events", bases[1])).send().await.unwrap().text().await.unwrap(),
        );
        let done = events.iter().filter(|e| e.event == "status" && e.data["status"] == "done").count();
        done_counts.insert(id.clone(), done);
        if *id == held {
            assert!(events.iter().any(|e| e.event == "resumed"), "{id}: no resumed event after its worker died");
        }
    }
    assert!(done_counts.values().all(|&n| n == 1), "completions per job: {done_counts:?}");
    let v: Value = client.get(format!("{}/api/scenes/{held}", bases[0])).send().await.unwrap().json().await.unwrap();
    assert!(v["attempts"].as_i64().unwrap() >= 2, "the killed worker's job ran again: {v}");

    // The same GLB from both API nodes, for every job.
    for id in &ids {
        let a = client.get(format!("{}/api/scenes/{id}/scene.glb", bases[0])).send().await.unwrap();
        assert_eq!(a.status(), 200);
        let a = a.bytes().await.unwrap();
        let b =
            client.get(format!("{}/api/scenes/{id}/scene.glb", bases[1])).send().await.unwrap().bytes().await.unwrap();
        assert!(a.len() > 1000 && a == b, "{id}: {} vs {} bytes", a.len(), b.len());
    }
    // A cancel on one API node reaches the worker running the job (its next heartbeat finds the
    // job cancelled and stops the run): the job ends cancelled, never done.
    let r = client
        .post(format!("{}/api/scenes", bases[0]))
        .multipart(photo_form(scene_png(1280, 960)))
        .send()
        .await
        .unwrap();
    let slow = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let start = Instant::now();
    while status(&client, &bases[1], &slow).await.as_deref() != Some("running") {
        assert!(start.elapsed() < Duration::from_secs(60), "{slow} never ran");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let c: Value =
        client.post(format!("{}/api/scenes/{slow}/cancel", bases[1])).send().await.unwrap().json().await.unwrap();
    assert_eq!(c["cancelled"], true, "{c}");
    let events = parse_sse(
        &client.get(format!("{}/api/scenes/{slow}/events", bases[0])).send().await.unwrap().text().await.unwrap(),
    );
    let after_cancel: Vec<&str> =
        events.iter().skip_while(|e| e.data["status"] != "cancelled").skip(1).map(|e| e.event.as_str()).collect();
    // Let the worker notice (a heartbeat is 0.75 s here), then check nothing followed.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let v: Value = client.get(format!("{}/api/scenes/{slow}", bases[0])).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["status"], "cancelled", "{v}");
    let events = parse_sse(
        &client.get(format!("{}/api/scenes/{slow}/events", bases[0])).send().await.unwrap().text().await.unwrap(),
    );
    assert!(!events.iter().any(|e| e.data["status"] == "done"), "{slow} finished after its cancel");
    eprintln!("cancelled {slow} on the other node; events after the cancel: {after_cancel:?}");

    // A reconnecting client resumes from Last-Event-ID on the other node: it gets exactly the
    // events after that one.
    let full = parse_sse(
        &client.get(format!("{}/api/scenes/{}/events", bases[0], ids[0])).send().await.unwrap().text().await.unwrap(),
    );
    let cut = full[full.len() / 2].id.unwrap();
    let rest = parse_sse(
        &client
            .get(format!("{}/api/scenes/{}/events", bases[1], ids[0]))
            .header("last-event-id", cut.to_string())
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    );
    let want: Vec<i64> = full.iter().filter_map(|e| e.id).filter(|&i| i > cut).collect();
    assert_eq!(rest.iter().filter_map(|e| e.id).collect::<Vec<_>>(), want);

    // An API node with presigned downloads answers with a redirect to the store, which serves
    // the same bytes.
    let presign_port = free_port();
    let mut presigning = cluster.api_node_with(presign_port, &["--presign-seconds", "60"]);
    let presign_base = format!("http://127.0.0.1:{presign_port}");
    wait_up(&client, &presign_base).await;
    let no_redirect = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = no_redirect.get(format!("{presign_base}/api/scenes/{}/scene.glb", ids[0])).send().await.unwrap();
    assert_eq!(r.status(), 307);
    let location = r.headers()["location"].to_str().unwrap().to_owned();
    assert!(location.starts_with(&cluster.s3) && location.contains("X-Amz-Signature"), "{location}");
    let via_store = client.get(&location).send().await.unwrap();
    assert_eq!(via_store.status(), 200, "{location}");
    let direct = client
        .get(format!("{}/api/scenes/{}/scene.glb", bases[0], ids[0]))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert_eq!(via_store.bytes().await.unwrap(), direct);
    let _ = presigning.kill();
    let _ = presigning.wait();

    // The files are in the object store, not on the nodes' disks.
    let keys = s3.keys("cluster");
    assert!(keys.iter().any(|k| k.ends_with(&format!("{}/scene.glb", ids[0]))), "{keys:?}");
    assert!(!dir.join("data/jobs").join(&ids[0]).exists());

    let events = streamed.await.unwrap();
    assert!(
        events.iter().any(|e| e.event == "status" && e.data["status"] == "done"),
        "the restarted node's stream of {open} saw: {:?}",
        events.iter().map(|e| e.event.clone()).collect::<Vec<_>>()
    );
    eprintln!(
        "{} jobs done; {held} resumed after its worker was killed; {open} streamed from the restarted node ({} events)",
        ids.len(),
        events.len()
    );

    for c in api.iter_mut().chain(workers.iter_mut().map(|(c, _)| c)) {
        let _ = c.kill();
        let _ = c.wait();
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// Benchmark (not run by CI): jobs per minute with 1, 2 and 3 workers (20 small jobs each, a
/// short layout schedule, embedded models), and the claim latency (upload answered -> job
/// `running` on an idle worker, median of 10). `cargo test --release -p zeroscene --test
/// cluster -- --ignored --nocapture`; the table is in BENCHMARKS.md.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "benchmark: run by hand"]
async fn bench_jobs_per_minute_and_claim_latency() {
    let pg = TestPostgres::start();
    let s3 = TestS3::start();
    let client = client();
    println!("| workers | jobs | wall s | jobs / min | claim latency ms (median of 10, idle worker) |");
    println!("| --- | --- | --- | --- | --- |");
    for n in 1..=3usize {
        let dir = temp_dir("cluster-bench");
        let name = format!("zs_bench_{n}");
        let cluster = Cluster {
            reaper: Reaper::default(),
            db: pg.create_database(&name),
            store: format!("s3://{S3_BUCKET}/{name}"),
            s3: s3.endpoint.clone(),
            env: s3.env(),
            data: dir.join("data"),
        };
        let port = free_port();
        let mut api = cluster.api_node(port);
        let base = format!("http://127.0.0.1:{port}");
        wait_up(&client, &base).await;
        let mut workers: Vec<(Child, String)> = (0..n).map(|_| cluster.worker()).collect();
        // Claim latency first, one job at a time on idle workers.
        let mut latencies = Vec::new();
        for i in 0..10u32 {
            let r = client
                .post(format!("{base}/api/scenes"))
                .multipart(photo_form(scene_png(64 + i, 48)))
                .send()
                .await
                .unwrap();
            let answered = Instant::now();
            let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
            while matches!(status(&client, &base, &id).await.as_deref(), Some("queued") | None) {
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            latencies.push(answered.elapsed().as_secs_f64() * 1e3);
            while status(&client, &base, &id).await.as_deref() != Some("done") {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
        latencies.sort_by(f64::total_cmp);
        let jobs = 20;
        let start = Instant::now();
        let mut ids = Vec::new();
        for i in 0..jobs {
            let r = client
                .post(format!("{base}/api/scenes"))
                .multipart(photo_form(scene_png(60 + i, 48)))
                .send()
                .await
                .unwrap();
            ids.push(r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned());
        }
        for id in &ids {
            while status(&client, &base, id).await.as_deref() != Some("done") {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
        let wall = start.elapsed().as_secs_f64();
        println!("| {n} | {jobs} | {wall:.1} | {:.1} | {:.1} |", jobs as f64 * 60.0 / wall, latencies[5]);
        for c in std::iter::once(&mut api).chain(workers.iter_mut().map(|(c, _)| c)) {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}
