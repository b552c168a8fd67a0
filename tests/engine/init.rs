//! Initialisation on synthetic drawings with known strokes: each drawing is rendered by our
//! renderer, initialised, and compared with the truth (stroke count, closedness, centerline
//! distance).

use kurbo::{ParamCurve, Point};
use linesplat::engine::init::{initialise, InitOptions};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::stroke::{Drawing, Stroke};

/// Largest mean distance between found and true centerlines, px (both directions).
const MAX_CENTERLINE_PX: f64 = 1.0;

fn line(a: (f64, f64), b: (f64, f64), width: f64) -> Stroke {
    let p = |t: f64| Point::new(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
    Stroke::new(0, vec![p(0.0), p(1.0 / 3.0), p(2.0 / 3.0), p(1.0)], width)
}

fn circle(c: (f64, f64), r: f64, width: f64) -> Stroke {
    let k = 0.552_284_749_8 * r;
    let (x, y) = c;
    let p = Point::new;
    let mut s = Stroke::new(
        0,
        vec![
            p(x + r, y),
            p(x + r, y + k),
            p(x + k, y + r),
            p(x, y + r),
            p(x - k, y + r),
            p(x - r, y + k),
            p(x - r, y),
            p(x - r, y - k),
            p(x - k, y - r),
            p(x, y - r),
            p(x + k, y - r),
            p(x + r, y - k),
            p(x + r, y),
        ],
        width,
    );
    s.closed = true;
    s
}

fn samples(s: &Stroke) -> Vec<Point> {
    let mut out = Vec::new();
    for seg in s.segments() {
        for i in 0..=40 {
            out.push(seg.eval(i as f64 / 40.0));
        }
    }
    out
}

/// Control points per stroke, for failure messages.
fn point_counts(d: &Drawing) -> Vec<usize> {
    d.strokes.iter().map(|s| s.points.len()).collect()
}

fn mean_dist(a: &[Point], b: &[Point]) -> f64 {
    a.iter()
        .map(|p| b.iter().map(|q| (*p - *q).hypot()).fold(f64::MAX, f64::min))
        .sum::<f64>()
        / a.len().max(1) as f64
}

/// Initialises the rendering of `truth`; checks the count and that every true stroke has a
/// found stroke within `MAX_CENTERLINE_PX` (mean, both ways) and vice versa.
fn check(name: &str, size: u32, truth: Vec<Stroke>, want: usize) -> Drawing {
    let mut d = Drawing::new(size, size);
    for s in truth {
        d.push(s);
    }
    let img = CpuRenderer::new().render(&d).unwrap();
    let (found, report) = initialise(&img, &InitOptions::default());
    assert_eq!(report.cues, vec!["geometric"]);
    assert_eq!(
        found.strokes.len(),
        want,
        "{name}: found {} strokes, want {want}: {:?}",
        found.strokes.len(),
        point_counts(&found)
    );
    for (label, xs, ys) in [("true", &d, &found), ("found", &found, &d)] {
        for s in &xs.strokes {
            let ps = samples(s);
            let best = ys
                .strokes
                .iter()
                .map(|o| {
                    let qs = samples(o);
                    0.5 * (mean_dist(&ps, &qs) + mean_dist(&qs, &ps))
                })
                .fold(f64::MAX, f64::min);
            assert!(
                best <= MAX_CENTERLINE_PX || ps.len() <= 41 && best <= 2.0 * MAX_CENTERLINE_PX,
                "{name}: a {label} stroke is {best:.2} px from the nearest match"
            );
        }
    }
    found
}

#[test]
fn x_crossing_gives_two_strokes() {
    check(
        "X",
        96,
        vec![
            line((15.0, 15.0), (80.0, 80.0), 4.0),
            line((15.0, 80.0), (80.0, 15.0), 4.0),
        ],
        2,
    );
}

#[test]
fn t_gives_two_strokes() {
    check(
        "T",
        96,
        vec![
            line((15.0, 20.0), (80.0, 20.0), 4.0),
            line((47.5, 20.0), (47.5, 85.0), 4.0),
        ],
        2,
    );
}

#[test]
fn plus_gives_two_strokes() {
    check(
        "+",
        96,
        vec![
            line((15.0, 48.0), (81.0, 48.0), 3.0),
            line((48.0, 15.0), (48.0, 81.0), 3.0),
        ],
        2,
    );
}

#[test]
fn circle_gives_one_closed_stroke() {
    let found = check("O", 96, vec![circle((48.0, 48.0), 30.0, 3.0)], 1);
    assert!(found.strokes[0].closed, "the circle's stroke is closed");
}

#[test]
fn lone_dot_gives_one_short_stroke() {
    let found = check("dot", 48, vec![line((24.0, 24.0), (24.0, 24.0), 6.0)], 1);
    let s = &found.strokes[0];
    let len: f64 = s
        .segments()
        .map(|c| kurbo::ParamCurveArclen::arclen(&c, 1e-6))
        .sum();
    assert!(len < 4.0, "a dot is short, got {len}");
}

#[test]
fn tangent_strokes_stay_two() {
    // Two arcs that touch at one point, tangentially (a ")(" pair kissing).
    let p = Point::new;
    let left = Stroke::new(
        0,
        vec![p(20.0, 15.0), p(52.0, 30.0), p(52.0, 66.0), p(20.0, 81.0)],
        3.0,
    );
    let right = Stroke::new(
        0,
        vec![p(76.0, 15.0), p(44.0, 30.0), p(44.0, 66.0), p(76.0, 81.0)],
        3.0,
    );
    check("tangent", 96, vec![left, right], 2);
}

#[test]
fn spiral_gives_one_stroke() {
    // An Archimedean spiral, two turns, as a polyline fitted by kurbo-free cubic pieces.
    let mut pts = Vec::new();
    let n = 24;
    for i in 0..=3 * n {
        let t = i as f64 / (3 * n) as f64;
        let a = t * 4.0 * std::f64::consts::PI;
        let r = 8.0 + 28.0 * t;
        pts.push(Point::new(48.0 + r * a.cos(), 48.0 + r * a.sin()));
    }
    check("spiral", 96, vec![Stroke::new(0, pts, 2.5)], 1);
}

#[test]
fn initialisation_is_deterministic() {
    let mut d = Drawing::new(96, 96);
    d.push(line((15.0, 15.0), (80.0, 80.0), 4.0));
    d.push(circle((48.0, 48.0), 20.0, 2.0));
    let img = CpuRenderer::new().render(&d).unwrap();
    let a = initialise(&img, &InitOptions::default()).0;
    let b = initialise(&img, &InitOptions::default()).0;
    assert_eq!(a, b);
}

/// A stroke through the corners `c`, one straight segment between each two.
fn polyline(c: &[(f64, f64)], width: f64) -> Stroke {
    let mut pts = vec![Point::new(c[0].0, c[0].1)];
    for w in c.windows(2) {
        let (a, b) = (Point::new(w[0].0, w[0].1), Point::new(w[1].0, w[1].1));
        pts.extend([a.lerp(b, 1.0 / 3.0), a.lerp(b, 2.0 / 3.0), b]);
    }
    Stroke::new(0, pts, width)
}

#[test]
fn a_box_with_a_thicker_side_is_cut_at_its_corners() {
    // Left, top and right sides 8 px wide, the bottom 14 px: the skeleton is one loop with no
    // junction, which the initialisation cuts at the two corners where the width steps, so
    // the bottom gets its own width.
    let found = check(
        "box",
        128,
        vec![
            polyline(
                &[(24.0, 100.0), (24.0, 24.0), (104.0, 24.0), (104.0, 100.0)],
                8.0,
            ),
            line((24.0, 100.0), (104.0, 100.0), 14.0),
        ],
        2,
    );
    let mut widths: Vec<f64> = found.strokes.iter().map(|s| s.mean_full_width()).collect();
    widths.sort_by(f64::total_cmp);
    assert!((widths[0] - 8.0).abs() < 1.5, "widths {widths:?}");
    assert!((widths[1] - 14.0).abs() < 1.5, "widths {widths:?}");
    assert!(found.strokes.iter().all(|s| !s.closed));
}

/// A wide ring of grainy brush ink on grainy paper: blocks of 3 × 3 px (a third of them)
/// are lightened most of the way to paper, the rest of the ink gets mid-grey noise, so the
/// thresholded mask is full of holes and channels larger than the light softening closes.
fn grainy_wide_ring(
    size: u32,
    radius: f64,
    width: f64,
) -> (Stroke, linesplat::engine::render::GrayImage) {
    let c = size as f64 / 2.0;
    let ring = circle((c, c), radius, width);
    let mut d = Drawing::new(size, size);
    d.push(ring.clone());
    (ring, grainy(d))
}

/// `d` drawn as grainy brush ink on grainy paper (see [`grainy_wide_ring`]).
fn grainy(mut d: Drawing) -> linesplat::engine::render::GrayImage {
    let size = d.width;
    d.ink = 0.1;
    d.paper = 0.95;
    let mut img = CpuRenderer::new().render(&d).unwrap();
    // splitmix64's finaliser, to [0, 1000).
    let hash = |k: u64| {
        let mut z = k.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) % 1000
    };
    for (i, v) in img.data.iter_mut().enumerate() {
        let (x, y) = (i as u64 % size as u64, i as u64 / size as u64);
        let block = (y / 3) * 1000 + x / 3;
        let ink = (0.95 - *v).max(0.0);
        let lift = if hash(block + 7) < 330 {
            0.85
        } else {
            hash(i as u64) as f32 / 1000.0 * 0.6
        };
        *v += ink * lift + (hash(i as u64 + 99_991) as f32 / 1000.0 - 0.5) * 0.04;
        *v = v.clamp(0.0, 1.0);
    }
    img
}

