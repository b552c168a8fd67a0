//! The HTTP API (axum): the route table, the router with its layers, and the helpers the
//! handlers share (job ids from the path, loading a job the caller may see, the job response).
//!
//! Owns: [`routes`] lists exactly what [`router`] serves (both come from one table, and a test
//! holds that list to openapi.yaml); the handlers live in [`submit`] (`POST /v1/jobs`),
//! [`jobs`] (get, list, cancel, delete), [`results`] (result downloads and the event stream)
//! and [`ops`] (health, readiness, metrics, the OpenAPI document); [`reply`] answers a
//! submission (`Prefer: wait`, idempotent replays) and [`init`] resolves its start drawing.
//! [`studio`] serves the page at `/` and its assets, outside the API's table; [`listen`] is
//! the accept loop (header timeout, connection cap, graceful shutdown).
//!
//! Behaviour: every error is an RFC 9457 problem ([`super::problem`]); a panic in a handler
//! becomes a 500 problem with nothing of the panic in it. Layers: panic catcher, request id
//! (`x-request-id`, generated when absent, echoed back), tracing spans with the request id,
//! gzip compression (never of event streams), request metrics, a 431 for headers over
//! [`MAX_HEADER_BYTES`], and on every response a
//! Content-Security-Policy ([`CSP`]) and `X-Content-Type-Options: nosniff`.
//!
//! Authentication ([`super::auth`]): every `/v1/` handler takes the [`Caller`] (401 before
//! anything else when keys exist and the request has no valid one) and sees only the
//! caller's jobs (another key's job is 404); submissions are rate-limited per key and held to
//! the key's quota of active jobs (429 with Retry-After).
//!
//! Limits: results are whole-file responses (no ranges).

mod init;
mod intake;
mod jobs;
pub mod listen;
mod ops;
mod reply;
mod results;
pub mod studio;
mod submit;
mod submit_clip;

pub use ops::OPENAPI;
pub use results::negotiate;

use super::auth::Caller;
use super::jobs::job_view;
use super::problem::{Code, Problem};
use super::store::JobRow;
use super::Shared;
use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::handler::Handler;
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{on, MethodFilter};
use axum::{Json, Router};
use std::sync::Arc;
use std::time::Instant;
use tower::ServiceBuilder;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::trace::TraceLayer;

pub type AppState = Arc<Shared>;

struct Table {
    router: Router<AppState>,
    list: Vec<(&'static str, &'static str)>,
}

impl Table {
    fn add<H, T>(mut self, method: &'static str, path: &'static str, h: H) -> Self
    where
        H: Handler<T, AppState>,
        T: 'static,
    {
        let filter = match method {
            "GET" => MethodFilter::GET,
            "POST" => MethodFilter::POST,
            _ => MethodFilter::DELETE,
        };
        self.router = self.router.route(path, on(filter, h));
        self.list.push((method, path));
        self
    }
}

fn table(max_upload: u64) -> Table {
    let limit = usize::try_from(max_upload).unwrap_or(usize::MAX);
    Table {
        router: Router::new(),
        list: Vec::new(),
    }
    .add(
        "POST",
        "/v1/jobs",
        submit::submit.layer(DefaultBodyLimit::max(limit)),
    )
    .add("GET", "/v1/jobs", jobs::list)
    .add("GET", "/v1/jobs/{id}", jobs::get_job)
    .add("DELETE", "/v1/jobs/{id}", jobs::delete_job)
    .add("GET", "/v1/jobs/{id}/events", results::job_events)
    .add("GET", "/v1/jobs/{id}/result", results::job_result)
    .add("GET", "/v1/jobs/{id}/input", results::job_input)
    .add("POST", "/v1/jobs/{id}/cancel", jobs::cancel_job)
    .add("GET", "/healthz", ops::healthz)
    .add("GET", "/readyz", ops::readyz)
    .add("GET", "/metrics", ops::metrics)
    .add("GET", "/openapi.yaml", ops::openapi)
}

/// Every (method, path template) the router serves.
pub fn routes() -> Vec<(&'static str, &'static str)> {
    table(0).list
}

/// The Content-Security-Policy of every response: only this origin's scripts, styles and
/// connections (no inline script), images also from `blob:` and `data:` URLs (the studio page
/// shows results and previews as images of blobs it fetched), no plugins, no framing.
pub const CSP: &str = "default-src 'self'; img-src 'self' blob: data:; object-src 'none'; \
                       base-uri 'none'; frame-ancestors 'none'; form-action 'self'";

