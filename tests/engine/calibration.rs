//! Calibration: constant-width strokes drawn by our renderer match resvg drawing the same SVG
//! path (round caps and joins) — PSNR per case and the rendered width.

use kurbo::{BezPath, Point};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::{GrayImage, Renderer};
use linesplat::engine::stroke::{Drawing, Stroke};

/// Smallest PSNR (dB) between our rendering and resvg's, per case.
const MIN_PSNR_DB: f64 = 35.0;
/// Largest difference of rendered full width (px), from the ink area.
const MAX_WIDTH_ERR_PX: f64 = 0.2;

const SIZE: u32 = 96;

/// resvg's rendering at `SS`× resolution, box-filtered down: the exact area coverage.
/// (At 1×, tiny-skia's anti-aliasing drops up to a quarter of the ink of 1 px diagonals.)
const SS: u32 = 4;

fn resvg_gray(svg: &str) -> GrayImage {
    resvg_gray_sized(svg, SIZE)
}

fn resvg_gray_sized(svg: &str, size: u32) -> GrayImage {
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default()).expect("svg parses");
    let big = size * SS;
    let mut pm = resvg::tiny_skia::Pixmap::new(big, big).unwrap();
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::from_scale(SS as f32, SS as f32),
        &mut pm.as_mut(),
    );
    let px = pm.pixels();
    let mut data = vec![0.0f32; (size * size) as usize];
    for y in 0..big {
        for x in 0..big {
            let v = px[(y * big + x) as usize].demultiply().red() as f32 / 255.0;
            data[((y / SS) * size + x / SS) as usize] += v / (SS * SS) as f32;
        }
    }
    GrayImage {
        width: size,
        height: size,
        data,
    }
}

fn path_d(points: &[Point]) -> String {
    let mut d = format!("M{} {}", points[0].x, points[0].y);
    for c in points[1..].chunks(3) {
        d += &format!(
            " C{} {} {} {} {} {}",
            c[0].x, c[0].y, c[1].x, c[1].y, c[2].x, c[2].y
        );
    }
    d
}

fn ink_area(img: &GrayImage) -> f64 {
    img.data.iter().map(|&v| 1.0 - v as f64).sum()
}

/// Full width whose round-capped stroke of centerline length `len` covers `area`.
fn width_from_area(area: f64, len: f64) -> f64 {
    // W L + π W² / 4 = area
    let a = std::f64::consts::PI / 4.0;
    (-len + (len * len + 4.0 * a * area).sqrt()) / (2.0 * a)
}

fn shapes() -> Vec<(&'static str, Vec<Point>)> {
    let p = Point::new;
    let k = 0.552_284_749_8;
    let r = 9.0;
    vec![
        (
            "straight",
            vec![p(18.0, 40.3), p(38.0, 40.3), p(58.0, 40.3), p(78.0, 40.3)],
        ),
        (
            "diagonal",
            vec![p(20.0, 22.0), p(38.0, 41.0), p(56.0, 60.0), p(74.0, 79.0)],
        ),
        (
            "curved",
            vec![p(16.0, 70.0), p(30.0, 10.0), p(60.0, 90.0), p(80.0, 28.0)],
        ),
        (
            "tight",
            // Half circle of radius 9 px, two cubic quarters.
            vec![
                p(48.0 - r, 48.0),
                p(48.0 - r, 48.0 - k * r),
                p(48.0 - k * r, 48.0 - r),
                p(48.0, 48.0 - r),
                p(48.0 + k * r, 48.0 - r),
                p(48.0 + r, 48.0 - k * r),
                p(48.0 + r, 48.0),
            ],
        ),
        (
            "hairpin",
            // Long straight arms around a half circle of radius 9 px: the pitch is short on
            // the bend only (the arms keep the straight layout). Off the pixel grid by 0.3 px, as
            // "straight" is: an edge on a pixel boundary is where a blurred edge differs most.
            vec![
                p(12.0, 48.3 - r),
                p(24.0, 48.3 - r),
                p(36.0, 48.3 - r),
                p(48.0, 48.3 - r),
                p(48.0 + k * r, 48.3 - r),
                p(48.0 + r, 48.3 - k * r),
                p(48.0 + r, 48.3),
                p(48.0 + r, 48.3 + k * r),
                p(48.0 + k * r, 48.3 + r),
                p(48.0, 48.3 + r),
                p(36.0, 48.3 + r),
                p(24.0, 48.3 + r),
                p(12.0, 48.3 + r),
            ],
        ),
        (
            "short-cap",
            vec![p(44.0, 47.0), p(46.0, 47.5), p(48.0, 48.0), p(50.0, 48.5)],
        ),
    ]
}

