//! The HTTP service (`linesplat serve`, feature `service`): vectorization jobs over a REST API
//! with a persistent queue, a worker pool, progress over Server-Sent Events and stored results.
//! docs/service.md; the contract is `openapi.yaml`.
//!
//! Modules: [`config`] (flags and environment), [`http`] (router, handlers, limits),
//! [`problem`] (RFC 9457 errors), [`jobs`] (options and the job resource), [`store`] (SQLite or
//! PostgreSQL queue and event log through sqlx), [`blobs`] (upload and result files: a
//! directory, or with the feature `s3` an S3-compatible bucket), [`worker`] (pool, leases, heartbeat,
//! reaper, retention sweeper), [`events`] (live fan-out and SSE), [`metrics`] (Prometheus text),
//! [`auth`] (API keys), [`ratelimit`], [`clock`], [`crashpoint`] (exact kill points for the crash tests), [`healthcheck`] (the readiness probe command),
//! [`webhooks`] (signed POSTs of the job resource
//! when a job ends, retried, from any node) and [`webhook_config`] (their settings).
//!
//! One job: upload → checks (size, format, pixels from the header, full decode) → blobs →
//! queued row committed → 202 → a worker claims it with a lease → `pipeline::vectorize` on the
//! shared renderer (progress events as it goes) → results written atomically → succeeded and
//! `done` in one transaction. Every step leaves state that survives a crash of the process.
//!
//! Several nodes: many `linesplat serve` processes may share one PostgreSQL database
//! (`--database-url postgres://...`) and one blob store (`--blob-url`: a directory on a shared
//! file system or, with the feature `s3`, an S3-compatible bucket): workers of every node claim
//! from the one queue, and event streams follow jobs that run on other nodes (see [`events`]).
//!
//! API keys ([`auth`]): off while none exist, on (with per-key isolation, rate limits and
//! quotas) once one does.

pub mod auth;
pub mod blobs;
pub mod clip_input;
pub mod clip_job;
pub mod clock;
pub mod config;
pub mod crashpoint;
pub mod events;
pub mod healthcheck;
pub mod http;
pub mod jobs;
pub mod keys;
pub mod metrics;
pub mod problem;
pub mod ratelimit;
pub mod run;
pub mod store;
pub mod webhook_config;
pub mod webhooks;
pub mod worker;

use crate::engine::render::Renderer;
/// The S3-compatible blob store, [`blobs::s3`], under the path the S3 integration tests use.
#[cfg(feature = "s3")]
pub use blobs::s3 as blobs_s3;
use blobs::BlobStore;
pub use config::{Config, ServeArgs};
use events::Hub;
use metrics::Metrics;
use ratelimit::RateLimiter;
use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use store::Store;
use tokio::sync::{watch, Notify, Semaphore};
use worker::{RunFlags, StopCause};

/// State shared by the handlers and the workers.
pub struct Shared {
    pub config: Config,
    pub store: Store,
    pub blobs: Arc<dyn BlobStore>,
    /// The one renderer every worker uses.
    pub renderer: Arc<dyn Renderer>,
    pub hub: Hub,
    pub metrics: Arc<Metrics>,
    /// Wakes an idle worker when a job is queued.
    pub wake: Notify,
    /// Wakes the webhook delivery loop when a job with a webhook ends.
    pub webhook_wake: Notify,
    pub rate: RateLimiter,
    /// Whether API keys exist (authentication on), cached.
    pub auth: auth::AuthMode,
    /// Bounds concurrent full decodes of uploads (memory).
    pub decode_slots: Semaphore,
    /// The memory the running fits may reserve, MiB (`Config::fit_memory_mb`); `None`: no
    /// limit.
    pub fit_memory: Option<Semaphore>,
    running: Mutex<HashMap<String, Arc<RunFlags>>>,
    shutdown: watch::Sender<bool>,
}

impl Shared {
    pub fn shutdown_rx(&self) -> watch::Receiver<bool> {
        self.shutdown.subscribe()
    }

