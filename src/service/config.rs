//! Configuration of `linesplat serve`: every setting is a flag and an environment variable
//! (`LINESPLAT_*`), with the defaults documented here and in docs/service.md.
//!
//! [`ServeArgs`] is what clap parses; [`Config::from_args`] checks it and resolves the derived
//! values (the database URL and the blob directory in the data directory, durations). Nothing
//! here touches the disk but reading the webhook signing secret from `--webhook-secret-file`.
//!
//! Limits: durations are given in seconds (fractions allowed); there is no config file.

use super::blobs::BlobLocation;
use super::webhook_config::{AllowList, Secret, WebhookConfig};
use crate::engine::clip::frames::ClipLimits;
use crate::engine::input::InputLimits;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// Upload formats the service accepts (sniffed from the bytes, not the declared type): images,
/// and video containers for clip jobs (decoded by FFmpeg).
pub const ALL_FORMATS: &[&str] = &[
    "png", "jpeg", "webp", "bmp", "tiff", "gif", "mp4", "webm", "mov",
];

/// Flags (and environment variables) of `linesplat serve`.
#[derive(Clone, Debug, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0: any free port; the bound address is logged and printed).
    #[arg(long, env = "LINESPLAT_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Data directory: the SQLite database and (unless --blob-url) the blob store live here
    /// (created if missing).
    #[arg(long, env = "LINESPLAT_DATA_DIR", default_value = "linesplat-data")]
    pub data_dir: PathBuf,
    /// Blob store (uploads and results): `s3://BUCKET[/PREFIX]` (cargo feature `s3`; endpoint,
    /// region and credentials from the AWS_* environment), `file:///PATH` or a directory path
    /// (a directory shared by several nodes). Default: `DATA_DIR/blobs`.
    #[arg(long, env = "LINESPLAT_BLOB_URL")]
    pub blob_url: Option<String>,
    /// Database URL: `sqlite://PATH` (default `sqlite://DATA_DIR/linesplat.db`) or
    /// `postgres://USER:PASSWORD@HOST/DB` (many nodes on one database; it must exist).
    #[arg(long, env = "LINESPLAT_DATABASE_URL")]
    pub database_url: Option<String>,
    /// Number of fitting workers (each runs one job at a time; all share one renderer).
    #[arg(long, env = "LINESPLAT_WORKERS", default_value_t = 2)]
    pub workers: usize,
    /// Memory the running fits may hold together, MiB: each job reserves its estimate (16 MiB
    /// and 96 bytes a pixel) before it runs, and waits while the others hold too much; a job
    /// larger than all of it runs alone. 0: no limit. Default: half the machine's memory (its
    /// cgroup limit in a container).
    #[arg(long, env = "LINESPLAT_FIT_MEMORY_MB")]
    pub fit_memory_mb: Option<u64>,
    /// Largest request body of a job submission, bytes (413 past it).
    #[arg(long, env = "LINESPLAT_MAX_UPLOAD_BYTES", default_value_t = 32 * 1024 * 1024)]
    pub max_upload_bytes: u64,
    /// Largest decoded image, pixels (width × height; 413 past it, checked from the header).
    #[arg(long, env = "LINESPLAT_MAX_PIXELS", default_value_t = 16 * 1024 * 1024)]
    pub max_pixels: u64,
    /// Largest image side, pixels (413 past it, checked from the header).
    #[arg(long, env = "LINESPLAT_MAX_SIDE", default_value_t = 8192)]
    pub max_side: u32,
    /// Accepted upload formats, a comma list of png, jpeg, webp, bmp, tiff, gif and the video
    /// containers mp4, webm, mov (clip jobs; 415 otherwise).
    #[arg(
        long,
        env = "LINESPLAT_FORMATS",
        default_value = "png,jpeg,webp,bmp,tiff,gif,mp4,webm,mov",
        value_delimiter = ','
    )]
    pub formats: Vec<String>,
    /// Most frames of a clip job (413 past it).
    #[arg(long, env = "LINESPLAT_MAX_CLIP_FRAMES", default_value_t = 600)]
    pub max_clip_frames: usize,
    /// Most pixels of a clip job over all its frames (width × height × frames; 413 past it).
    /// A clip's frames are held decoded while it is fitted, 4 bytes a pixel: this bounds that
    /// memory (the default, about 400 MB).
    #[arg(long, env = "LINESPLAT_MAX_CLIP_PIXELS", default_value_t = 100_000_000)]
    pub max_clip_pixels: u64,
    /// Longest clip job, seconds of video (413 past it).
    #[arg(long, env = "LINESPLAT_MAX_CLIP_SECONDS", default_value_t = 600.0)]
    pub max_clip_seconds: f64,
    /// The ffmpeg program that decodes video uploads (MP4, WebM, MOV; ffprobe is looked for
    /// beside it). Default: `ffmpeg` on PATH. Without it (or without the `ffmpeg` cargo
    /// feature) a video upload gets a 415 that says so; animated GIF, APNG and WebP need
    /// nothing extra.
    #[arg(long, env = "LINESPLAT_FFMPEG")]
    pub ffmpeg: Option<PathBuf>,
    /// Most queued jobs; a submission past it gets 503 with Retry-After.
    #[arg(long, env = "LINESPLAT_MAX_QUEUE", default_value_t = 1000)]
    pub max_queue: u64,
    /// Largest `iterations` a job may ask for (per stage; 422 past it).
    #[arg(long, env = "LINESPLAT_MAX_ITERATIONS", default_value_t = 2000)]
    pub max_iterations: u32,
    /// Longest fit of one job, seconds: the default and the cap of `time_limit` (422 past it).
    #[arg(long, env = "LINESPLAT_MAX_JOB_SECONDS", default_value_t = 600.0)]
    pub max_job_seconds: f64,
    /// Job submissions per minute per client address (429 past it); 0 turns the limit off.
    #[arg(long, env = "LINESPLAT_RATE_LIMIT", default_value_t = 600)]
    pub rate_limit: u32,
    /// Lease of a running job, seconds: a worker renews it every third of this; a job whose
    /// lease ran out (its worker died) is queued again.
    #[arg(long, env = "LINESPLAT_LEASE_SECONDS", default_value_t = 30.0)]
    pub lease_seconds: f64,
    /// Attempts a job gets before it fails (each claim by a worker is one).
    #[arg(long, env = "LINESPLAT_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,
    /// How long finished jobs and their results are kept, seconds (default 7 days).
    #[arg(long, env = "LINESPLAT_RETENTION_SECONDS", default_value_t = 604_800.0)]
    pub retention_seconds: f64,
    /// How often the retention sweeper runs, seconds.
    #[arg(long, env = "LINESPLAT_SWEEP_SECONDS", default_value_t = 60.0)]
    pub sweep_seconds: f64,
    /// Least time between two persisted `progress` events of a job, seconds (0.1: ≤ 10/s).
    #[arg(long, env = "LINESPLAT_PROGRESS_INTERVAL", default_value_t = 0.1)]
    pub progress_interval: f64,
    /// Interval of SSE keep-alive comments, seconds.
    #[arg(long, env = "LINESPLAT_KEEPALIVE_SECONDS", default_value_t = 15.0)]
    pub keepalive_seconds: f64,
    /// Longest `Prefer: wait=N` honoured, seconds (at most 60).
    #[arg(long, env = "LINESPLAT_MAX_WAIT_SECONDS", default_value_t = 60)]
    pub max_wait_seconds: u64,
    /// On SIGTERM/SIGINT, how long running jobs may take to finish before they are stopped
    /// and handed back to the queue, seconds.
    #[arg(long, env = "LINESPLAT_SHUTDOWN_GRACE_SECONDS", default_value_t = 10.0)]
    pub shutdown_grace_seconds: f64,
    /// Longest a client may take to send a request's headers, seconds; it also bounds how long
    /// an idle keep-alive connection stays open. Past it the connection is closed.
    #[arg(long, env = "LINESPLAT_HEADER_TIMEOUT_SECONDS", default_value_t = 30.0)]
    pub header_timeout_seconds: f64,
    /// Longest pause between two pieces of an upload's body, seconds (408 past it).
    #[arg(long, env = "LINESPLAT_BODY_TIMEOUT_SECONDS", default_value_t = 60.0)]
    pub body_timeout_seconds: f64,
    /// Longest wait for a database connection, seconds: past it a request is answered 503
    /// `database_unavailable` and a worker retries later (the database is restarting or gone).
    #[arg(
        long,
        env = "LINESPLAT_DATABASE_TIMEOUT_SECONDS",
        default_value_t = 15.0
    )]
    pub database_timeout_seconds: f64,
    /// Most open client connections; past it a new connection gets a 503 and is closed. The
    /// process needs more file descriptors than this (`ulimit -n`).
    #[arg(long, env = "LINESPLAT_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// Renderer of every worker: `auto` (the GPU when an adapter exists, else the CPU), `gpu`
    /// or `cpu`. One device per process; the GPU batches the iterations of concurrent jobs.
    #[arg(long, env = "LINESPLAT_BACKEND", default_value = "auto")]
    pub backend: crate::engine::render::backend::BackendChoice,
    /// Hosts jobs may name in `webhook_url`: a comma list of `host`, `host:port`, `[v6]:port`
    /// or `*.domain` (its subdomains). Empty (the default): webhooks are off. Loopback,
    /// private and link-local addresses are reached only for hosts named exactly.
    #[arg(long, env = "LINESPLAT_WEBHOOK_ALLOW_HOSTS", value_delimiter = ',')]
    pub webhook_allow_hosts: Vec<String>,
    /// Signing secret of webhooks, `whsec_<base64>` (Standard Webhooks; 24 to 64 bytes).
    /// Prefer the environment variable or --webhook-secret-file to a flag.
    #[arg(long, env = "LINESPLAT_WEBHOOK_SECRET", hide_env_values = true)]
    pub webhook_secret: Option<String>,
    /// A file holding the signing secret (`whsec_<base64>`, surrounding whitespace ignored).
    #[arg(long, env = "LINESPLAT_WEBHOOK_SECRET_FILE")]
    pub webhook_secret_file: Option<PathBuf>,
    /// Tries of one webhook delivery, the first included (1 to 100).
    #[arg(long, env = "LINESPLAT_WEBHOOK_ATTEMPTS", default_value_t = 6)]
    pub webhook_attempts: u32,
    /// Wait before the second try of a webhook, seconds; it doubles for each later try (at
    /// most an hour).
    #[arg(
        long,
        env = "LINESPLAT_WEBHOOK_BACKOFF_SECONDS",
        default_value_t = 10.0
    )]
    pub webhook_backoff_seconds: f64,
    /// Longest webhook try (resolving, connecting, the answer), seconds.
    #[arg(
        long,
        env = "LINESPLAT_WEBHOOK_TIMEOUT_SECONDS",
        default_value_t = 10.0
    )]
    pub webhook_timeout_seconds: f64,
}

