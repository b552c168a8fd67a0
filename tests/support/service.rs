//! Helpers of the service tests: a real server on 127.0.0.1 over a real SQLite file in a
//! temporary directory (or, when `LINESPLAT_TEST_DATABASE_URL` names a PostgreSQL server, over
//! a fresh PostgreSQL database of its own), test drawings rendered by the crate's own renderer, an SSE reader, and
//! the OpenAPI document as a response validator.

#![allow(dead_code)]

use kurbo::Point;
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::{Drawing, Stroke};
use linesplat::service::{Config, Server, Shared};
use rand::{Rng, SeedableRng};
use serde_json::Value;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A drawing of `n` smooth strokes (3-5 px wide) on a `size`² canvas.
pub fn drawing(size: u32, n: usize, seed: u64) -> Drawing {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let s = size as f64;
    let mut d = Drawing::new(size, size);
    for _ in 0..n {
        let mut p = |lo: f64, hi: f64| {
            Point::new(rng.random_range(lo..hi) * s, rng.random_range(lo..hi) * s)
        };
        let pts = vec![p(0.1, 0.9), p(0.1, 0.9), p(0.1, 0.9), p(0.1, 0.9)];
        let w = 3.0 + 2.0 * (d.strokes.len() % 3) as f64 / 2.0;
        d.push(Stroke::new(0, pts, w));
    }
    d
}

/// The drawing rendered to a grey PNG.
pub fn png(size: u32, n: usize, seed: u64) -> Vec<u8> {
    CpuRenderer::new()
        .render(&drawing(size, n, seed))
        .expect("render")
        .to_png()
        .expect("png")
}

/// An animated GIF of `pngs` (images of one size), 10 frames a second, looping.
pub fn animated_gif(pngs: &[Vec<u8>]) -> Vec<u8> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let mut out = Vec::new();
    {
        let mut e = GifEncoder::new(&mut out);
        e.set_repeat(Repeat::Infinite).expect("gif");
        for p in pngs {
            let img = image::load_from_memory(p).expect("a png").to_rgba8();
            e.encode_frame(image::Frame::from_parts(
                img,
                0,
                0,
                image::Delay::from_numer_denom_ms(100, 1),
            ))
            .expect("gif frame");
        }
    }
    out
}

/// The PostgreSQL server of the tests: `LINESPLAT_TEST_DATABASE_URL`
/// (`postgres://USER:PASSWORD@HOST/DB`, a role that may create databases), if set.
pub fn pg_url() -> Option<String> {
    std::env::var("LINESPLAT_TEST_DATABASE_URL")
        .ok()
        .filter(|u| !u.trim().is_empty())
}

/// Which database the service tests run on, printed once per test binary.
pub fn backend() -> &'static str {
    static SAID: std::sync::Once = std::sync::Once::new();
    let b = if pg_url().is_some() {
        "PostgreSQL"
    } else {
        "SQLite"
    };
    SAID.call_once(|| {
        say(&format!(
            "service tests on {b} (set LINESPLAT_TEST_DATABASE_URL=postgres://... for PostgreSQL)"
        ))
    });
    b
}