    pub fn shutting_down(&self) -> bool {
        *self.shutdown.borrow()
    }

    fn begin_shutdown(&self) {
        self.shutdown.send_replace(true);
    }

    fn running(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<RunFlags>>> {
        self.running.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn register(&self, id: &str, flags: Arc<RunFlags>) {
        self.running().insert(id.to_string(), flags);
    }

    fn unregister(&self, id: &str) {
        self.running().remove(id);
    }

    /// Stops the fit of a job running in this process; whether one was.
    pub fn stop_running(&self, id: &str, cause: StopCause) -> bool {
        match self.running().get(id) {
            Some(f) => {
                f.stop(cause);
                true
            }
            None => false,
        }
    }

    /// Number of jobs running in this process.
    pub fn busy(&self) -> usize {
        self.running().len()
    }
}

/// A bound, not yet serving, service.
pub struct Server {
    shared: Arc<Shared>,
    listener: tokio::net::TcpListener,
}

impl Server {
    /// Creates the data directory, opens (and migrates) the database and the blob store, and
    /// binds the address.
    pub async fn bind(config: Config, renderer: Arc<dyn Renderer>) -> Result<Server, String> {
        std::fs::create_dir_all(&config.data_dir)
            .map_err(|e| format!("data directory {}: {e}", config.data_dir.display()))?;
        let blobs =
            blobs::open(&config.blobs).map_err(|e| format!("blob store {}: {e}", config.blobs))?;
        Self::bind_with_blobs(config, renderer, blobs).await
    }

    /// As [`Server::bind`], over a blob store of the caller's (`config.blobs` only names it
    /// in messages): an embedder's own store, or a test's that fails on purpose.
    pub async fn bind_with_blobs(
        config: Config,
        renderer: Arc<dyn Renderer>,
        blobs: Arc<dyn blobs::BlobStore>,
    ) -> Result<Server, String> {
        std::fs::create_dir_all(&config.data_dir)
            .map_err(|e| format!("data directory {}: {e}", config.data_dir.display()))?;
        // Not fatal: the store may come up later; /readyz reports it meanwhile.
        if let Err(e) = blobs.check().await {
            tracing::warn!(store = %config.blobs, error = %e, "the blob store cannot be written yet");
        }
        let store = Store::open_with(
            &config.database_url,
            config.retention,
            config.database_timeout,
        )
        .await?;
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .map_err(|e| format!("listening on {}: {e}", config.addr))?;
        let decode = config.workers.clamp(1, 4);
        let fit_memory = config
            .fit_memory_mb
            .map(|mb| Semaphore::new(mb.clamp(1, Semaphore::MAX_PERMITS as u64) as usize));
        let shared = Arc::new(Shared {
            rate: RateLimiter::new(config.rate_limit),
            auth: auth::AuthMode::default(),
            config,
            store,
            blobs,
            renderer,
            hub: Hub::default(),
            metrics: Arc::new(Metrics::default()),
            wake: Notify::new(),
            webhook_wake: Notify::new(),
            decode_slots: Semaphore::new(decode),
            fit_memory,
            running: Mutex::new(HashMap::new()),
            shutdown: watch::channel(false).0,
        });
        Ok(Server { shared, listener })
    }

    pub fn local_addr(&self) -> Result<SocketAddr, String> {
        self.listener.local_addr().map_err(|e| e.to_string())
    }

    pub fn shared(&self) -> Arc<Shared> {
        self.shared.clone()
    }

    /// Serves until `signal` resolves, then shuts down gracefully: new requests are refused,
    /// event streams close, running jobs get the grace period to finish and are then stopped
    /// and handed back to the queue.
    pub async fn run(
        self,
        signal: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), String> {
        let shared = self.shared;
        let mut workers = Vec::new();
        for n in 0..shared.config.workers {
            workers.push(tokio::spawn(worker::worker_loop(shared.clone(), n)));
        }
        let reaper = tokio::spawn(worker::reaper_loop(shared.clone()));
        let follower = tokio::spawn(events::follow_other_nodes(shared.clone()));
        let sweeper = tokio::spawn(worker::sweeper_loop(shared.clone()));
        let hooks = tokio::spawn(webhooks::delivery_loop(shared.clone()));
        let grace = {
            let shared = shared.clone();
            tokio::spawn(async move {
                let mut rx = shared.shutdown_rx();
                let _ = rx.wait_for(|s| *s).await;
                tokio::time::sleep(shared.config.shutdown_grace).await;
                let ids: Vec<String> = shared.running().keys().cloned().collect();
                for id in ids {
                    tracing::info!(job = %id, "grace period over; stopping the fit");
                    shared.stop_running(&id, StopCause::Shutdown);
                }
            })
        };
        let app = http::router(shared.clone());
        let on_signal = {
            let shared = shared.clone();
            async move {
                signal.await;
                tracing::info!("shutting down");
                shared.begin_shutdown();
            }
        };
        let limits = http::listen::ConnLimits {
            header_timeout: shared.config.header_timeout,
            max_connections: shared.config.max_connections,
            // Requests in flight when the signal came get as long as running jobs do.
            drain: shared
                .config
                .shutdown_grace
                .max(std::time::Duration::from_secs(1)),
        };
        http::listen::serve(
            self.listener,
            app,
            limits,
            shared.metrics.clone(),
            on_signal,
        )
        .await;
        shared.begin_shutdown();
        for w in workers {
            let _ = w.await;
        }
        grace.abort();
        let _ = reaper.await;
        let _ = sweeper.await;
        let _ = hooks.await;
        let _ = follower.await;
        shared.store.close().await;
        tracing::info!("stopped");
        Ok(())
    }
}

/// Why `linesplat serve` stopped.
#[derive(Debug)]
pub enum ServeError {
    /// A flag or environment variable has a bad value (exit code 2).
    Config(String),
    /// Starting or running failed (exit code 1).
    Runtime(String),
}

impl ServeError {
    pub fn exit_code(&self) -> u8 {
        match self {
            ServeError::Config(_) => 2,
            ServeError::Runtime(_) => 1,
        }
    }
}

impl std::fmt::Display for ServeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ServeError::Config(m) | ServeError::Runtime(m) => f.write_str(m),
        }
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}