/// The skeleton of grainy ink wanders; fitted at the clean tolerance, a stroke got a segment
/// per wander (which the fit then bends into the grain).
#[test]
fn a_grainy_ring_is_fitted_with_few_segments() {
    let ring = circle((128.0, 128.0), 80.0, 10.0);
    let mut d = Drawing::new(256, 256);
    d.push(ring.clone());
    let (found, report) = initialise(&grainy(d), &InitOptions::default());
    assert!(report.textured, "{report:?}");
    let segments: Vec<usize> = found
        .strokes
        .iter()
        .map(|s| (s.points.len() - 1) / 3)
        .collect();
    // At the clean 0.75 px: 38 segments ([36, 2]); at 1.5 px: 15 ([13, 2]).
    assert!(
        segments.iter().sum::<usize>() <= 20,
        "segments per stroke {segments:?}"
    );
    let truth = samples(&ring);
    for s in &found.strokes {
        let off = mean_dist(&samples(s), &truth);
        // The grain moves the skeleton itself: 1.27 px at 0.75, 1.49 px at 1.5.
        assert!(off < 2.0, "a stroke is {off:.2} px off the ring");
    }
}

#[test]
fn a_wide_grainy_stroke_gives_one_stroke_along_its_middle() {
    let (ring, img) = grainy_wide_ring(256, 80.0, 20.0);
    let (found, report) = initialise(&img, &InitOptions::default());
    assert!(report.textured, "{report:?}");
    assert!(
        report.typical_width > 10.0,
        "typical width {}",
        report.typical_width
    );
    // Without the width-scaled softening: 7 strokes.
    assert!(
        found.strokes.len() <= 2,
        "{} strokes: {:?}",
        found.strokes.len(),
        point_counts(&found)
    );
    let truth = samples(&ring);
    for s in &found.strokes {
        let off = mean_dist(&samples(s), &truth);
        assert!(
            off < 2.0,
            "a stroke is {off:.2} px off the middle of the ring"
        );
    }
    let longest = found
        .strokes
        .iter()
        .map(samples)
        .max_by_key(|p| p.len())
        .unwrap();
    let cover = mean_dist(&truth, &longest);
    assert!(
        cover < 2.0,
        "the ring is {cover:.2} px from the longest stroke"
    );
}

