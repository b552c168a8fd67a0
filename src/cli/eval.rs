//! `linesplat eval --pred DIR --gt DIR [--json OUT.json]`: scores a folder of predictions against
//! ground truth in the benchmark's format, with the benchmark's definitions (`score.py`).
//!
//! Owns the file handling around `linesplat::engine::metrics`: for each GT item `NAME.json` in the
//! GT folder (with `NAME.png`, the input, and optionally `NAME.ref.png`, the untextured
//! reference), the prediction is `PRED/NAME.svg` and optionally `PRED/NAME.json` (our JSON v1 or
//! the benchmark's stroke JSON). The SVG is rasterized for `psnr`, `ssim` (against the input),
//! `psnr_ref`, `ssim_ref` (against the reference) and `cd_raster` (against the reference, else
//! the input); the JSON's strokes, when it has any, else the SVG's stroked paths, give `cd_px`,
//! `cd_px_norm`, `len_diff_pct`, `n_strokes`. `PRED/timing.json` (written by the benchmark's
//! `run.py`) adds `time_s` and `ms_per_gt_stroke`. Per image a table line; then the means over
//! the images where each metric is defined (score.json's keys); `--json` writes those means
//! plus `missing` (names) and `images` (the per-image rows, score.csv's keys).
//!
//! Errors: a missing or empty `NAME.svg` is a *missing* prediction (counted and named); a
//! prediction that cannot be rendered, parsed or read is reported in its row (`render_error`,
//! `parse_error`, `json_error`) as score.py does. A GT folder without items, or a GT file that
//! cannot be read or parsed, or a GT canvas beyond the input limits, ends the command with a
//! message naming the file and exit code 2.
//!
//! Limits: the GT item's name is its JSON's `name` field when it is a string (as score.py),
//! else the file stem. A prediction JSON is read with the crate's reader, which needs each
//! stroke's `width` and joined segments; one it rejects is a `json_error`, and the SVG is
//! used instead (score.py would take its `beziers` as they are). Items are scored in parallel.

use super::output::{check_output, input_error, Failure};
use linesplat::engine::export::from_json;
use linesplat::engine::export::json::drawing_from_value;
use linesplat::engine::input::InputLimits;
use linesplat::engine::metrics::{self, raster, svg};
use linesplat::engine::render::GrayImage;
use rayon::prelude::*;
use serde::ser::{Serialize, SerializeMap, Serializer};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The flags of `linesplat eval`.
#[derive(clap::Args)]
pub struct EvalCmd {
    /// Folder of predictions.
    #[arg(long)]
    pred: PathBuf,
    /// Folder of ground-truth items.
    #[arg(long)]
    gt: PathBuf,
    /// Also write the means and per-image rows as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Runs `linesplat eval`.
pub fn run(cmd: &EvalCmd) -> Result<(), Failure> {
    eval(EvalArgs {
        pred: &cmd.pred,
        gt: &cmd.gt,
        json: cmd.json.as_deref(),
    })
}

/// What `eval` was asked to do.
struct EvalArgs<'a> {
    pred: &'a Path,
    gt: &'a Path,
    json: Option<&'a Path>,
}

/// The metrics averaged in the summary, in score.py's order.
const METRICS: [&str; 13] = [
    "cd_px",
    "cd_px_norm",
    "cd_raster",
    "len_diff_pct",
    "n_strokes",
    "n_strokes_gt",
    "n_paths",
    "psnr",
    "ssim",
    "psnr_ref",
    "ssim_ref",
    "time_s",
    "ms_per_gt_stroke",
];

/// A JSON object that keeps its keys in insertion order.
#[derive(Default)]
struct Ordered(Vec<(String, Value)>);

impl Ordered {
    fn put(&mut self, key: &str, v: impl Into<Value>) {
        self.0.push((key.to_string(), v.into()));
    }
}