/// `linesplat serve`: logs to stderr (filter from `RUST_LOG`, default `info`), prints
/// `linesplat: listening on http://ADDR` on stdout once bound, serves until SIGTERM/SIGINT.
pub fn run_cli(args: &ServeArgs) -> Result<(), ServeError> {
    let config = Config::from_args(args).map_err(ServeError::Config)?;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    // One renderer (one device) for the process; `auto` falls back to the CPU, logged.
    let choice = config.backend;
    let selected = crate::engine::render::backend::select(choice)
        .map_err(|e| ServeError::Config(format!("--backend {}: {e}", choice.as_str())))?;
    tracing::info!(
        backend = choice.as_str(),
        renderer = selected.renderer.name(),
        detail = %selected.detail,
        "renderer chosen"
    );
    let renderer: Arc<dyn Renderer> = selected.renderer;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| ServeError::Runtime(format!("starting the runtime: {e}")))?;
    rt.block_on(async {
        let server = Server::bind(config, renderer)
            .await
            .map_err(ServeError::Runtime)?;
        let addr = server.local_addr().map_err(ServeError::Runtime)?;
        {
            use std::io::Write;
            let mut out = std::io::stdout();
            let _ = writeln!(out, "linesplat: listening on http://{addr}");
            let _ = out.flush();
        }
        tracing::info!(%addr, renderer = renderer_name(&server), "listening");
        server
            .run(shutdown_signal())
            .await
            .map_err(ServeError::Runtime)
    })
}

fn renderer_name(s: &Server) -> &'static str {
    s.shared.renderer.name()
}