/// Writes a line to stderr past the test harness's capture (which takes only `eprintln!`), so
/// a skip or the database in use shows in every run.
pub fn say(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// `url` with its database name replaced by `db`.
fn with_database(url: &str, db: &str) -> String {
    let (base, query) = match url.split_once('?') {
        Some((b, q)) => (b, format!("?{q}")),
        None => (url, String::new()),
    };
    let scheme_end = base.find("://").map(|i| i + 3).unwrap_or(0);
    let host_end = base[scheme_end..]
        .find('/')
        .map(|i| scheme_end + i)
        .unwrap_or(base.len());
    format!("{}/{db}{query}", &base[..host_end])
}

/// A fresh PostgreSQL database on the test server (`None` without one).
pub async fn fresh_pg_database() -> Option<String> {
    use sqlx::migrate::MigrateDatabase;
    let url = pg_url()?;
    let name = format!("linesplat_t_{}", uuid::Uuid::new_v4().simple());
    let db = with_database(&url, &name);
    sqlx::Postgres::create_database(&db)
        .await
        .unwrap_or_else(|e| panic!("creating test database {name}: {e}"));
    Some(db)
}

/// The database URL of a data directory: SQLite in it, or the PostgreSQL database made for
/// it (created on first use and remembered in the directory, so a restart finds it again).
pub async fn db_url(dir: &std::path::Path) -> String {
    backend();
    if pg_url().is_none() {
        return format!("sqlite://{}", dir.join("linesplat.db").display());
    }
    let memo = dir.join("test-database-url");
    if let Ok(u) = std::fs::read_to_string(&memo) {
        return u;
    }
    let u = fresh_pg_database().await.expect("a PostgreSQL URL");
    std::fs::write(&memo, &u).expect("remember the test database");
    u
}

/// A server on its own data directory.
pub struct TestServer {
    pub base: String,
    pub dir: Arc<tempfile::TempDir>,
    pub shared: Arc<Shared>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<Result<(), String>>>,
}

pub fn config(dir: &std::path::Path) -> Config {
    let mut c = Config::for_dir(dir).expect("default config");
    c.workers = 1;
    c.lease = Duration::from_secs(5);
    c.progress_interval = Duration::from_millis(20);
    c.keepalive = Duration::from_secs(1);
    c.shutdown_grace = Duration::from_secs(0);
    c
}

impl TestServer {
    pub async fn start(tweak: impl FnOnce(&mut Config)) -> TestServer {
        let dir = Arc::new(tempfile::tempdir().expect("tempdir"));
        Self::start_in(dir, tweak).await
    }

    /// A server over an existing data directory (a restart).
    pub async fn start_in(
        dir: Arc<tempfile::TempDir>,
        tweak: impl FnOnce(&mut Config),
    ) -> TestServer {
        Self::start_over(dir, tweak, None).await
    }

    /// A server whose blob store is `blobs` (a test's that fails on purpose).
    pub async fn start_with_blobs(
        blobs: Arc<dyn linesplat::service::blobs::BlobStore>,
        tweak: impl FnOnce(&mut Config),
    ) -> TestServer {
        let dir = Arc::new(tempfile::tempdir().expect("tempdir"));
        Self::start_over(dir, tweak, Some(blobs)).await
    }

    async fn start_over(
        dir: Arc<tempfile::TempDir>,
        tweak: impl FnOnce(&mut Config),
        blobs: Option<Arc<dyn linesplat::service::blobs::BlobStore>>,
    ) -> TestServer {
        let mut c = config(dir.path());
        c.database_url = db_url(dir.path()).await;
        tweak(&mut c);
        let renderer = Arc::new(CpuRenderer::new());
        let server = match blobs {
            Some(b) => Server::bind_with_blobs(c, renderer, b).await,
            None => Server::bind(c, renderer).await,
        }
        .expect("bind");
        let addr = server.local_addr().expect("addr");
        let shared = server.shared();
        let (tx, rx) = tokio::sync::oneshot::channel();
        let task = tokio::spawn(server.run(async {
            let _ = rx.await;
        }));
        TestServer {
            base: format!("http://{addr}"),
            dir,
            shared,
            stop: Some(tx),
            task: Some(task),
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// Graceful shutdown; waits until the server has stopped.
    pub async fn stop(mut self) -> Arc<tempfile::TempDir> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            tokio::time::timeout(Duration::from_secs(30), t)
                .await
                .expect("server stops within 30 s")
                .expect("server task")
                .expect("server result");
        }
        self.dir.clone()
    }
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .expect("client")
}

/// A multipart form with the given parts.
pub fn form(file: Option<Vec<u8>>, options: Option<&Value>) -> reqwest::multipart::Form {
    let mut f = reqwest::multipart::Form::new();
    if let Some(b) = file {
        f = f.part(
            "file",
            reqwest::multipart::Part::bytes(b)
                .file_name("drawing.png")
                .mime_str("image/png")
                .expect("mime"),
        );
    }
    if let Some(o) = options {
        f = f.part(
            "options",
            reqwest::multipart::Part::text(o.to_string())
                .mime_str("application/json")
                .expect("mime"),
        );
    }
    f
}

/// One received Server-Sent Event.
#[derive(Clone, Debug, PartialEq)]
pub struct Sse {
    pub id: Option<i64>,
    pub event: String,
    pub data: String,
}

impl Sse {
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.data)
            .unwrap_or_else(|e| panic!("event data {:?}: {e}", self.data))
    }
}

