//! Operations endpoints, outside `/v1/` and without authentication: `GET /healthz` (the
//! process is up), `GET /readyz` (the database and the blob store answer and the service is
//! not shutting down), `GET /metrics` (Prometheus text, see [`crate::service::metrics`]) and
//! `GET /openapi.yaml` (the API contract, [`OPENAPI`]).
//!
//! Limits: readiness probes the database with one query (bounded by [`READY_PROBE_TIMEOUT`]) and the blob store with one write
//! per call; a failing probe is logged and answered 503 with Retry-After.

use super::AppState;
use crate::service::clock::now_ms;
use crate::service::problem::{Code, Problem};
use axum::extract::State;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::json;

/// The OpenAPI document served at `/openapi.yaml`.
pub const OPENAPI: &str = include_str!("../../../openapi.yaml");

/// `GET /healthz`: the process is up.
pub(super) async fn healthz() -> Response {
    Json(json!({"status": "ok"})).into_response()
}

/// Longest a readiness probe waits for the database: an orchestrator's probe times out in
/// seconds, and a database that is gone must read as not ready, not as a hung endpoint.
pub const READY_PROBE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// `GET /readyz`: the database and the blob store answer and the service is not stopping.
pub(super) async fn readyz(State(s): State<AppState>) -> Result<Response, Problem> {
    if s.shutting_down() {
        return Err(Problem::new(Code::NotReady, "the service is shutting down").retry_after(5));
    }
    let ping = tokio::time::timeout(READY_PROBE_TIMEOUT, s.store.ping()).await;
    if let Err(e) = ping
        .map_err(|_| "no answer in time".to_string())
        .and_then(|r| r.map_err(|e| e.to_string()))
    {
        tracing::warn!(error = %e, "readiness: database");
        return Err(Problem::new(Code::NotReady, "the database does not answer").retry_after(5));
    }
    if let Err(e) = s.blobs.check().await {
        tracing::warn!(error = %e, "readiness: blob store");
        return Err(
            Problem::new(Code::NotReady, "the blob store cannot be written").retry_after(5),
        );
    }
    Ok(Json(json!({
        "status": "ready",
        "workers": s.config.workers,
        "busy": s.busy(),
        "renderer": s.renderer.name(),
        "time": crate::service::clock::rfc3339(now_ms()),
    }))
    .into_response())
}

/// `GET /metrics`.
pub(super) async fn metrics(State(s): State<AppState>) -> Result<Response, Problem> {
    let counts = s.store.counts().await?;
    let text = s.metrics.render(&counts, s.config.workers, s.busy());
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        text,
    )
        .into_response())
}

/// `GET /openapi.yaml`.
pub(super) async fn openapi() -> Response {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/yaml"),
        )],
        OPENAPI,
    )
        .into_response()
}
