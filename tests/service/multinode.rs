//! Several nodes on one PostgreSQL database and one shared blob directory, with the real
//! binary: two `linesplat serve` processes on different ports. Jobs submitted to one node are
//! run by the workers of both, none twice; an event stream on node A follows a job that runs
//! on node B as it happens (LISTEN/NOTIFY: A's timed re-read is set far beyond the test's
//! waits); `kill -9` of a node mid-fit leaves its job to the other node (lease expiry) and
//! every accepted job finishes exactly once.
//!
//! Needs `LINESPLAT_TEST_DATABASE_URL` (CI sets it); without it the test says it is skipped.

use crate::support::service::*;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A node (the process is killed when dropped, so a failing test leaves nothing running).
struct Node(ServeProcess);

impl std::ops::Deref for Node {
    type Target = ServeProcess;
    fn deref(&self) -> &ServeProcess {
        &self.0
    }
}

impl Node {
    fn start(data: &Path, db: &str, log: PathBuf) -> Node {
        let args: [&std::ffi::OsStr; 14] = [
            "--workers".as_ref(),
            "1".as_ref(),
            "--lease-seconds".as_ref(),
            "1".as_ref(),
            "--shutdown-grace-seconds".as_ref(),
            "0".as_ref(),
            "--progress-interval".as_ref(),
            "0.02".as_ref(),
            "--keepalive-seconds".as_ref(),
            "120".as_ref(),
            "--data-dir".as_ref(),
            data.as_os_str(),
            "--database-url".as_ref(),
            db.as_ref(),
        ];
        Node(spawn_serve(args, &[], &log))
    }

    /// Job ids this node's workers claimed, from its log (one entry per claim).
    fn claims(&self) -> Vec<String> {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        text.lines()
            .filter(|l| l.contains("job claimed"))
            .filter_map(|l| {
                let rest = &l[l.find(" job=")? + 5..];
                Some(rest.split_whitespace().next()?.to_string())
            })
            .collect()
    }
}

async fn submit(c: &reqwest::Client, base: &str, img: Vec<u8>, opts: &Value) -> String {
    let r = c
        .post(format!("{base}/v1/jobs"))
        .multipart(form(Some(img), Some(opts)))
        .send()
        .await
        .expect("submit");
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.expect("json");
    v["id"].as_str().expect("id").to_string()
}

async fn get(c: &reqwest::Client, base: &str, id: &str) -> Value {
    c.get(format!("{base}/v1/jobs/{id}"))
        .send()
        .await
        .expect("get")
        .json()
        .await
        .expect("json")
}

