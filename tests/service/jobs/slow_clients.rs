//! Slow and hostile clients: headers that never end (slowloris), idle connections, an upload
//! that stalls, and a flood of idle connections past `--max-connections`. Each ends with the
//! server still serving.

use super::*;
use std::sync::atomic::Ordering;
use std::time::Instant;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

fn addr(s: &TestServer) -> String {
    s.base.trim_start_matches("http://").to_string()
}

/// Everything the server sends until it closes the connection, and how long that took.
async fn read_to_close(sock: &mut TcpStream, limit: Duration) -> (String, Duration) {
    let t = Instant::now();
    let mut all = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout(limit, sock.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => break,
            Ok(Ok(n)) => all.extend_from_slice(&buf[..n]),
            Err(_) => panic!("the connection was still open after {limit:?}"),
        }
    }
    (String::from_utf8_lossy(&all).to_string(), t.elapsed())
}

async fn serves(s: &TestServer) {
    let r = client().get(s.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200, "the server keeps serving");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn headers_that_never_end_and_idle_connections_are_closed_after_the_header_timeout() {
    let s = TestServer::start(|c| c.header_timeout = Duration::from_secs(1)).await;
    // Slowloris: a request line and one header, then a header line every 300 ms, never the
    // blank line that ends them.
    let mut slow = TcpStream::connect(addr(&s)).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    let t = Instant::now();
    let mut closed_after = None;
    for i in 0..40 {
        tokio::time::sleep(Duration::from_millis(300)).await;
        if slow
            .write_all(format!("X-Slow-{i}: a\r\n").as_bytes())
            .await
            .is_err()
        {
            closed_after = Some(t.elapsed());
            break;
        }
        let mut b = [0u8; 256];
        if let Ok(Ok(0)) = tokio::time::timeout(Duration::from_millis(1), slow.read(&mut b)).await {
            closed_after = Some(t.elapsed());
            break;
        }
    }
    let closed_after = closed_after.expect("a slowloris client kept its connection for 12 s");
    assert!(closed_after < Duration::from_secs(5), "{closed_after:?}");

    // A connection that sends nothing at all.
    let mut idle = TcpStream::connect(addr(&s)).await.unwrap();
    let (_, took) = read_to_close(&mut idle, Duration::from_secs(10)).await;
    assert!(took < Duration::from_secs(5), "{took:?}");

    // A keep-alive connection idle after its first answer.
    let mut kept = TcpStream::connect(addr(&s)).await.unwrap();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let (got, took) = read_to_close(&mut kept, Duration::from_secs(10)).await;
    assert!(got.starts_with("HTTP/1.1 200"), "{got}");
    assert!(took < Duration::from_secs(5), "{took:?}");
    serves(&s).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_that_stalls_is_answered_408_and_nothing_is_queued() {
    let s = TestServer::start(|c| c.body_timeout = Duration::from_secs(1)).await;
    let mut sock = TcpStream::connect(addr(&s)).await.unwrap();
    let png = png(48, 1, 13);
    let head = b"--b\r\nContent-Disposition: form-data; name=\"file\"; filename=\"d.png\"\r\n\
                 Content-Type: image/png\r\n\r\n";
    let length = head.len() + png.len() + b"\r\n--b--\r\n".len();
    sock.write_all(
        format!(
            "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; \
             boundary=b\r\nContent-Length: {length}\r\n\r\n"
        )
        .as_bytes(),
    )
    .await
    .unwrap();
    sock.write_all(head).await.unwrap();
    sock.write_all(&png[..png.len() / 2]).await.unwrap();
    // ... and the rest never comes.
    let (got, took) = read_to_close(&mut sock, Duration::from_secs(10)).await;
    assert!(got.starts_with("HTTP/1.1 408"), "{got}");
    assert!(got.contains("\"code\":\"body_timeout\""), "{got}");
    assert!(took < Duration::from_secs(5), "{took:?}");
    let list: Value = client()
        .get(s.url("/v1/jobs"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 0, "{list}");
    serves(&s).await;
    s.stop().await;
}

/// The open file descriptors this process may have (Linux), to size the flood below.
fn fd_limit() -> usize {
    std::fs::read_to_string("/proc/self/limits")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("Max open files"))
                .and_then(|l| l.split_whitespace().nth(3).map(str::to_string))
        })
        .and_then(|v| v.parse().ok())
        .unwrap_or(1024)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_idle_connections_is_held_to_the_cap_and_the_server_recovers() {
    const CAP: usize = 200;
    // 10,000 where this process may open that many (each client socket here and up to CAP
    // on the server's side, all in this one process), else what it may.
    let want = 10_000.min(fd_limit().saturating_sub(CAP + 300));
    assert!(
        want > CAP * 2,
        "too few file descriptors ({}) for this test",
        fd_limit()
    );
    let s = TestServer::start(|c| {
        c.max_connections = CAP;
        c.header_timeout = Duration::from_secs(3);
    })
    .await;
    let shared = s.shared.clone();
    let peak = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let watch = {
        let (shared, peak) = (shared.clone(), peak.clone());
        tokio::spawn(async move {
            loop {
                let n = shared.metrics.open_connections.load(Ordering::Relaxed);
                peak.fetch_max(n, Ordering::Relaxed);
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        })
    };
    let started = Instant::now();
    let mut tasks = tokio::task::JoinSet::new();
    let a = addr(&s);
    // At most this many connections not yet answered by the server (a 503, or the close of a
    // held one): a burst of 10,000 overflows the kernel's accept queue (1024), and a client
    // whose last handshake packet was dropped there believes it is connected while no server
    // ever sees it, which tests the kernel, not the server.
    let connecting = std::sync::Arc::new(tokio::sync::Semaphore::new(256));
    for _ in 0..want {
        let a = a.clone();
        let connecting = connecting.clone();
        tasks.spawn(async move {
            let permit = connecting.acquire_owned().await.unwrap();
            let Ok(Ok(mut sock)) =
                tokio::time::timeout(Duration::from_secs(30), TcpStream::connect(&a)).await
            else {
                return None;
            };
            let mut permit = Some(permit);
            let mut all = Vec::new();
            let mut buf = [0u8; 1024];
            loop {
                let read = tokio::time::timeout(Duration::from_secs(30), sock.read(&mut buf)).await;
                permit.take();
                match read {
                    Ok(Ok(0)) | Ok(Err(_)) => break,
                    Ok(Ok(n)) => all.extend_from_slice(&buf[..n]),
                    Err(_) => return Some("held open for 30 s".to_string()),
                }
            }
            Some(String::from_utf8_lossy(&all).to_string())
        });
    }
    let (mut refused, mut closed, mut failed) = (0, 0, 0);
    while let Some(r) = tasks.join_next().await {
        match r.unwrap() {
            Some(t) if t.starts_with("HTTP/1.1 503") => {
                assert!(t.contains("too_many_connections"), "{t}");
                assert!(t.to_ascii_lowercase().contains("retry-after: 1"), "{t}");
                refused += 1;
            }
            Some(t) if t.is_empty() => closed += 1,
            Some(t) => panic!("unexpected answer to an idle connection: {t}"),
            None => failed += 1,
        }
    }
    watch.abort();
    let peak = peak.load(Ordering::Relaxed);
    eprintln!(
        "{want} idle connections in {:?}: {refused} refused with 503, {closed} closed by the \
         header timeout, {failed} not connected; at most {peak} open (cap {CAP})",
        started.elapsed()
    );
    assert!(peak <= CAP, "{peak} connections open, over the cap {CAP}");
    assert!(
        peak >= CAP / 2,
        "the flood never filled the cap ({peak} open)"
    );
    assert!(refused > 0, "none of {want} was refused");
    assert!(failed < want / 10, "{failed} of {want} could not connect");
    // The idle ones are gone: the server serves again, and says how many it refused.
    serves(&s).await;
    let metrics = client()
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let counted: usize = metrics
        .lines()
        .find_map(|l| l.strip_prefix("linesplat_http_connections_refused_total "))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no refusal counter in {metrics}"));
    assert!(
        counted >= refused,
        "{counted} counted, {refused} seen refused"
    );
    s.stop().await;
}