impl Serialize for Ordered {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// One GT item's scores (score.py's row). `None`: undefined or not computed.
#[derive(Default)]
struct Row {
    name: String,
    size: u32,
    set: String,
    source_kind: String,
    n_strokes_gt: usize,
    len_gt: Option<Value>,
    time_s: Option<f64>,
    rc: Option<Value>,
    has_timing: bool,
    ms_per_gt_stroke: Option<f64>,
    psnr: Option<f64>,
    ssim: Option<f64>,
    psnr_ref: Option<f64>,
    ssim_ref: Option<f64>,
    cd_raster: Option<f64>,
    render_error: Option<String>,
    kind: String,
    n_paths: Option<usize>,
    parse_error: Option<String>,
    json_error: Option<String>,
    n_strokes: Option<usize>,
    len_pred: Option<f64>,
    len_diff_pct: Option<f64>,
    cd_px: Option<f64>,
    cd_px_norm: Option<f64>,
}

impl Row {
    fn metric(&self, m: &str) -> Option<f64> {
        let v = match m {
            "cd_px" => self.cd_px,
            "cd_px_norm" => self.cd_px_norm,
            "cd_raster" => self.cd_raster,
            "len_diff_pct" => self.len_diff_pct,
            "n_strokes" => self.n_strokes.map(|n| n as f64),
            "n_strokes_gt" => Some(self.n_strokes_gt as f64),
            "n_paths" => self.n_paths.map(|n| n as f64),
            "psnr" => self.psnr,
            "ssim" => self.ssim,
            "psnr_ref" => self.psnr_ref,
            "ssim_ref" => self.ssim_ref,
            "time_s" => self.time_s,
            "ms_per_gt_stroke" => self.ms_per_gt_stroke,
            _ => None,
        };
        v.filter(|x| x.is_finite())
    }