async fn wait_all(c: &reqwest::Client, base: &str, ids: &[String], limit: Duration) -> Vec<Value> {
    let t = Instant::now();
    loop {
        let mut out = Vec::new();
        for id in ids {
            out.push(get(c, base, id).await);
        }
        if out.iter().all(terminal) {
            return out;
        }
        assert!(t.elapsed() < limit, "jobs not finished in {limit:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Per job: (number of `done` events, number of `running` status events) in the event log.
async fn event_counts(c: &reqwest::Client, base: &str, id: &str) -> (usize, usize) {
    let r = c
        .get(format!("{base}/v1/jobs/{id}/events"))
        .send()
        .await
        .expect("events");
    let (evs, _) = read_sse(r, Duration::from_secs(10), |e| e.event == "done").await;
    let done = evs.iter().filter(|e| e.event == "done").count();
    let running = evs
        .iter()
        .filter(|e| e.event == "status" && e.data.contains("\"running\""))
        .count();
    (done, running)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_nodes_share_the_queue_stream_each_others_jobs_and_survive_kill_9() {
    let Some(db) = fresh_pg_database().await else {
        say(
            "SKIPPED two_nodes_share_the_queue...: set LINESPLAT_TEST_DATABASE_URL=postgres://... \
             (CI does) to run the multi-node test",
        );
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let shared = tmp.path().join("shared");
    let a = Node::start(&shared, &db, tmp.path().join("a.log"));
    let b = Node::start(&shared, &db, tmp.path().join("b.log"));
    assert_ne!(a.base, b.base);
    let c = client();

    // 1. Jobs submitted to A only; streams on A from the start.
    let opts = json!({"iterations": 150, "seed": 5});
    let mut ids = Vec::new();
    let mut streams = Vec::new();
    for i in 0..6 {
        let id = submit(&c, &a.base, png(192, 12, 100 + i), &opts).await;
        let r = c
            .get(format!("{}/v1/jobs/{id}/events", a.base))
            .send()
            .await
            .expect("events on A");
        assert_eq!(r.status(), 200);
        streams.push(tokio::spawn(async move {
            let t = Instant::now();
            let (evs, _) = read_sse(r, Duration::from_secs(90), |e| e.event == "done").await;
            (evs, t.elapsed())
        }));
        ids.push(id);
    }
    let jobs = wait_all(&c, &b.base, &ids, Duration::from_secs(120)).await;
    for j in &jobs {
        assert_eq!(j["status"], "succeeded", "{j}");
    }
    let (ca, cb) = (a.claims(), b.claims());
    let mut claimed: HashMap<&str, usize> = HashMap::new();
    for id in ca.iter().chain(cb.iter()) {
        *claimed.entry(id.as_str()).or_default() += 1;
    }
    for id in &ids {
        assert_eq!(claimed.get(id.as_str()), Some(&1), "{id} claimed once");
    }
    assert!(
        !ca.is_empty() && !cb.is_empty(),
        "both nodes ran jobs: A {ca:?}, B {cb:?}"
    );
    // A's streams of B's jobs saw their progress live (A re-reads the database only every
    // 120 s, so these came through NOTIFY) and ended with `done`.
    let mut seen_from_b = 0;
    for (id, s) in ids.iter().zip(streams) {
        let (evs, took) = s.await.expect("stream task");
        assert_eq!(evs.last().map(|e| e.event.as_str()), Some("done"), "{id}");
        assert!(
            took < Duration::from_secs(90),
            "{id}: stream ended by itself"
        );
        let seqs: Vec<i64> = evs.iter().map(|e| e.id.unwrap()).collect();
        assert_eq!(seqs, (1..=evs.len() as i64).collect::<Vec<_>>(), "{id}");
        if cb.contains(id) {
            assert!(
                evs.iter().filter(|e| e.event == "progress").count() >= 2,
                "{id}: A streamed the progress of a job on B"
            );
            seen_from_b += 1;
        }
    }
    assert!(seen_from_b >= 1);
    // The results of a job B ran are served by A (shared blob directory).
    let on_b = &cb[0];
    let r = c
        .get(format!("{}/v1/jobs/{on_b}/result?format=svg", a.base))
        .send()
        .await
        .expect("result");
    assert_eq!(r.status(), 200);
    assert!(r.text().await.unwrap().contains("<svg"));

    // 2. kill -9 one node mid-fit: its jobs finish on the other, exactly once.
    let long = json!({"iterations": 2000, "seed": 9, "time_limit": 4});
    let short = json!({"iterations": 60, "seed": 9});
    let mut ids2 = Vec::new();
    for i in 0..8 {
        let o = if i < 2 { &long } else { &short };
        ids2.push(submit(&c, &a.base, png(256, 20, 200 + i), o).await);
    }
    let accepted = ids2.len();
    // Wait until B holds one of them running, then kill it.
    let t = Instant::now();
    let victim = loop {
        let mine: Vec<String> = b
            .claims()
            .into_iter()
            .filter(|i| ids2.contains(i))
            .collect();
        if let Some(id) = mine.last() {
            if get(&c, &a.base, id).await["status"] == "running" {
                break id.clone();
            }
        }
        assert!(t.elapsed() < Duration::from_secs(60), "B never ran a job");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let mut b = b;
    b.0.child.kill().expect("kill -9");
    b.0.child.wait().expect("reaped");
    let jobs = wait_all(&c, &a.base, &ids2, Duration::from_secs(180)).await;
    let finished = jobs.iter().filter(|j| j["status"] == "succeeded").count();
    let mut duplicated = 0;
    for id in &ids2 {
        let (done, _) = event_counts(&c, &a.base, id).await;
        if done != 1 {
            duplicated += 1;
        }
    }
    let v = get(&c, &a.base, &victim).await;
    assert!(
        v["attempts"].as_i64().unwrap_or(0) >= 2,
        "the killed node's job ran again on A: {v}"
    );
    assert!(a.claims().contains(&victim), "A took over {victim}");
    say(&format!(
        "kill -9 test: accepted {accepted} / finished {finished} / duplicated {duplicated}"
    ));
    assert_eq!((finished, duplicated), (accepted, 0));
}