#[test]
fn wide_soften_radius_grows_with_the_width() {
    use linesplat::engine::init::wide_soften_radius;
    assert_eq!(wide_soften_radius(1.0), 0);
    assert_eq!(wide_soften_radius(3.5), 0);
    let (a, b) = (wide_soften_radius(5.0), wide_soften_radius(10.0));
    assert!(a >= 1 && b > a, "{a} {b}");
    // σ² = r(r + 1) within one step of r.
    let sigma = linesplat::engine::init::WIDE_SOFTEN_SHARE * 10.0;
    assert!(((b * (b + 1)) as f64 - sigma * sigma).abs() <= 2.0 * b as f64 + 1.0);
}

#[test]
fn box_blur_spreads_an_impulse_to_the_variance_it_promises() {
    use linesplat::engine::init::box_blur;
    let n = 41u32;
    let mut img = linesplat::engine::render::GrayImage {
        width: n,
        height: n,
        data: vec![0.0; (n * n) as usize],
    };
    img.data[(20 * n + 20) as usize] = 1.0;
    for r in [1usize, 2, 4] {
        let out = box_blur(&img, r);
        let mass: f64 = out.data.iter().map(|&v| v as f64).sum();
        let var_x: f64 = out
            .data
            .iter()
            .enumerate()
            .map(|(i, &v)| v as f64 * ((i as u32 % n) as f64 - 20.0).powi(2))
            .sum();
        assert!((mass - 1.0).abs() < 1e-4, "r {r}: mass {mass}");
        let want = (r * (r + 1)) as f64;
        assert!(
            (var_x - want).abs() < 1e-3 * want,
            "r {r}: variance {var_x}, want {want}"
        );
    }
    // Edges are clamped: a flat image stays flat.
    let flat = linesplat::engine::render::GrayImage {
        width: 7,
        height: 3,
        data: vec![0.6; 21],
    };
    assert!(box_blur(&flat, 5)
        .data
        .iter()
        .all(|&v| (v - 0.6).abs() < 1e-5));
}