/// Reads an event stream until it ends, `stop(event)` says so, or `limit` passes. Returns
/// the events and how many keep-alive comments came.
pub async fn read_sse(
    resp: reqwest::Response,
    limit: Duration,
    mut stop: impl FnMut(&Sse) -> bool,
) -> (Vec<Sse>, usize) {
    use futures_util::StreamExt;
    let mut stream = resp.bytes_stream();
    let mut buf = String::new();
    let mut out = Vec::new();
    let mut comments = 0;
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        let chunk = match tokio::time::timeout_at(deadline, stream.next()).await {
            Err(_) => break,
            Ok(None) => break,
            Ok(Some(c)) => c.expect("stream chunk"),
        };
        buf.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf[..end].to_string();
            buf.drain(..end + 2);
            let mut ev = Sse {
                id: None,
                event: "message".into(),
                data: String::new(),
            };
            let mut has_field = false;
            for line in block.lines() {
                if line.starts_with(':') {
                    comments += 1;
                    continue;
                }
                let (k, v) = line.split_once(':').unwrap_or((line, ""));
                let v = v.strip_prefix(' ').unwrap_or(v);
                has_field = true;
                match k {
                    "id" => ev.id = v.parse().ok(),
                    "event" => ev.event = v.to_string(),
                    "data" => {
                        if !ev.data.is_empty() {
                            ev.data.push('\n');
                        }
                        ev.data.push_str(v);
                    }
                    _ => {}
                }
            }
            if has_field {
                let done = stop(&ev);
                out.push(ev);
                if done {
                    return (out, comments);
                }
            }
        }
    }
    (out, comments)
}

/// Polls a job until `pred` holds for it (or panics after `limit`).
pub async fn wait_job(
    c: &reqwest::Client,
    s: &TestServer,
    id: &str,
    limit: Duration,
    pred: impl Fn(&Value) -> bool,
) -> Value {
    let t = Instant::now();
    loop {
        let v: Value = c
            .get(s.url(&format!("/v1/jobs/{id}")))
            .send()
            .await
            .expect("get job")
            .json()
            .await
            .expect("job json");
        spec().check("GET", "/v1/jobs/{id}", 200, "application/json", Some(&v));
        if pred(&v) {
            return v;
        }
        assert!(
            t.elapsed() < limit,
            "job {id} did not reach the state in {limit:?}: {v}"
        );
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

pub fn terminal(v: &Value) -> bool {
    matches!(
        v["status"].as_str(),
        Some("succeeded" | "failed" | "canceled")
    )
}

/// The OpenAPI document, parsed once.
pub fn spec() -> &'static Spec {
    static SPEC: std::sync::OnceLock<Spec> = std::sync::OnceLock::new();
    SPEC.get_or_init(Spec::load)
}

/// The OpenAPI document, as a validator of responses.
pub struct Spec {
    pub doc: Value,
}

impl Spec {
    pub fn load() -> Spec {
        let doc: Value =
            serde_norway::from_str(linesplat::service::http::OPENAPI).expect("openapi.yaml parses");
        Spec { doc }
    }

    fn resolve<'a>(&'a self, v: &'a Value) -> &'a Value {
        match v.get("$ref").and_then(Value::as_str) {
            Some(r) => {
                let ptr = r.trim_start_matches('#');
                self.doc
                    .pointer(ptr)
                    .unwrap_or_else(|| panic!("dangling $ref {r}"))
            }
            None => v,
        }
    }

    /// Asserts that `status` is declared for the operation and, for a JSON body, that the body
    /// matches the declared schema of that content type.
    pub fn check(
        &self,
        method: &str,
        path: &str,
        status: u16,
        content_type: &str,
        body: Option<&Value>,
    ) {
        let op = &self.doc["paths"][path][method.to_ascii_lowercase()];
        assert!(op.is_object(), "{method} {path} is not in openapi.yaml");
        let resp = op["responses"].get(status.to_string()).unwrap_or_else(|| {
            panic!("{method} {path}: status {status} is not declared in openapi.yaml")
        });
        let resp = self.resolve(resp);
        let media = content_type.split(';').next().unwrap_or("").trim();
        let Some(body) = body else { return };
        let content = resp["content"].get(media).unwrap_or_else(|| {
            panic!("{method} {path} {status}: content type {media} is not declared")
        });
        self.validate(
            &content["schema"],
            body,
            &format!("{method} {path} {status}"),
        );
    }

    /// Validates `value` against `schema` (refs into this document's components).
    pub fn validate(&self, schema: &Value, value: &Value, what: &str) {
        let mut root = schema.clone();
        if let Some(o) = root.as_object_mut() {
            o.insert("components".into(), self.doc["components"].clone());
        }
        let v =
            jsonschema::draft202012::new(&root).unwrap_or_else(|e| panic!("{what}: schema: {e}"));
        let errors: Vec<String> = v
            .iter_errors(value)
            .map(|e| format!("{} at {}", e, e.instance_path))
            .collect();
        assert!(
            errors.is_empty(),
            "{what}: response does not match openapi.yaml: {errors:?}\n{value}"
        );
    }

    pub fn schema(&self, name: &str) -> Value {
        serde_json::json!({"$ref": format!("#/components/schemas/{name}")})
    }
}

/// Sends a request and checks the response against the spec; returns (status, headers, json).
pub async fn call(
    spec: &Spec,
    req: reqwest::RequestBuilder,
    method: &str,
    path_template: &str,
) -> (u16, reqwest::header::HeaderMap, Option<Value>) {
    let r = req.send().await.expect("request");
    let status = r.status().as_u16();
    let headers = r.headers().clone();
    let ctype = headers
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    let text = r.text().await.expect("body");
    let json = if ctype.contains("json") {
        Some(
            serde_json::from_str::<Value>(&text)
                .unwrap_or_else(|e| panic!("{method} {path_template}: {e}: {text}")),
        )
    } else {
        None
    };
    if status >= 400 {
        assert_eq!(
            ctype, "application/problem+json",
            "{method} {path_template} {status}: {text}"
        );
        assert!(
            !text.contains("panicked") && !text.contains("src/"),
            "no internals in {text}"
        );
    }
    spec.check(method, path_template, status, &ctype, json.as_ref());
    (status, headers, json)
}

/// CRC-32 (IEEE), for hand-made PNG chunks.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xedb8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn png_chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    let mut chunk = kind.to_vec();
    chunk.extend(data);
    out.extend((data.len() as u32).to_be_bytes());
    out.extend(&chunk);
    out.extend(crc32(&chunk).to_be_bytes());
}

