//! Our SVGs in viewers that no one here wrote: Inkscape (`inkscape --export-type=png`, and an
//! edit through `--actions` that imports back) and Chromium (`--headless --screenshot`), each
//! drawing compared with resvg's. Clean strokes must agree to [`CLEAN_DB`], textured ones (their
//! luminance masks) to [`TEXTURED_DB`].
//!
//! Needs `inkscape` and `chromium` on `PATH` (Debian's packages); without them each test says
//! it is skipped, except under `CI=true` or `LINESPLAT_TEST_VIEWERS=required` (`.ci/run` sets
//! it), where it fails.

use super::{assert_bit_identical, render};
use kurbo::Point;
use linesplat::engine::export::{from_svg, to_svg};
use linesplat::engine::stroke::{Drawing, Stroke, Texture};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Least PSNR between a viewer's drawing of a clean SVG and resvg's.
const CLEAN_DB: f64 = 38.0;
/// Least PSNR between a viewer's drawing of a textured SVG (masks) and resvg's.
const TEXTURED_DB: f64 = 30.0;

fn required() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
        || std::env::var("LINESPLAT_TEST_VIEWERS").is_ok_and(|v| v == "required")
}

/// The program if it runs here; `None` (and a line saying the test is skipped) otherwise.
fn program(name: &str, candidates: &[&str]) -> Option<String> {
    let found = candidates.iter().find(|p| {
        Command::new(p)
            .arg("--version")
            .env("HOME", std::env::temp_dir())
            .output()
            .is_ok_and(|o| o.status.success())
    });
    match found {
        Some(p) => Some(p.to_string()),
        None => {
            assert!(!required(), "{name} is needed here but does not run");
            eprintln!("skipped: {name} is not installed");
            None
        }
    }
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("linesplat-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Constant- and variable-width solid strokes, one closed, on a canvas mostly paper, as line
/// art is (PSNR falls with the share of edge pixels, where anti-aliasing differs).
fn clean_drawing() -> Drawing {
    let mut d = Drawing::new(256, 192);
    let pts = |o: f64| {
        vec![
            Point::new(15.0, 30.0 + o),
            Point::new(55.0, 5.0 + o),
            Point::new(100.0, 60.0 + o),
            Point::new(145.0, 25.0 + o),
        ]
    };
    d.push(Stroke::new(1, pts(0.0), 4.0));
    let mut taper = Stroke::new(2, pts(40.0), 5.0);
    taper.width = vec![0.5, 9.0, -8.0];
    d.push(taper);
    let mut ring = Stroke::new(
        3,
        vec![
            Point::new(120.0, 100.0),
            Point::new(140.0, 100.0),
            Point::new(140.0, 80.0),
            Point::new(120.0, 80.0),
            Point::new(100.0, 80.0),
            Point::new(100.0, 100.0),
            Point::new(120.0, 100.0),
        ],
        3.0,
    );
    ring.closed = true;
    d.push(ring);
    d
}

/// Wide strokes with a coarse, high-contrast brush texture, constant and variable width.
fn textured_drawing() -> Drawing {
    let mut d = clean_drawing();
    d.ink = 0.1;
    d.paper = 0.95;
    for (k, s) in d.strokes.iter_mut().enumerate() {
        s.width = s.width.iter().map(|c| c * 2.0).collect();
        s.texture = Texture {
            rows: 3,
            cols: 8,
            logits: (0..24)
                .map(|i| [4.0, -1.5, 1.0, -3.0, 2.5][(i + k) % 5])
                .collect(),
            k: 1.5,
            d: 0.2,
        };
    }
    d
}

/// Largest difference of one pixel between a viewer and resvg (of 1): edges anti-aliased
/// another way differ by up to about a quarter; a missing or misplaced stroke by far more.
const MAX_PIXEL_DIFF: f64 = 0.35;

/// PSNR in dB between two images' red channels (RGBA and RGB or RGBA, same size), checking
/// that no pixel differs by more than [`MAX_PIXEL_DIFF`]. Writes resvg's drawing beside `png`
/// (NAME.resvg.png), to look at when a check fails.
fn psnr(resvg_rgba: &[u8], png: &Path, w: u32, h: u32) -> f64 {
    let _ = image::save_buffer(
        png.with_extension("resvg.png"),
        resvg_rgba,
        w,
        h,
        image::ColorType::Rgba8,
    );
    let img = image::open(png)
        .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
        .to_rgba8();
    assert_eq!(img.dimensions(), (w, h), "{}", png.display());
    let diffs: Vec<f64> = resvg_rgba
        .chunks(4)
        .zip(img.pixels())
        .map(|(a, b)| (f64::from(a[0]) - f64::from(b[0])).abs() / 255.0)
        .collect();
    let worst = diffs.iter().cloned().fold(0.0, f64::max);
    assert!(
        worst <= MAX_PIXEL_DIFF,
        "{}: a pixel differs by {worst:.3}",
        png.display()
    );
    let mse = diffs.iter().map(|v| v * v).sum::<f64>() / f64::from(w * h);
    10.0 * (1.0 / mse.max(1e-12)).log10()
}

/// Inkscape's drawing of `svg` as a PNG in `dir`.
fn inkscape_png(inkscape: &str, dir: &Path, name: &str, svg: &str) -> PathBuf {
    let src = dir.join(format!("{name}.svg"));
    let out = dir.join(format!("{name}.inkscape.png"));
    std::fs::write(&src, svg).unwrap();
    let o = Command::new(inkscape)
        .arg(&src)
        .args(["--export-type=png", "--export-background-opacity=1"])
        .arg(format!("--export-filename={}", out.display()))
        .env("HOME", dir)
        .output()
        .expect("run inkscape");
    assert!(
        o.status.success() && out.exists(),
        "inkscape: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// Chromium's drawing of `svg` (the file opened as a document) as a PNG in `dir`.
fn chromium_png(chromium: &str, dir: &Path, name: &str, svg: &str, w: u32, h: u32) -> PathBuf {
    chromium_png_at(chromium, dir, name, svg, w, h, None)
}

/// [`chromium_png`] of an animated `svg` at `seconds` of its document time. The SVG is
/// inlined in an HTML page whose script pauses its animations and seeks them
/// (`pauseAnimations`, `setCurrentTime`): Chromium's SMIL engine draws the frame, at a time
/// that does not depend on how fast a loaded machine gets to the screenshot.
fn chromium_png_at(
    chromium: &str,
    dir: &Path,
    name: &str,
    svg: &str,
    w: u32,
    h: u32,
    seconds: Option<f64>,
) -> PathBuf {
    let out = dir.join(format!("{name}.chromium.png"));
    let src = match seconds {
        None => {
            let src = dir.join(format!("{name}.svg"));
            std::fs::write(&src, svg).unwrap();
            src
        }
        Some(t) => {
            let src = dir.join(format!("{name}.html"));
            let page = format!(
                "<!doctype html><html><head><style>body{{margin:0;background:#fff}}svg{{display:block}}</style></head><body>{svg}<script>const s=document.querySelector('svg');s.pauseAnimations();s.setCurrentTime({t});</script></body></html>"
            );
            std::fs::write(&src, page).unwrap();
            src
        }
    };
    let o = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--force-device-scale-factor=1",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
        ])
        .arg(format!("--user-data-dir={}", dir.join("profile").display()))
        // Headless windows have a least size, and the document is drawn at its own size at
        // the top left: a larger window, cropped below.
        .arg(format!("--window-size={},{}", w.max(800), h.max(600)))
        .arg(format!("--screenshot={}", out.display()))
        .args(seconds.map(|_| "--virtual-time-budget=1000"))
        .arg(format!("file://{}", src.display()))
        .env("HOME", dir)
        .output()
        .expect("run chromium");
    assert!(
        o.status.success() && out.exists(),
        "chromium: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let shot = image::open(&out).expect("chromium's screenshot").to_rgba8();
    image::imageops::crop_imm(&shot, 0, 0, w, h)
        .to_image()
        .save(&out)
        .unwrap();
    out
}

/// `viewer`'s drawings (by `draw(dir, name, svg, w, h)`) of the clean and the textured
/// drawing, each held to resvg's.
fn agrees_with_resvg(viewer: &str, draw: impl Fn(&Path, &str, &str, u32, u32) -> PathBuf) {
    let dir = temp_dir(&format!("{viewer}-png"));
    for (name, d, least) in [
        ("clean", clean_drawing(), CLEAN_DB),
        ("textured", textured_drawing(), TEXTURED_DB),
    ] {
        let svg = to_svg(&d);
        let png = draw(&dir, name, &svg, d.width, d.height);
        let db = psnr(&render(&svg), &png, d.width, d.height);
        eprintln!("{viewer} vs resvg, {name}: {db:.2} dB");
        assert!(db >= least, "{viewer}, {name}: {db:.2} dB < {least}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn inkscape_draws_our_clean_and_textured_svgs_as_resvg_does() {
    if let Some(inkscape) = program("inkscape", &["inkscape"]) {
        agrees_with_resvg("inkscape", |dir, name, svg, _, _| {
            inkscape_png(&inkscape, dir, name, svg)
        });
    }
}

#[test]
fn chromium_draws_our_clean_and_textured_svgs_as_resvg_does() {
    if let Some(chromium) = program("chromium", &["chromium", "chromium-browser"]) {
        agrees_with_resvg("chromium", |dir, name, svg, w, h| {
            chromium_png(&chromium, dir, name, svg, w, h)
        });
    }
}

/// A clip of three frames, one a second, whose one stroke jumps 40 px a frame.
fn jumping_clip() -> linesplat::engine::clip::Clip {
    use linesplat::engine::clip::{Clip, ClipFrame, Track};
    let mut d = Drawing::new(160, 120);
    let pts = vec![
        Point::new(20.0, 30.0),
        Point::new(40.0, 10.0),
        Point::new(60.0, 50.0),
        Point::new(80.0, 30.0),
    ];
    let id = d.push(Stroke::new(0, pts, 6.0));
    let frames = (0..3)
        .map(|f| ClipFrame {
            name: format!("f{f}"),
            time: f as f64,
        })
        .collect();
    Clip {
        drawing: d,
        frames,
        fps: Some(1.0),
        tracks: vec![Track {
            id,
            displacement: (0..3)
                .map(|f| vec![kurbo::Vec2::new(0.0, 40.0 * f as f64); 4])
                .collect(),
            visibility: vec![vec![1.0]; 3],
        }],
    }
}

#[test]
fn chromium_plays_the_animated_svg_of_a_clip() {
    use linesplat::engine::clip::svg::to_animated_svg;
    let Some(chromium) = program("chromium", &["chromium", "chromium-browser"]) else {
        return;
    };
    let dir = temp_dir("chromium-clip");
    let c = jumping_clip();
    let (w, h) = (c.drawing.width, c.drawing.height);
    let svg = to_animated_svg(&c);
    // Frame f alone, drawn by resvg (which shows the static attributes: frame 0 of a clip).
    let still = |f: usize| {
        let mut one = c.clone();
        one.frames = vec![c.frames[f].clone()];
        for t in &mut one.tracks {
            t.displacement = vec![t.displacement[f].clone()];
            t.visibility = vec![t.visibility[f].clone()];
        }
        render(&to_animated_svg(&one))
    };
    // Early in the first second, in the second and in the third.
    for (t, f) in [(0.1, 0), (1.5, 1), (2.3, 2)] {
        let png = chromium_png_at(&chromium, &dir, &format!("t{t}"), &svg, w, h, Some(t));
        let db = psnr(&still(f), &png, w, h);
        eprintln!("chromium at {t} s vs frame {f}: {db:.2} dB");
        assert!(
            db >= CLEAN_DB,
            "at {t} s Chromium shows frame {f}: {db:.2} dB"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stroke_moved_in_inkscape_imports_moved_and_the_others_unchanged() {
    let Some(inkscape) = program("inkscape", &["inkscape"]) else {
        return;
    };
    let dir = temp_dir("inkscape-move");
    let d = textured_drawing();
    let src = dir.join("in.svg");
    let out = dir.join("out.svg");
    std::fs::write(&src, to_svg(&d)).unwrap();
    let o = Command::new(&inkscape)
        .arg(&src)
        .arg(format!(
            "--actions=select-by-id:stroke-1;transform-translate:20,0;export-filename:{};export-plain-svg;export-do",
            out.display()
        ))
        .env("HOME", &dir)
        .output()
        .expect("run inkscape");
    assert!(
        o.status.success() && out.exists(),
        "inkscape: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let back = from_svg(&std::fs::read(&out).unwrap()).expect("the edited file imports");
    assert_eq!(back.strokes.len(), d.strokes.len());
    let (moved, before) = (&back.strokes[0], &d.strokes[0]);
    assert_eq!(moved.id, 1);
    for (p, q) in moved.points.iter().zip(&before.points) {
        assert!(
            (p.x - q.x - 20.0).abs() < 1e-3 && (p.y - q.y).abs() < 1e-3,
            "{p:?} is not {q:?} moved by 20 px"
        );
    }
    // The width polynomial and texture come back from the metadata; the others bit for bit.
    assert_eq!(moved.width, before.width);
    assert_eq!(moved.texture, before.texture);
    let mut rest = back.clone();
    rest.strokes.remove(0);
    let mut want = d.clone();
    want.strokes.remove(0);
    assert_bit_identical(&rest, &want);
    let _ = std::fs::remove_dir_all(&dir);
}