/// The router with its layers, over `shared`.
pub fn router(shared: AppState) -> Router {
    table(shared.config.max_upload_bytes)
        .router
        .route("/", axum::routing::get(studio::page))
        .route("/assets/{hash}/{name}", axum::routing::get(studio::asset))
        .fallback(|| async { Problem::new(Code::NotFound, "no such resource") })
        .method_not_allowed_fallback(|| async {
            Problem::new(Code::MethodNotAllowed, "this method is not allowed here")
        })
        .layer(axum::middleware::from_fn(limit_headers))
        .layer(axum::middleware::from_fn_with_state(shared.clone(), track))
        .layer(
            ServiceBuilder::new()
                .layer(CatchPanicLayer::custom(|_: Box<dyn std::any::Any + Send>| {
                    tracing::error!("a request handler panicked");
                    Problem::new(Code::Internal, "an internal error occurred; it has been logged")
                        .into_response()
                }))
                .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
                .layer(
                    TraceLayer::new_for_http().make_span_with(|req: &Request<Body>| {
                        let rid = req
                            .headers()
                            .get("x-request-id")
                            .and_then(|v| v.to_str().ok())
                            .unwrap_or("");
                        tracing::info_span!("http", method = %req.method(), path = %req.uri().path(), request_id = %rid)
                    }),
                )
                .layer(PropagateRequestIdLayer::x_request_id())
                .layer(SetResponseHeaderLayer::overriding(
                    header::CONTENT_SECURITY_POLICY,
                    HeaderValue::from_static(CSP),
                ))
                .layer(SetResponseHeaderLayer::overriding(
                    header::X_CONTENT_TYPE_OPTIONS,
                    HeaderValue::from_static("nosniff"),
                ))
                .layer(CompressionLayer::new()),
        )
        .with_state(shared)
}

/// Largest size of a request's headers (names, values and their separators), bytes.
pub const MAX_HEADER_BYTES: usize = 16 * 1024;

/// 431 for a request whose headers exceed [`MAX_HEADER_BYTES`] (hyper's own limit, far higher,
/// answers 431 itself before any of this runs).
async fn limit_headers(req: Request, next: Next) -> Response {
    let size: usize = req
        .headers()
        .iter()
        .map(|(k, v)| k.as_str().len() + v.len() + 4)
        .sum();
    if size > MAX_HEADER_BYTES {
        return Problem::new(
            Code::HeadersTooLarge,
            format!("the request's headers take {size} bytes; at most {MAX_HEADER_BYTES} are read"),
        )
        .into_response();
    }
    next.run(req).await
}

/// Request metrics (event streams are counted, not timed).
async fn track(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let streaming = req.uri().path().ends_with("/events");
    let t = Instant::now();
    let r = next.run(req).await;
    if !streaming {
        s.metrics.http_duration.observe(t.elapsed());
    }
    s.metrics.inc(&format!(
        "linesplat_http_responses_total{{class=\"{}xx\"}}",
        r.status().as_u16() / 100
    ));
    r
}

/// A job id from the path: a UUID, else no such job.
fn job_id(raw: &str) -> Result<String, Problem> {
    uuid::Uuid::parse_str(raw)
        .map(|u| u.hyphenated().to_string())
        .map_err(|_| Problem::job_not_found(raw))
}

fn job_response(status: StatusCode, row: &JobRow) -> Response {
    let mut r = (status, Json(job_view(row))).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/jobs/{}", row.id)) {
        r.headers_mut().insert(header::LOCATION, v);
    }
    r
}

async fn load(s: &Shared, id: &str) -> Result<JobRow, Problem> {
    s.store
        .job(id)
        .await?
        .ok_or_else(|| Problem::job_not_found(id))
}

/// The job if `who` may see it; another key's job is "not found", like a missing one.
async fn load_for(s: &Shared, id: &str, who: &Caller) -> Result<JobRow, Problem> {
    let row = load(s, id).await?;
    if who.may_see(&row) {
        Ok(row)
    } else {
        Err(Problem::job_not_found(id))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_are_unique() {
        let r = routes();
        let mut seen = std::collections::HashSet::new();
        for e in &r {
            assert!(seen.insert(*e), "{e:?} twice");
        }
        assert_eq!(r.len(), 12);
    }
}
