//! `linesplat eval` end to end on data the test makes: a GT folder in the benchmark's format
//! (strokes rendered by our renderer to PNG, GT JSON in the bench schema) and prediction
//! folders (a perfect copy, a copy shifted by 1 px, one with an item missing, broken files),
//! scored by the real binary. Also the error paths (empty or broken GT: exit code 2).

use kurbo::Point;
use linesplat::engine::export::{to_json, to_svg};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::stroke::{Drawing, Stroke};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const W: u32 = 96;
const H: u32 = 64;

fn cubic(a: (f64, f64), b: (f64, f64), c: (f64, f64), d: (f64, f64)) -> Vec<Point> {
    [a, b, c, d]
        .iter()
        .map(|&(x, y)| Point::new(x, y))
        .collect()
}

/// Three GT drawings of mostly horizontal strokes (so a 1 px vertical shift moves every
/// sample about 1 px from the truth).
fn drawings() -> Vec<(&'static str, Drawing)> {
    let mut out = Vec::new();
    let mut a = Drawing::new(W, H);
    a.push(Stroke::new(
        0,
        cubic((10.0, 15.0), (30.0, 15.0), (60.0, 15.0), (85.0, 15.0)),
        3.0,
    ));
    a.push(Stroke::new(
        0,
        cubic((12.0, 40.0), (35.0, 37.0), (60.0, 37.0), (84.0, 40.0)),
        4.0,
    ));
    out.push(("alpha", a));
    let mut b = Drawing::new(W, H);
    let mut pts = cubic((8.0, 30.0), (25.0, 28.0), (40.0, 28.0), (50.0, 30.0));
    pts.extend(cubic((50.0, 30.0), (60.0, 32.0), (75.0, 32.0), (88.0, 30.0))[1..].iter());
    b.push(Stroke::new(0, pts, 2.5));
    b.push(Stroke::new(
        0,
        cubic((20.0, 50.0), (40.0, 50.0), (60.0, 50.0), (80.0, 50.0)),
        2.0,
    ));
    out.push(("beta", b));
    let mut c = Drawing::new(W, H);
    c.push(Stroke::new(
        0,
        cubic((15.0, 20.0), (40.0, 22.0), (55.0, 22.0), (80.0, 20.0)),
        5.0,
    ));
    out.push(("gamma", c));
    out
}

/// The benchmark's GT JSON for a drawing (constant width, `width_poly` null).
fn gt_json(name: &str, d: &Drawing) -> String {
    let strokes: Vec<Value> = d
        .strokes
        .iter()
        .map(|s| {
            let beziers: Vec<Value> = s
                .segments()
                .map(|c| {
                    json!([
                        [c.p0.x, c.p0.y],
                        [c.p1.x, c.p1.y],
                        [c.p2.x, c.p2.y],
                        [c.p3.x, c.p3.y]
                    ])
                })
                .collect();
            json!({"beziers": beziers, "width": s.mean_full_width(), "width_poly": null})
        })
        .collect();
    json!({
        "name": name, "width": d.width, "height": d.height, "set": "synthetic",
        "source_kind": "procedural", "sources": [], "strokes": strokes,
        "stroke_count": d.strokes.len()
    })
    .to_string()
}

fn shifted(d: &Drawing, dy: f64) -> Drawing {
    let mut s = d.clone();
    for st in &mut s.strokes {
        for p in &mut st.points {
            p.y += dy;
        }
    }
    s
}

/// A fresh, empty folder under the test's target temp dir.
fn fresh_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("eval")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write(dir: &Path, file: &str, bytes: impl AsRef<[u8]>) {
    std::fs::write(dir.join(file), bytes).unwrap();
}

/// The GT folder: NAME.json (bench schema) and NAME.png (our renderer).
fn make_gt(tag: &str) -> PathBuf {
    let dir = fresh_dir(&format!("{tag}-gt"));
    let renderer = CpuRenderer::new();
    for (name, d) in drawings() {
        write(&dir, &format!("{name}.json"), gt_json(name, &d));
        let png = renderer.render(&d).unwrap().to_png().unwrap();
        write(&dir, &format!("{name}.png"), png);
    }
    dir
}