/// A small PNG whose IHDR claims `w`×`h` (8-bit grey): valid chunks, a few bytes of zlib
/// data, the shape of a decompression bomb.
pub fn png_header(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    png_chunk(&mut out, b"IHDR", &ihdr);
    png_chunk(
        &mut out,
        b"IDAT",
        &[0x78, 0x9c, 0x63, 0x00, 0x00, 0x00, 0x01, 0x00, 0x01],
    );
    png_chunk(&mut out, b"IEND", &[]);
    out
}

/// `linesplat serve` as a child process; killed when dropped, so a failing test leaves
/// nothing running.
pub struct ServeProcess {
    pub child: std::process::Child,
    /// Base URL, from the process's first line.
    pub base: String,
    /// Where its stderr (the log) goes.
    pub log: std::path::PathBuf,
}

impl Drop for ServeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts the real binary as `linesplat serve --addr 127.0.0.1:0 ARGS` (with `RUST_LOG=info`
/// and `env`, stderr into `log`) and waits for its first line, "linesplat: listening on URL".
/// Panics with the log when that line does not come.
pub fn spawn_serve<S: AsRef<std::ffi::OsStr>>(
    args: impl IntoIterator<Item = S>,
    env: &[(&str, String)],
    log: &std::path::Path,
) -> ServeProcess {
    use std::io::BufRead;
    let file = std::fs::File::create(log).expect("log file");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
        .args(["serve", "--addr", "127.0.0.1:0"])
        .args(args)
        .env("RUST_LOG", "info")
        .envs(env.iter().map(|(k, v)| (k, v)))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::from(file))
        .spawn()
        .expect("start linesplat serve");
    let out = child.stdout.take().expect("stdout");
    let mut proc = ServeProcess {
        child,
        base: String::new(),
        log: log.to_path_buf(),
    };
    let mut line = String::new();
    std::io::BufReader::new(out)
        .read_line(&mut line)
        .expect("first line");
    proc.base = line
        .trim()
        .strip_prefix("linesplat: listening on ")
        .unwrap_or_else(|| {
            let text = std::fs::read_to_string(log).unwrap_or_default();
            panic!("unexpected first line {line:?}; log:\n{text}")
        })
        .to_string();
    proc
}