#[test]
fn constant_width_strokes_match_resvg() {
    let renderer = CpuRenderer::new();
    let mut failures = Vec::new();
    let mut report = Vec::new();
    for (name, pts) in shapes() {
        for &w in &[1.0, 1.5, 2.0, 3.0, 4.5, 6.0, 8.0, 11.0, 14.0] {
            let svg = format!(
                "<svg xmlns='http://www.w3.org/2000/svg' width='{SIZE}' height='{SIZE}'>\
                 <rect width='100%' height='100%' fill='white'/>\
                 <path d='{}' fill='none' stroke='black' stroke-width='{w}' \
                 stroke-linecap='round' stroke-linejoin='round'/></svg>",
                path_d(&pts)
            );
            let reference = resvg_gray(&svg);
            let mut d = Drawing::new(SIZE, SIZE);
            d.push(Stroke::new(0, pts.clone(), w));
            let ours = renderer.render(&d).unwrap();
            let psnr = ours.psnr(&reference);
            let mut len = 0.0;
            let mut bp = BezPath::new();
            bp.move_to(pts[0]);
            for c in pts[1..].chunks(3) {
                bp.curve_to(c[0], c[1], c[2]);
            }
            for seg in bp.segments() {
                len += kurbo::ParamCurveArclen::arclen(&seg, 1e-6);
            }
            let w_ours = width_from_area(ink_area(&ours), len);
            let w_ref = width_from_area(ink_area(&reference), len);
            report.push(format!(
                "{name:10} w {w:5.1}: psnr {psnr:6.2} dB, width ours {w_ours:6.3} resvg {w_ref:6.3}"
            ));
            if psnr < MIN_PSNR_DB || (w_ours - w_ref).abs() > MAX_WIDTH_ERR_PX {
                failures.push(report.last().unwrap().clone());
            }
        }
    }
    eprintln!("{}", report.join("\n"));
    assert!(failures.is_empty(), "cases off:\n{}", failures.join("\n"));
}

/// Our SVG export, drawn by resvg, against our renderer drawing the same drawing: constant-width
/// centerlines, a closed loop, and a variable-width stroke written as its filled outline.
#[test]
fn exported_svg_renders_in_resvg_like_our_renderer() {
    let p = Point::new;
    let size = 128;
    let mut d = Drawing::new(size, size);
    d.push(Stroke::new(
        0,
        vec![
            p(12.0, 100.0),
            p(30.0, 20.0),
            p(70.0, 120.0),
            p(116.0, 30.0),
        ],
        3.0,
    ));
    d.push(Stroke::new(
        0,
        vec![p(10.0, 14.0), p(40.0, 18.0), p(80.0, 10.0), p(118.0, 16.0)],
        1.5,
    ));
    let mut loop_ = Stroke::new(
        0,
        vec![
            p(64.0, 40.0),
            p(84.0, 40.0),
            p(84.0, 70.0),
            p(64.0, 70.0),
            p(44.0, 70.0),
            p(44.0, 40.0),
            p(64.0, 40.0),
        ],
        5.0,
    );
    loop_.closed = true;
    d.push(loop_);
    let mut taper = Stroke::new(
        0,
        vec![
            p(20.0, 60.0),
            p(30.0, 90.0),
            p(60.0, 110.0),
            p(100.0, 108.0),
        ],
        2.0,
    );
    taper.width = vec![0.6, 8.0, -7.0];
    d.push(taper);
    let svg = linesplat::engine::export::to_svg(&d);
    let theirs = resvg_gray_sized(&svg, size);
    let ours = CpuRenderer::new().render(&d).unwrap();
    let psnr = ours.psnr(&theirs);
    eprintln!("exported SVG in resvg vs our renderer: {psnr:.2} dB");
    assert!(psnr >= MIN_PSNR_DB, "PSNR {psnr:.2} dB");
}