/// The machine's memory, bytes: the least of `/proc/meminfo`'s total and the cgroup's limit
/// (v2 `memory.max`, v1 `memory.limit_in_bytes`), where they can be read.
pub fn machine_memory_bytes() -> Option<u64> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let total = read("/proc/meminfo").and_then(|m| {
        m.lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|kb| kb * 1024)
    });
    // "max" (v2) and v1's page-rounded i64::MAX read as no limit.
    let cgroup = read("/sys/fs/cgroup/memory.max")
        .or_else(|| read("/sys/fs/cgroup/memory/memory.limit_in_bytes"))
        .and_then(|v| v.trim().parse::<u64>().ok())
        .filter(|&b| b < 1 << 60);
    match (total, cgroup) {
        (Some(t), Some(c)) => Some(t.min(c)),
        (t, c) => t.or(c),
    }
}

/// Checked configuration.
#[derive(Clone, Debug)]
pub struct Config {
    pub addr: SocketAddr,
    pub data_dir: PathBuf,
    pub database_url: String,
    /// Where uploads and results are stored.
    pub blobs: BlobLocation,
    pub workers: usize,
    /// What the running fits may reserve together, MiB (`None`: no limit).
    pub fit_memory_mb: Option<u64>,
    pub max_upload_bytes: u64,
    pub input_limits: InputLimits,
    /// Limits of a clip job (its `frame` limits are `input_limits`).
    pub clip_limits: ClipLimits,
    pub ffmpeg: Option<PathBuf>,
    pub formats: Vec<String>,
    pub max_queue: u64,
    pub max_iterations: u32,
    pub max_job_time: Duration,
    pub rate_limit: u32,
    pub lease: Duration,
    pub max_attempts: u32,
    pub retention: Duration,
    pub sweep_every: Duration,
    pub progress_interval: Duration,
    pub keepalive: Duration,
    pub max_wait: Duration,
    pub shutdown_grace: Duration,
    pub header_timeout: Duration,
    pub body_timeout: Duration,
    pub database_timeout: Duration,
    pub max_connections: usize,
    pub backend: crate::engine::render::backend::BackendChoice,
    pub webhooks: WebhookConfig,
}

