//! The database going away mid-run and coming back (PostgreSQL only: an SQLite file cannot
//! go away). The server reaches PostgreSQL through a TCP proxy in the test, so "stopping the
//! database" is closing every proxied connection and refusing new ones, as a stopped server
//! does, without touching the PostgreSQL that other tests share.

use super::*;
use linesplat::engine::export::read_drawing;
use std::net::SocketAddr;
use std::time::Instant;
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::task::{JoinHandle, JoinSet};

/// A TCP proxy to one upstream that can be switched off (connections closed, new ones
/// refused) and on again at the same port.
struct Proxy {
    addr: SocketAddr,
    upstream: String,
    task: Option<JoinHandle<()>>,
}

impl Proxy {
    async fn start(upstream: String) -> Proxy {
        let l = Self::listen(SocketAddr::from(([127, 0, 0, 1], 0)));
        let addr = l.local_addr().unwrap();
        let mut p = Proxy {
            addr,
            upstream,
            task: None,
        };
        p.serve(l);
        p
    }

    fn listen(addr: SocketAddr) -> TcpListener {
        let s = TcpSocket::new_v4().unwrap();
        s.set_reuseaddr(true).unwrap();
        s.bind(addr).expect("bind the proxy");
        s.listen(64).unwrap()
    }

    fn serve(&mut self, l: TcpListener) {
        let upstream = self.upstream.clone();
        self.task = Some(tokio::spawn(async move {
            // Dropping the set (when this task is aborted) aborts every connection's copy,
            // which closes both of its sockets.
            let mut conns = JoinSet::new();
            while let Ok((mut down, _)) = l.accept().await {
                let upstream = upstream.clone();
                conns.spawn(async move {
                    if let Ok(mut up) = TcpStream::connect(&upstream).await {
                        let _ = tokio::io::copy_bidirectional(&mut down, &mut up).await;
                    }
                });
            }
        }));
    }

    /// The database is gone: every open connection is cut and new ones are refused.
    async fn down(&mut self) {
        if let Some(t) = self.task.take() {
            t.abort();
            let _ = t.await;
        }
    }

    /// The database is back, at the same address.
    fn up(&mut self) {
        let l = Self::listen(self.addr);
        self.serve(l);
    }
}

/// `url` (postgres://USER:PASSWORD@HOST[:PORT]/DB) through the proxy at `port`, and the
/// upstream HOST:PORT.
fn via_proxy(url: &str) -> (reqwest::Url, String) {
    let u = reqwest::Url::parse(url).expect("a PostgreSQL URL");
    let upstream = format!(
        "{}:{}",
        u.host_str().expect("a TCP host in the test database URL"),
        u.port().unwrap_or(5432)
    );
    (u, upstream)
}

async fn poll_readyz(s: &TestServer, want: u16, limit: Duration) -> (Value, Duration) {
    let t = Instant::now();
    loop {
        let asked = Instant::now();
        let (st, _, j) = call(spec(), client().get(s.url("/readyz")), "GET", "/readyz").await;
        if st == want {
            return (j.unwrap_or(Value::Null), asked.elapsed());
        }
        assert!(
            t.elapsed() < limit,
            "readyz did not answer {want} in {limit:?}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn database_gone_mid_run_readyz_503_then_every_accepted_job_finishes_once() {
    let Some(db) = fresh_pg_database().await else {
        say(
            "SKIPPED database_gone_mid_run...: set LINESPLAT_TEST_DATABASE_URL=postgres://... \
             (CI does) to run the database outage test",
        );
        return;
    };
    let (mut url, upstream) = via_proxy(&db);
    let mut proxy = Proxy::start(upstream).await;
    url.set_port(Some(proxy.addr.port())).unwrap();
    let s = TestServer::start(|c| {
        c.database_url = url.to_string();
        // Long enough that no lease runs out during the outage: the killed-database case is
        // about recording the end, not about re-running (crash.rs covers expiry).
        c.lease = Duration::from_secs(60);
        c.database_timeout = Duration::from_secs(1);
    })
    .await;
    let spec = spec();

    // Two accepted jobs: one fitting through the outage, one queued behind it.
    let (st, _, a) = submit(
        spec,
        &s,
        form(
            Some(png(512, 40, 99)),
            Some(&json!({"iterations": 2000, "seed": 2, "time_limit": 2})),
        ),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{a}");
    let (st, _, b) = submit(
        spec,
        &s,
        form(Some(png(128, 4, 1)), Some(&json!({"iterations": 20}))),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{b}");
    let (a, b) = (a["id"].as_str().unwrap(), b["id"].as_str().unwrap());
    wait_job(&client(), &s, a, T, |v| {
        v["status"] == "running"
            && matches!(v["progress"]["stage"].as_str(), Some("coarse" | "geometry"))
    })
    .await;

    proxy.down().await;
    let gone = Instant::now();
    // Not ready, answered promptly (an orchestrator's probe times out in seconds).
    let (p, took) = poll_readyz(&s, 503, Duration::from_secs(20)).await;
    assert_eq!(p["code"], "not_ready", "{p}");
    assert!(took < Duration::from_secs(5), "readyz took {took:?}");
    // The API says the database cannot be reached, to retry, and accepts nothing.
    let (st, j) = get_job(spec, &s, a).await;
    assert_eq!(
        (st, j["code"].as_str()),
        (503, Some("database_unavailable")),
        "{j}"
    );
    let (st, h, j) = submit(
        spec,
        &s,
        form(Some(png(96, 3, 3)), Some(&json!({"iterations": 0}))),
        &[],
    )
    .await;
    assert_eq!(
        (st, j["code"].as_str()),
        (503, Some("database_unavailable")),
        "{j}"
    );
    assert!(h.contains_key("retry-after"), "{h:?}");
    // The fit (2 s) ends during the outage and cannot record its end yet.
    tokio::time::sleep(Duration::from_secs(6).saturating_sub(gone.elapsed())).await;
    let (st, _) = get_job(spec, &s, a).await;
    assert_eq!(st, 503, "still gone");

    proxy.up();
    poll_readyz(&s, 200, Duration::from_secs(30)).await;
    let c = client();
    for id in [a, b] {
        let v = wait_job(&c, &s, id, T, terminal).await;
        assert_eq!(v["status"], "succeeded", "{v}");
        // Recorded once the database was back, not run again.
        assert_eq!(v["attempts"], 1, "{v}");
        let r = result(&s, id, "?format=json", None).await;
        assert_eq!(r.status(), 200);
        read_drawing(&r.bytes().await.unwrap()).expect("the result parses");
        let evs = events(&s, id, None).await;
        check_events(spec, &evs);
        let done = evs.iter().filter(|e| e.event == "done").count();
        assert_eq!(done, 1, "one end per job");
    }
    // The end of the first job was written while the database was gone, and retried.
    let m = c
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let retries: u64 = m
        .lines()
        .find_map(|l| l.strip_prefix("linesplat_job_finish_retries_total "))
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(0);
    assert!(retries >= 1, "no retried end of a job in /metrics:\n{m}");
    // Nothing but the two accepted jobs exists: the refused submission left no job behind.
    let (st, _, list) = call(spec, c.get(s.url("/v1/jobs?limit=10")), "GET", "/v1/jobs").await;
    assert_eq!(st, 200);
    let list = list.unwrap();
    let mut ids: Vec<&str> = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    ids.sort();
    let mut want = vec![a, b];
    want.sort();
    assert_eq!(ids, want);
    s.stop().await;
}
