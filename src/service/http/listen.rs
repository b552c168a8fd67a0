//! The accept loop of `linesplat serve`: hyper's HTTP/1.1 and HTTP/2 server on each client
//! connection, with the connection limits that `axum::serve` does not expose (it gives hyper no
//! timer, so a client that never finishes its headers holds its connection for ever):
//!
//! - **header timeout** (`--header-timeout-seconds`): a connection whose request headers have
//!   not all arrived in that time is closed. hyper starts the clock whenever it waits for a
//!   request's head, so it also closes keep-alive connections idle that long;
//! - **most connections** (`--max-connections`): a connection accepted while that many are
//!   open gets a 503 `too_many_connections` problem with `Retry-After` and is closed, so idle or
//!   hostile clients can hold no more than the cap (and the process's file descriptors);
//! - **graceful shutdown**: when `signal` resolves the loop stops accepting, idle connections
//!   close, requests in flight finish; connections still open after the drain bound are
//!   dropped.
//!
//! Request bodies are timed by the submission handler (`--body-timeout-seconds`, 408), the only
//! route that reads one. Limits: no per-client connection cap (the rate limit is per
//! submission), and HTTP/2's own stream limits are hyper's defaults.

use super::super::metrics::Metrics;
use super::super::problem::{Code, Problem};
use axum::extract::ConnectInfo;
use axum::Router;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder;
use hyper_util::service::TowerToHyperService;
use std::future::Future;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;
use tower::ServiceExt;

/// How long a refused connection may take to take its 503.
const REFUSAL_WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Pause after an accept error (out of file descriptors, say) before accepting again.
const ACCEPT_ERROR_PAUSE: Duration = Duration::from_millis(100);

/// The connection limits.
#[derive(Clone, Copy, Debug)]
pub struct ConnLimits {
    pub header_timeout: Duration,
    pub max_connections: usize,
    /// Longest wait for open connections to finish at shutdown.
    pub drain: Duration,
}

/// Serves `app` on `listener` until `signal` resolves, then drains (see the module docs).
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: ConnLimits,
    metrics: Arc<Metrics>,
    signal: impl Future<Output = ()> + Send,
) {
    let mut builder = Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout);
    builder.http2().timer(TokioTimer::new());
    let builder = Arc::new(builder);
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    tokio::pin!(signal);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    tracing::warn!(error = %e, "accepting a connection failed");
                    tokio::time::sleep(ACCEPT_ERROR_PAUSE).await;
                    continue;
                }
            },
            _ = &mut signal => break,
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            metrics.inc("linesplat_http_connections_refused_total");
            tokio::spawn(refuse(stream, limits.max_connections));
            continue;
        };
        let _ = stream.set_nodelay(true);
        let service = app
            .clone()
            .map_request(move |mut req: axum::extract::Request| {
                req.extensions_mut().insert(ConnectInfo(peer));
                req
            });
        let service = TowerToHyperService::new(service.map_request(
            |req: hyper::Request<hyper::body::Incoming>| req.map(axum::body::Body::new),
        ));
        let conn = builder
            .serve_connection_with_upgrades(TokioIo::new(stream), service)
            .into_owned();
        let conn = graceful.watch(conn);
        let metrics = metrics.clone();
        metrics.open_connections.fetch_add(1, Ordering::Relaxed);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(%peer, error = %e, "connection ended with an error");
            }
            metrics.open_connections.fetch_sub(1, Ordering::Relaxed);
            drop(slot);
        });
    }
    drop(listener);
    if tokio::time::timeout(limits.drain, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!(
            seconds = limits.drain.as_secs_f64(),
            "connections still open after the drain; dropping them"
        );
    }
}

/// The whole answer to a connection past the cap: a 503 problem, then close.
fn refusal(max: usize) -> Vec<u8> {
    let body = Problem::new(
        Code::TooManyConnections,
        format!("the server holds its most connections ({max}); try again shortly"),
    )
    .body();
    format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\n\
         retry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

async fn refuse(mut stream: TcpStream, max: usize) {
    let answer = refusal(max);
    let _ = tokio::time::timeout(REFUSAL_WRITE_TIMEOUT, async {
        stream.write_all(&answer).await?;
        stream.shutdown().await
    })
    .await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_refusal_is_a_complete_http_response_with_a_problem_body() {
        let text = String::from_utf8(refusal(7)).unwrap();
        let (head, body) = text.split_once("\r\n\r\n").unwrap();
        assert!(head.starts_with("HTTP/1.1 503 "));
        let length: usize = head
            .lines()
            .find_map(|l| l.strip_prefix("content-length: "))
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(length, body.len());
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(v["code"], "too_many_connections");
        assert_eq!(v["status"], 503);
    }
}