fn seconds(name: &str, v: f64, allow_zero: bool) -> Result<Duration, String> {
    if !v.is_finite() || v < 0.0 || (!allow_zero && v == 0.0) {
        return Err(format!(
            "--{name} {v}: expected a {} number of seconds",
            if allow_zero {
                "non-negative"
            } else {
                "positive"
            }
        ));
    }
    Duration::try_from_secs_f64(v).map_err(|_| format!("--{name} {v}: out of range"))
}

/// The webhook settings: the allow-list parsed, the secret read and decoded.
fn webhook_config(a: &ServeArgs) -> Result<WebhookConfig, String> {
    let allow = AllowList::parse(&a.webhook_allow_hosts)
        .map_err(|e| format!("--webhook-allow-hosts: {e}"))?;
    let secret = match (&a.webhook_secret, &a.webhook_secret_file) {
        (Some(_), Some(_)) => {
            return Err("--webhook-secret and --webhook-secret-file: give one of them".into())
        }
        (Some(s), None) => Some(Secret::parse(s).map_err(|e| format!("--webhook-secret: {e}"))?),
        (None, Some(p)) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| format!("--webhook-secret-file {}: {e}", p.display()))?;
            Some(
                Secret::parse(&text)
                    .map_err(|e| format!("--webhook-secret-file {}: {e}", p.display()))?,
            )
        }
        (None, None) => None,
    };
    if !allow.is_empty() && secret.is_none() {
        return Err(
            "--webhook-allow-hosts needs a signing secret: --webhook-secret-file or \
                    LINESPLAT_WEBHOOK_SECRET (whsec_<base64>)"
                .into(),
        );
    }
    if a.webhook_attempts == 0 || a.webhook_attempts > 100 {
        return Err(format!(
            "--webhook-attempts {}: expected 1 to 100",
            a.webhook_attempts
        ));
    }
    Ok(WebhookConfig {
        allow,
        secret,
        attempts: a.webhook_attempts,
        backoff: seconds("webhook-backoff-seconds", a.webhook_backoff_seconds, false)?,
        timeout: seconds("webhook-timeout-seconds", a.webhook_timeout_seconds, false)?,
    })
}