    /// The row as score.py writes it (its keys, in its order; undefined values left out).
    fn to_json(&self) -> Ordered {
        let mut o = Ordered::default();
        let num = |o: &mut Ordered, k: &str, v: Option<f64>| {
            if let Some(x) = v.filter(|x| x.is_finite()) {
                o.put(k, x);
            }
        };
        o.put("name", self.name.as_str());
        o.put("size", self.size);
        o.put("set", self.set.as_str());
        o.put("source_kind", self.source_kind.as_str());
        o.put("n_strokes_gt", self.n_strokes_gt);
        o.put("len_gt", self.len_gt.clone().unwrap_or(Value::Null));
        if self.has_timing {
            o.put("time_s", self.time_s.map_or(Value::Null, Value::from));
            o.put("rc", self.rc.clone().unwrap_or(Value::Null));
            num(&mut o, "ms_per_gt_stroke", self.ms_per_gt_stroke);
        }
        num(&mut o, "psnr", self.psnr);
        num(&mut o, "ssim", self.ssim);
        num(&mut o, "psnr_ref", self.psnr_ref);
        num(&mut o, "ssim_ref", self.ssim_ref);
        num(&mut o, "cd_raster", self.cd_raster);
        if let Some(e) = &self.render_error {
            o.put("render_error", e.as_str());
        }
        o.put("kind", self.kind.as_str());
        if let Some(n) = self.n_paths {
            o.put("n_paths", n);
        }
        if let Some(e) = &self.parse_error {
            o.put("parse_error", e.as_str());
        }
        if let Some(e) = &self.json_error {
            o.put("json_error", e.as_str());
        }
        if let Some(n) = self.n_strokes {
            o.put("n_strokes", n);
        }
        num(&mut o, "len_pred", self.len_pred);
        num(&mut o, "len_diff_pct", self.len_diff_pct);
        num(&mut o, "cd_px", self.cd_px);
        num(&mut o, "cd_px_norm", self.cd_px_norm);
        o
    }
}

/// A GT item, loaded (any failure here is the GT folder's fault: exit code 2).
struct GtItem {
    name: String,
    width: u32,
    height: u32,
    set: String,
    source_kind: String,
    len_gt: Option<Value>,
    strokes: Vec<Vec<kurbo::CubicBez>>,
    input: GrayImage,
    reference: Option<GrayImage>,
}

fn read(path: &Path) -> Result<Vec<u8>, Failure> {
    std::fs::read(path).map_err(|e| input_error(path, e))
}

fn load_png(path: &Path, w: u32, h: u32) -> Result<GrayImage, Failure> {
    let img = raster::load_gray(&read(path)?).map_err(|e| input_error(path, e))?;
    if (img.width, img.height) != (w, h) {
        return Err(input_error(
            path,
            format!(
                "the image is {}x{} but its GT JSON says {w}x{h}",
                img.width, img.height
            ),
        ));
    }
    Ok(img)
}

fn load_gt(json_path: &Path) -> Result<GtItem, Failure> {
    let bytes = read(json_path)?;
    let text = std::str::from_utf8(&bytes).map_err(|e| input_error(json_path, e))?;
    let v: Value = serde_json::from_str(text).map_err(|e| input_error(json_path, e))?;
    let d = drawing_from_value(&v).map_err(|e| input_error(json_path, e))?;
    let limits = InputLimits::default();
    if !limits.allows(d.width, d.height) {
        return Err(input_error(
            json_path,
            format!(
                "canvas {}x{} is beyond the limits ({} pixels, {} px a side)",
                d.width, d.height, limits.max_pixels, limits.max_side
            ),
        ));
    }
    let stem = json_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = v
        .get("name")
        .and_then(Value::as_str)
        .map_or(stem, str::to_string);
    let dir = json_path.parent().unwrap_or(Path::new("."));
    let input = load_png(&dir.join(format!("{name}.png")), d.width, d.height)?;
    let ref_path = dir.join(format!("{name}.ref.png"));
    let reference = if ref_path.exists() {
        Some(load_png(&ref_path, d.width, d.height)?)
    } else {
        None
    };
    let text_field = |k: &str| {
        v.get(k)
            .and_then(Value::as_str)
            .unwrap_or_default()
            .to_string()
    };
    Ok(GtItem {
        set: text_field("set"),
        source_kind: text_field("source_kind"),
        len_gt: v.get("total_length").cloned(),
        strokes: metrics::centerlines(&d),
        width: d.width,
        height: d.height,
        name,
        input,
        reference,
    })
}

/// Timing per name from `PRED/timing.json`: (time_s, rc).
type Timing = BTreeMap<String, (Option<f64>, Option<Value>)>;

fn load_timing(pred: &Path) -> Timing {
    let path = pred.join("timing.json");
    let Ok(bytes) = std::fs::read(&path) else {
        return Timing::new();
    };
    let parsed: Result<Value, _> = serde_json::from_slice(&bytes);
    match parsed {
        Ok(Value::Object(m)) => m
            .into_iter()
            .map(|(k, t)| {
                (
                    k,
                    (
                        t.get("time_s").and_then(Value::as_f64),
                        t.get("rc").cloned(),
                    ),
                )
            })
            .collect(),
        _ => {
            eprintln!(
                "linesplat: {}: not a timing object; times are left out",
                path.display()
            );
            Timing::new()
        }
    }
}

fn short(e: impl std::fmt::Display) -> String {
    let s = e.to_string();
    match s.char_indices().nth(200) {
        Some((i, _)) => s[..i].to_string(),
        None => s,
    }
}

fn score_item(gt: &GtItem, pred_dir: &Path, timing: &Timing) -> Row {
    let (w, h) = (gt.width, gt.height);
    let mut row = Row {
        name: gt.name.clone(),
        size: w,
        set: gt.set.clone(),
        source_kind: gt.source_kind.clone(),
        n_strokes_gt: gt.strokes.len(),
        len_gt: gt.len_gt.clone(),
        ..Row::default()
    };
    if let Some((t, rc)) = timing.get(&gt.name) {
        row.has_timing = true;
        row.time_s = *t;
        row.rc = rc.clone();
        if !gt.strokes.is_empty() {
            row.ms_per_gt_stroke = t.map(|t| t * 1e3 / gt.strokes.len() as f64);
        }
    }
    let svg_path = pred_dir.join(format!("{}.svg", gt.name));
    let json_path = pred_dir.join(format!("{}.json", gt.name));
    let svg_bytes = match std::fs::read(&svg_path) {
        Ok(b) if !b.is_empty() => b,
        Ok(_) => {
            row.kind = "missing".into();
            return row;
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            row.kind = "missing".into();
            return row;
        }
        Err(e) => {
            row.render_error = Some(short(&e));
            row.parse_error = Some(short(&e));
            row.kind = "unparseable".into();
            return row;
        }
    };

    // Raster metrics.
    match svg::rasterize_svg(&svg_bytes, w, h) {
        Ok(pr) => {
            let reference = gt.reference.as_ref().unwrap_or(&gt.input);
            let r = (|| -> Result<(), metrics::MetricsError> {
                row.psnr = Some(raster::psnr(&pr, &gt.input)?);
                row.ssim = Some(raster::ssim(&pr, &gt.input)?);
                if let Some(rf) = &gt.reference {
                    row.psnr_ref = Some(raster::psnr(&pr, rf)?);
                    row.ssim_ref = Some(raster::ssim(&pr, rf)?);
                }
                row.cd_raster = raster::chamfer_raster(&pr, reference)?;
                Ok(())
            })();
            if let Err(e) = r {
                row.render_error = Some(short(e));
            }
        }
        Err(e) => row.render_error = Some(short(e)),
    }

    // Centerline metrics.
    let mut strokes = match svg::svg_geometry(&svg_bytes, w, h) {
        Ok(g) => {
            row.kind = g.kind.as_str().into();
            row.n_paths = Some(g.n_paths());
            g.strokes
        }
        Err(e) => {
            row.kind = "unparseable".into();
            row.n_paths = Some(0);
            row.parse_error = Some(short(e));
            Vec::new()
        }
    };
    if json_path.exists() {
        let loaded = std::fs::read(&json_path)
            .map_err(short)
            .and_then(|b| String::from_utf8(b).map_err(short))
            .and_then(|t| from_json(&t).map_err(short));
        match loaded {
            Ok(d) if !d.strokes.is_empty() => {
                strokes = metrics::centerlines(&d);
                row.kind = "centerline(json)".into();
            }
            Ok(_) => {}
            Err(e) => row.json_error = Some(e),
        }
    }
    if !strokes.is_empty() {
        let s = metrics::centerline_score(&strokes, &gt.strokes);
        row.n_strokes = Some(s.n_strokes);
        row.len_pred = Some(s.len_pred);
        row.len_diff_pct = s.len_diff_pct;
        row.cd_px = s.cd_px;
        row.cd_px_norm = s.cd_px.map(|c| c / f64::from(w.max(h)) * 1e3);
    }
    row
}

/// score.py's `summarize`, plus the names of the missing predictions.
fn summarize(rows: &[Row]) -> Ordered {
    let mut o = Ordered::default();
    o.put("n_images", rows.len());
    let missing: Vec<&str> = rows
        .iter()
        .filter(|r| r.kind == "missing")
        .map(|r| r.name.as_str())
        .collect();
    o.put("n_missing", missing.len());
    let mut kinds: Vec<(String, usize)> = Vec::new();
    for r in rows {
        match kinds.iter_mut().find(|(k, _)| *k == r.kind) {
            Some((_, n)) => *n += 1,
            None => kinds.push((r.kind.clone(), 1)),
        }
    }
    let kinds_obj: serde_json::Map<String, Value> =
        kinds.into_iter().map(|(k, n)| (k, n.into())).collect();
    o.put("kinds", Value::Object(kinds_obj));
    for m in METRICS {
        let vals: Vec<f64> = rows.iter().filter_map(|r| r.metric(m)).collect();
        if !vals.is_empty() {
            o.put(m, vals.iter().sum::<f64>() / vals.len() as f64);
            o.put(&format!("{m}_n"), vals.len());
        }
    }
    let mut by_size: BTreeMap<u32, Vec<f64>> = BTreeMap::new();
    for r in rows {
        if let Some(t) = r.time_s {
            by_size.entry(r.size).or_default().push(t);
        }
    }
    let times: serde_json::Map<String, Value> = by_size
        .into_iter()
        .map(|(k, v)| (k.to_string(), json!(v.iter().sum::<f64>() / v.len() as f64)))
        .collect();
    o.put("time_s_by_size", Value::Object(times));
    o.put("missing", json!(missing));
    o
}

fn cell(v: Option<f64>, prec: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or_else(|| "-".to_string(), |x| format!("{x:.prec$}"))
}

fn print_table(rows: &[Row], summary: &Ordered) {
    let name_w = rows.iter().map(|r| r.name.len()).max().unwrap_or(4).max(4);
    println!(
        "{:<name_w$}  {:<16}  {:>7}  {:>9}  {:>8}  {:>9}  {:>7}  {:>6}  {:>8}  {:>8}",
        "name",
        "kind",
        "cd_px",
        "cd_raster",
        "len_diff",
        "strokes",
        "psnr",
        "ssim",
        "psnr_ref",
        "ssim_ref"
    );
    for r in rows {
        let strokes = format!(
            "{}/{}",
            r.n_strokes.map_or("-".to_string(), |n| n.to_string()),
            r.n_strokes_gt
        );
        println!(
            "{:<name_w$}  {:<16}  {:>7}  {:>9}  {:>8}  {:>9}  {:>7}  {:>6}  {:>8}  {:>8}",
            r.name,
            r.kind,
            cell(r.cd_px, 3),
            cell(r.cd_raster, 3),
            cell(r.len_diff_pct, 1),
            strokes,
            cell(r.psnr, 2),
            cell(r.ssim, 4),
            cell(r.psnr_ref, 2),
            cell(r.ssim_ref, 4),
        );
        for (what, e) in [
            ("render", &r.render_error),
            ("parse", &r.parse_error),
            ("json", &r.json_error),
        ] {
            if let Some(e) = e {
                println!("{:<name_w$}  {what} error: {e}", "");
            }
        }
    }
    let get = |k: &str| {
        summary
            .0
            .iter()
            .find(|(key, _)| key == k)
            .and_then(|(_, v)| v.as_f64())
    };
    let strokes = format!(
        "{}/{}",
        cell(get("n_strokes"), 1),
        cell(get("n_strokes_gt"), 1)
    );
    println!(
        "{:<name_w$}  {:<16}  {:>7}  {:>9}  {:>8}  {:>9}  {:>7}  {:>6}  {:>8}  {:>8}",
        "mean",
        "",
        cell(get("cd_px"), 3),
        cell(get("cd_raster"), 3),
        cell(get("len_diff_pct"), 1),
        strokes,
        cell(get("psnr"), 2),
        cell(get("ssim"), 4),
        cell(get("psnr_ref"), 2),
        cell(get("ssim_ref"), 4),
    );
    let missing: Vec<&str> = rows
        .iter()
        .filter(|r| r.kind == "missing")
        .map(|r| r.name.as_str())
        .collect();
    if missing.is_empty() {
        println!("{} images, none missing", rows.len());
    } else {
        println!(
            "{} images, {} missing: {}",
            rows.len(),
            missing.len(),
            missing.join(", ")
        );
    }
}

/// The GT items of a folder: `*.json` (not hidden), sorted by name.
fn gt_items(dir: &Path) -> Result<Vec<PathBuf>, Failure> {
    let entries = std::fs::read_dir(dir).map_err(|e| input_error(dir, e))?;
    let mut out = Vec::new();
    for e in entries {
        let e = e.map_err(|e| input_error(dir, e))?;
        let name = e.file_name();
        let n = name.to_string_lossy();
        if n.ends_with(".json") && !n.starts_with('.') {
            out.push(e.path());
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(input_error(dir, "no GT items (*.json) in this folder"));
    }
    Ok(out)
}

/// Scores the predictions, prints the table and writes the JSON.
fn eval(a: EvalArgs) -> Result<(), Failure> {
    if let Some(out) = a.json {
        check_output(out)?;
    }
    if !a.pred.is_dir() {
        return Err(input_error(a.pred, "not a folder of predictions"));
    }
    let items = gt_items(a.gt)?;
    let timing = load_timing(a.pred);
    let results: Vec<Result<Row, Failure>> = items
        .par_iter()
        .map(|p| load_gt(p).map(|gt| score_item(&gt, a.pred, &timing)))
        .collect();
    let mut rows = Vec::with_capacity(results.len());
    for r in results {
        rows.push(r?);
    }
    let summary = summarize(&rows);
    print_table(&rows, &summary);
    if let Some(out) = a.json {
        let mut doc = summary;
        doc.put(
            "images",
            Value::Array(
                rows.iter()
                    .map(|r| serde_json::to_value(r.to_json()).unwrap_or(Value::Null))
                    .collect(),
            ),
        );
        let text = serde_json::to_string_pretty(&doc).map_err(|e| Failure {
            code: 1,
            message: format!("encoding JSON: {e}"),
        })?;
        std::fs::write(out, text + "\n").map_err(|e| Failure {
            code: 1,
            message: format!("{}: {e}", out.display()),
        })?;
    }
    Ok(())
}
