//! The filled outline of a variable-width stroke: within a tenth of a pixel of the exact
//! outline, and drawn like a round-capped stroke where the width is (almost) constant.

use super::{render, variable_stroke};
use kurbo::{BezPath, ParamCurve, ParamCurveNearest, Point};
use linesplat::engine::export::to_svg;
use linesplat::engine::stroke::{ArcLengthTable, Drawing, Stroke};

/// Distance from `p` to the nearest point of `path`.
fn dist_to_path(path: &BezPath, p: Point) -> f64 {
    path.segments()
        .map(|s| s.nearest(p, 1e-10).distance_sq)
        .fold(f64::INFINITY, f64::min)
        .sqrt()
}

#[test]
fn variable_width_outline_is_within_a_tenth_of_a_pixel() {
    let mut d = Drawing::new(200, 200);
    d.strokes.push(variable_stroke(1));
    // A corner (not G1) and a strongly curved segment too.
    let mut corner = Stroke::new(
        2,
        vec![
            Point::new(20.0, 20.0),
            Point::new(60.0, 10.0),
            Point::new(90.0, 30.0),
            Point::new(100.0, 60.0),
            Point::new(140.0, 40.0),
            Point::new(190.0, 10.0),
            Point::new(150.0, 80.0),
        ],
        2.0,
    );
    corner.width = vec![0.5, 8.0, -6.0];
    d.strokes.push(corner);
    let svg = to_svg(&d);
    let doc = usvg::roxmltree::Document::parse(&svg).unwrap();
    for s in &d.strokes {
        let id = format!("stroke-{}", s.id);
        let node = doc
            .descendants()
            .find(|n| n.attribute("id") == Some(id.as_str()))
            .unwrap();
        let outline = BezPath::from_svg(node.attribute("d").unwrap()).unwrap();
        let table = ArcLengthTable::new(s);
        // Exact offset curves, densely sampled.
        let n = 3000;
        let mut exact: [Vec<Point>; 2] = [Vec::new(), Vec::new()];
        for k in 0..=n {
            let tn = k as f64 / n as f64;
            let f = s.frame_at_t(&table, tn);
            let w = s.half_width(tn).max(0.0);
            for (side, pts) in [1.0, -1.0].into_iter().zip(exact.iter_mut()) {
                pts.push(f.point + f.normal * (side * w));
            }
        }
        let mut worst: f64 = 0.0;
        for p in exact.iter().flatten().step_by(3) {
            worst = worst.max(dist_to_path(&outline, *p));
        }
        assert!(
            worst <= 0.1,
            "stroke {}: exact offset {worst} px from the outline",
            s.id
        );

        if s.id != 1 {
            continue;
        }
        // Conversely every point of the G1 stroke's outline lies on an offset curve or a cap.
        let (b0, b1) = (s.points[0], *s.points.last().unwrap());
        let (w0, w1) = (s.half_width(0.0), s.half_width(1.0));
        let dist_poly = |pts: &[Point], q: Point| {
            pts.windows(2)
                .map(|w| kurbo::Line::new(w[0], w[1]).nearest(q, 0.0).distance_sq)
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        };
        let mut worst: f64 = 0.0;
        for seg in outline.segments() {
            for k in 0..=16 {
                let q = seg.eval(k as f64 / 16.0);
                let e = dist_poly(&exact[0], q)
                    .min(dist_poly(&exact[1], q))
                    .min(((q - b0).hypot() - w0).abs())
                    .min(((q - b1).hypot() - w1).abs());
                worst = worst.max(e);
            }
        }
        assert!(
            worst <= 0.1,
            "outline point {worst} px from the exact outline"
        );
    }
}

#[test]
fn outline_renders_like_a_round_capped_stroke() {
    // A "variable" width whose variation is negligible must render like resvg's own stroke of
    // the constant width: caps, round joins at corners, no holes from inner joins.
    let pts = vec![
        Point::new(20.0, 20.0),
        Point::new(60.0, 10.0),
        Point::new(90.0, 30.0),
        Point::new(100.0, 60.0),
        Point::new(140.0, 40.0),
        Point::new(190.0, 10.0),
        Point::new(150.0, 80.0),
        Point::new(120.0, 100.0),
        Point::new(40.0, 120.0),
        Point::new(30.0, 60.0),
    ];
    for w in [1.5, 6.0, 20.0] {
        let mut constant = Drawing::new(200, 150);
        constant.push(Stroke::new(0, pts.clone(), w));
        let mut variable = constant.clone();
        variable.strokes[0].width = vec![w / 2.0, 1e-15];
        let (a, b) = (render(&to_svg(&constant)), render(&to_svg(&variable)));
        assert!(to_svg(&variable).contains("stroke-1-centerline"));
        let diffs: Vec<i32> = a
            .chunks(4)
            .zip(b.chunks(4))
            .map(|(p, q)| (i32::from(p[0]) - i32::from(q[0])).abs())
            .collect();
        let max = diffs.iter().copied().max().unwrap_or(0);
        let mean = diffs.iter().sum::<i32>() as f64 / diffs.len() as f64;
        // Edges differ by at most a quarter of a pixel's coverage (tiny-skia's supersampling
        // rows flip when an edge moves by the outline's 0.02 px tolerance).
        assert!(max <= 64 && mean < 1.0, "width {w}: max {max}, mean {mean}");
    }
}