impl Config {
    /// Checks the flags and resolves the derived settings.
    pub fn from_args(a: &ServeArgs) -> Result<Config, String> {
        if a.workers == 0 || a.workers > 256 {
            return Err(format!("--workers {}: expected 1 to 256", a.workers));
        }
        let mut formats = Vec::new();
        for f in &a.formats {
            let f = f.trim().to_ascii_lowercase();
            let f = if f == "jpg" { "jpeg".to_string() } else { f };
            if f.is_empty() {
                continue;
            }
            if !ALL_FORMATS.contains(&f.as_str()) {
                return Err(format!(
                    "--formats: unknown format {f:?}; expected some of {}",
                    ALL_FORMATS.join(", ")
                ));
            }
            formats.push(f);
        }
        if formats.is_empty() {
            return Err("--formats: at least one format is needed".into());
        }
        let most = crate::engine::splat::budget::MAX_CANVAS_PIXELS;
        if a.max_pixels == 0 || a.max_pixels > most {
            return Err(format!(
                "--max-pixels {}: expected 1 to {most} (the largest canvas a render draws)",
                a.max_pixels
            ));
        }
        if a.max_clip_frames == 0 || a.max_clip_pixels == 0 {
            return Err("--max-clip-frames and --max-clip-pixels: expected at least 1".into());
        }
        if a.max_attempts == 0 {
            return Err("--max-attempts 0: a job needs at least one attempt".into());
        }
        if a.max_wait_seconds > 60 {
            return Err(format!(
                "--max-wait-seconds {}: at most 60",
                a.max_wait_seconds
            ));
        }
        if a.max_connections == 0 || a.max_connections > 1_000_000 {
            return Err(format!(
                "--max-connections {}: expected 1 to 1000000",
                a.max_connections
            ));
        }
        let webhooks = webhook_config(a)?;
        let database_url = match &a.database_url {
            Some(u) => u.clone(),
            None => format!("sqlite://{}", a.data_dir.join("linesplat.db").display()),
        };
        // A blank value (an empty environment variable) means the default.
        let blobs = match a.blob_url.as_deref().map(str::trim) {
            None | Some("") => BlobLocation::Dir(a.data_dir.join("blobs")),
            Some(u) => BlobLocation::parse(u).map_err(|e| format!("--blob-url {u}: {e}"))?,
        };
        Ok(Config {
            addr: a.addr,
            data_dir: a.data_dir.clone(),
            database_url,
            blobs,
            workers: a.workers,
            fit_memory_mb: match a.fit_memory_mb {
                Some(0) => None,
                Some(mb) => Some(mb),
                None => machine_memory_bytes().map(|b| (b / 2) >> 20),
            },
            max_upload_bytes: a.max_upload_bytes,
            input_limits: InputLimits {
                max_pixels: a.max_pixels,
                max_side: a.max_side,
            },
            clip_limits: ClipLimits {
                frame: InputLimits {
                    max_pixels: a.max_pixels,
                    max_side: a.max_side,
                },
                max_frames: a.max_clip_frames,
                max_total_pixels: a.max_clip_pixels,
                max_duration: seconds("max-clip-seconds", a.max_clip_seconds, false)?,
            },
            ffmpeg: a.ffmpeg.clone(),
            formats,
            max_queue: a.max_queue,
            max_iterations: a.max_iterations,
            max_job_time: seconds("max-job-seconds", a.max_job_seconds, false)?,
            rate_limit: a.rate_limit,
            lease: seconds("lease-seconds", a.lease_seconds, false)?,
            max_attempts: a.max_attempts,
            retention: seconds("retention-seconds", a.retention_seconds, false)?,
            sweep_every: seconds("sweep-seconds", a.sweep_seconds, false)?,
            progress_interval: seconds("progress-interval", a.progress_interval, true)?,
            keepalive: seconds("keepalive-seconds", a.keepalive_seconds, false)?,
            max_wait: Duration::from_secs(a.max_wait_seconds),
            shutdown_grace: seconds("shutdown-grace-seconds", a.shutdown_grace_seconds, true)?,
            header_timeout: seconds("header-timeout-seconds", a.header_timeout_seconds, false)?,
            body_timeout: seconds("body-timeout-seconds", a.body_timeout_seconds, false)?,
            database_timeout: seconds(
                "database-timeout-seconds",
                a.database_timeout_seconds,
                false,
            )?,
            max_connections: a.max_connections,
            backend: a.backend,
            webhooks,
        })
    }