/// A prediction folder: `pick` maps each GT drawing to the prediction to write (or none);
/// `with_json` also writes our JSON v1 beside the SVG.
fn make_pred(
    tag: &str,
    with_json: bool,
    pick: impl Fn(&str, &Drawing) -> Option<Drawing>,
) -> PathBuf {
    let dir = fresh_dir(tag);
    for (name, d) in drawings() {
        if let Some(p) = pick(name, &d) {
            write(&dir, &format!("{name}.svg"), to_svg(&p));
            if with_json {
                write(&dir, &format!("{name}.json"), to_json(&p));
            }
        }
    }
    dir
}

fn run(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_linesplat"))
        .arg("eval")
        .args(args)
        .output()
        .expect("the binary runs")
}

/// Runs `eval --pred P --gt G --json OUT`.
fn run_json(pred: &Path, gt: &Path, out_json: &Path) -> Output {
    run(&[
        "--pred".as_ref(),
        pred.as_os_str(),
        "--gt".as_ref(),
        gt.as_os_str(),
        "--json".as_ref(),
        out_json.as_os_str(),
    ])
}

/// Runs `eval --pred P --gt G --json OUT` and returns the JSON it wrote (and stdout).
fn eval(pred: &Path, gt: &Path) -> (Value, String) {
    let out_json = pred.with_extension("score.json");
    let out = run_json(pred, gt, &out_json);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "eval failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        stdout
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
    (v, stdout)
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} missing or not a number in {v}"))
}

fn image<'a>(v: &'a Value, name: &str) -> &'a Value {
    v["images"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == name)
        .unwrap_or_else(|| panic!("no row for {name}"))
}

#[test]
fn perfect_shifted_and_missing_predictions() {
    let gt = make_gt("main");

    // Perfect copy (SVG + JSON): CD 0, no length difference, PSNR as our renderer vs resvg
    // (about 33 dB at 1x anti-aliasing).
    let perfect = make_pred("perfect", true, |_, d| Some(d.clone()));
    let (v, stdout) = eval(&perfect, &gt);
    assert_eq!(v["n_images"], 3);
    assert_eq!(v["n_missing"], 0);
    assert_eq!(v["kinds"]["centerline(json)"], 3);
    assert!(num(&v, "cd_px") < 1e-9, "{}", v["cd_px"]);
    assert!(num(&v, "len_diff_pct") < 1e-9);
    // Ink masks of our renderer (the GT PNG) and resvg differ by at most a pixel at edges.
    assert!(num(&v, "cd_raster") < 1.0, "{}", v["cd_raster"]);
    let psnr_perfect = num(&v, "psnr");
    assert!(psnr_perfect > 30.0, "perfect PSNR {psnr_perfect}");
    assert!(num(&v, "ssim") > 0.97, "{}", v["ssim"]);
    assert_eq!(num(&v, "n_strokes"), num(&v, "n_strokes_gt"));
    assert_eq!(num(&v, "n_strokes_gt"), 5.0 / 3.0);
    let beta = image(&v, "beta");
    assert_eq!(beta["n_strokes"], 2);
    assert_eq!(beta["size"], W);
    assert!(stdout.contains("beta") && stdout.contains("mean") && stdout.contains("none missing"));

    // Shifted by 1 px across the strokes: CD ≈ 1 px, PSNR well below the perfect copy.
    let shift = make_pred("shifted", true, |_, d| Some(shifted(d, 1.0)));
    let (v, _) = eval(&shift, &gt);
    let cd = num(&v, "cd_px");
    assert!((cd - 1.0).abs() < 0.05, "shifted CD {cd}");
    assert!((num(&v, "cd_px_norm") - cd / 96.0 * 1e3).abs() < 1e-9);
    assert!(num(&v, "len_diff_pct") < 1e-9);
    assert!(num(&v, "psnr") < psnr_perfect - 5.0, "{}", v["psnr"]);
    let cd_raster = num(&v, "cd_raster");
    // Only the edge rows of each stroke move off the other's ink: about 3 (were every ink
    // pixel 1 px off, it would be 1 / 96 × 1e3 = 10.4).
    assert!(cd_raster > 2.0 && cd_raster < 10.4, "raster CD {cd_raster}");

    // SVG only, one missing: geometry from the stroked paths (printed to 4 decimals).
    let partial = make_pred("partial", false, |name, d| {
        (name != "beta").then(|| d.clone())
    });
    let (v, stdout) = eval(&partial, &gt);
    assert_eq!(v["n_images"], 3);
    assert_eq!(v["n_missing"], 1);
    assert_eq!(v["missing"], json!(["beta"]));
    assert_eq!(v["kinds"]["missing"], 1);
    assert_eq!(v["kinds"]["centerline"], 2);
    assert_eq!(v["cd_px_n"], 2);
    assert!(num(&v, "cd_px") < 1e-3, "{}", v["cd_px"]);
    assert_eq!(image(&v, "beta")["kind"], "missing");
    assert!(image(&v, "beta").get("psnr").is_none());
    assert!(stdout.contains("1 missing: beta"), "{stdout}");
}