    /// The defaults (and any `LINESPLAT_*` environment variables) with the data directory
    /// `dir` and any free port on 127.0.0.1: what tests and embedders start from.
    pub fn for_dir(dir: impl Into<PathBuf>) -> Result<Config, String> {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct P {
            #[command(flatten)]
            a: ServeArgs,
        }
        let mut a = P::try_parse_from(["serve"]).map_err(|e| e.to_string())?.a;
        a.addr = SocketAddr::from(([127, 0, 0, 1], 0));
        a.data_dir = dir.into();
        a.database_url = None;
        a.blob_url = None;
        Config::from_args(&a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_resolve_and_database_lives_in_the_data_dir() {
        let c = Config::for_dir("/tmp/x").unwrap();
        assert_eq!(c.database_url, "sqlite:///tmp/x/linesplat.db");
        assert_eq!(c.formats.len(), ALL_FORMATS.len());
        assert_eq!(c.progress_interval, Duration::from_millis(100));
        assert_eq!(c.addr.port(), 0);
        assert_eq!(c.blobs, BlobLocation::Dir("/tmp/x/blobs".into()));
    }

    fn with_blob_url(url: &str) -> Result<Config, String> {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct P {
            #[command(flatten)]
            a: ServeArgs,
        }
        let a = P::try_parse_from(["serve", "--data-dir", "/d", "--blob-url", url])
            .map_err(|e| e.to_string())?
            .a;
        Config::from_args(&a)
    }

    #[test]
    fn blob_urls_resolve_or_are_refused_by_name() {
        let dir = |u: &str| with_blob_url(u).unwrap().blobs;
        assert_eq!(dir("/srv/blobs"), BlobLocation::Dir("/srv/blobs".into()));
        assert_eq!(dir("rel/blobs"), BlobLocation::Dir("rel/blobs".into()));
        assert_eq!(dir("file:///srv/b"), BlobLocation::Dir("/srv/b".into()));
        assert_eq!(dir(" "), BlobLocation::Dir("/d/blobs".into()));
        for (url, want) in [
            ("file://host/x", "file:///ABSOLUTE/PATH"),
            ("gs://bucket", "unsupported scheme \"gs\""),
            ("https://s3.example.com/b", "unsupported scheme \"https\""),
        ] {
            let e = with_blob_url(url).unwrap_err();
            assert!(e.starts_with(&format!("--blob-url {url}: ")), "{e}");
            assert!(e.contains(want), "{url}: {e}");
        }
        let s3 = with_blob_url("s3://bucket/some/prefix/");
        if cfg!(feature = "s3") {
            let BlobLocation::S3(l) = s3.unwrap().blobs else {
                panic!("not an S3 location")
            };
            assert_eq!(
                (l.bucket.as_str(), l.prefix.as_str()),
                ("bucket", "some/prefix")
            );
            assert_eq!(l.to_string(), "s3://bucket/some/prefix");
            assert_eq!(dir("s3://b").to_string(), "s3://b");
            for (url, want) in [
                ("s3://", "no bucket"),
                ("s3:///x", "no bucket"),
                ("s3://user@b/x", "bad bucket name"),
                ("s3://b/x/../y", "bad prefix"),
                ("s3://b//y", "bad prefix"),
                ("s3://b/x?versionId=1", "bad prefix"),
            ] {
                let e = with_blob_url(url).unwrap_err();
                assert!(e.contains(want), "{url}: {e}");
            }
        } else {
            let e = s3.unwrap_err();
            assert!(e.contains("rebuild with --features s3"), "{e}");
        }
    }

    #[test]
    fn bad_values_are_named() {
        let mut a = {
            use clap::Parser;
            #[derive(clap::Parser)]
            struct P {
                #[command(flatten)]
                a: ServeArgs,
            }
            P::try_parse_from(["serve", "--formats", "png,jpg"])
                .unwrap()
                .a
        };
        // A larger image than any render draws (budget::MAX_CANVAS_PIXELS) would be accepted,
        // initialised and then refused by the fit: refused at start-up instead.
        a.max_pixels = 1 << 28;
        assert!(Config::from_args(&a).is_ok());
        for bad in [0, (1 << 28) + 1, u64::MAX] {
            a.max_pixels = bad;
            let e = Config::from_args(&a).unwrap_err();
            let want = format!("--max-pixels {bad}: expected 1 to 268435456");
            assert!(e.contains(&want), "{e}");
        }
        a.max_pixels = 1 << 24;
        assert_eq!(
            Config::from_args(&a).unwrap().formats,
            vec!["png".to_string(), "jpeg".to_string()]
        );
        a.formats = vec!["svg".into()];
        assert!(Config::from_args(&a).unwrap_err().contains("\"svg\""));
        a.formats = vec!["png".into()];
        a.lease_seconds = -1.0;
        assert!(Config::from_args(&a)
            .unwrap_err()
            .contains("--lease-seconds"));
        a.lease_seconds = 1.0;
        a.workers = 0;
        assert!(Config::from_args(&a).unwrap_err().contains("--workers"));
        a.workers = 1;
        // The fits' memory: half the machine's by default, 0 for no limit, or as given.
        let half = machine_memory_bytes().map(|b| (b / 2) >> 20);
        assert!(half.is_some_and(|mb| mb > 0), "Linux says its memory");
        assert_eq!(Config::from_args(&a).unwrap().fit_memory_mb, half);
        a.fit_memory_mb = Some(0);
        assert_eq!(Config::from_args(&a).unwrap().fit_memory_mb, None);
        a.fit_memory_mb = Some(512);
        assert_eq!(Config::from_args(&a).unwrap().fit_memory_mb, Some(512));
        assert!(!Config::from_args(&a).unwrap().webhooks.enabled());
        a.webhook_allow_hosts = vec!["hooks.example.com".into()];
        assert!(Config::from_args(&a)
            .unwrap_err()
            .contains("needs a signing secret"));
        a.webhook_secret = Some("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw".into());
        assert!(Config::from_args(&a).unwrap().webhooks.enabled());
        a.webhook_backoff_seconds = 0.0;
        assert!(Config::from_args(&a)
            .unwrap_err()
            .contains("--webhook-backoff-seconds"));
        a.webhook_backoff_seconds = 1.0;
        a.webhook_secret = Some("hunter2".into());
        let e = Config::from_args(&a).unwrap_err();
        assert!(
            e.contains("--webhook-secret") && !e.contains("hunter2"),
            "{e}"
        );
        a.webhook_secret = None;
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw\n").unwrap();
        a.webhook_secret_file = Some(f.path().to_path_buf());
        assert!(Config::from_args(&a).unwrap().webhooks.enabled());
        a.webhook_allow_hosts = vec!["http://x/".into()];
        assert!(Config::from_args(&a)
            .unwrap_err()
            .contains("--webhook-allow-hosts"));
    }
}