#[test]
fn broken_predictions_are_reported_not_fatal() {
    let gt = make_gt("broken");
    let dir = make_pred("broken-pred", false, |_, d| Some(d.clone()));
    write(&dir, "alpha.svg", "<svg this is not xml");
    write(&dir, "beta.json", "{\"width\": 3}");
    write(&dir, "gamma.svg", "");
    let (v, _) = eval(&dir, &gt);
    let alpha = image(&v, "alpha");
    assert!(alpha["render_error"]
        .as_str()
        .is_some_and(|s| !s.is_empty()));
    assert_eq!(alpha["kind"], "unparseable");
    // A prediction JSON we cannot read: reported, and the SVG's strokes are used instead.
    let beta = image(&v, "beta");
    assert!(beta["json_error"].as_str().is_some(), "{beta}");
    assert_eq!(beta["kind"], "centerline");
    assert!(num(beta, "cd_px") < 1e-3);
    assert_eq!(image(&v, "gamma")["kind"], "missing");
    assert_eq!(v["missing"], json!(["gamma"]));
}

#[test]
fn bad_gt_folders_exit_with_code_2_naming_the_file() {
    let pred = make_pred("any-pred", false, |_, d| Some(d.clone()));
    let args = |gt: &Path| {
        run(&[
            "--pred".as_ref(),
            pred.as_os_str(),
            "--gt".as_ref(),
            gt.as_os_str(),
        ])
    };

    let empty = fresh_dir("empty-gt");
    let out = args(&empty);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("empty-gt") && err.contains("no GT items"),
        "{err}"
    );

    let broken = make_gt("broken-gt");
    write(&broken, "beta.json", "{\"width\": 96, \"height\": 64, \"strokes\": [{\"beziers\": [[[0,0],[1,1]]], \"width\": 2}]}");
    let out = args(&broken);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("beta.json") && err.contains("strokes[0].beziers[0]"),
        "{err}"
    );

    let no_png = make_gt("no-png-gt");
    std::fs::remove_file(no_png.join("gamma.png")).unwrap();
    let out = args(&no_png);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("gamma.png"));

    let wrong_size = make_gt("size-gt");
    let png = CpuRenderer::new()
        .render(&Drawing::new(10, 10))
        .unwrap()
        .to_png()
        .unwrap();
    write(&wrong_size, "alpha.png", png);
    let out = args(&wrong_size);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("10x10"));

    let out = run(&[
        "--pred".as_ref(),
        "/nonexistent/pred".as_ref(),
        "--gt".as_ref(),
        empty.as_os_str(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    // A --json in a folder that does not exist is refused before the scoring.
    let gt = make_gt("good-gt");
    let nowhere = pred.join("no-such-folder").join("score.json");
    let out = run_json(&pred, &gt, &nowhere);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("score.json: cannot be written"), "{err}");
}
