//! File formats end to end: JSON v1 (bit-exact round trip, bench ground truth, errors, JSON
//! Schema), SVG (usvg view of our files, round trip, edited files, hand-written files, outline
//! accuracy, invisible centerlines) and the brush PNG. Every test makes its own data.

use kurbo::{BezPath, ParamCurve, ParamCurveNearest, Point, Vec2};
use linesplat::engine::export::{
    self, brush, from_json, from_svg, read_drawing, to_json, to_svg, to_svg_with, FormatError,
    SvgOptions, SvgTexture,
};
use linesplat::engine::stroke::{sigmoid, ArcLengthTable, Drawing, Stroke, Texture};
use serde_json::Value;

const SCHEMA: &str = include_str!("../schema/drawing-v1.schema.json");

// ------------------------------------------------------------------------------ fixtures

/// Several strokes: multi-segment with awkward floats, closed loop, variable width of degree 3
/// with a 16x32 texture and per-point freezes, a frozen stroke.
fn rich_drawing() -> Drawing {
    let mut d = Drawing::new(200, 150);
    d.ink = 0.1;
    d.paper = 0.97;
    d.density = 1.3;
    d.freeze.levels = true;
    d.freeze.density = true;

    let third = 1.0 / 3.0;
    let mut a = Stroke::new(
        1,
        vec![
            Point::new(10.0 + third, 20.0),
            Point::new(20.0, 2.0_f64.sqrt() * 10.0),
            Point::new(30.000_000_000_000_004, 25.0),
            Point::new(40.0, 30.0),
            Point::new(50.0, 35.0),
            Point::new(60.0 + 1e-7, 20.0),
            Point::new(70.0, 22.5),
            Point::new(80.0, 25.0),
            Point::new(90.0, 40.0),
            Point::new(95.123_456_789, 60.987_654_321),
        ],
        2.5,
    );
    a.freeze.points = true;

    let k = 0.552_284_749_830_793_4 * 20.0;
    let c = Point::new(140.0, 60.0);
    let mut b = Stroke::new(
        5,
        vec![
            c + Vec2::new(20.0, 0.0),
            c + Vec2::new(20.0, k),
            c + Vec2::new(k, 20.0),
            c + Vec2::new(0.0, 20.0),
            c + Vec2::new(-k, 20.0),
            c + Vec2::new(-20.0, k),
            c + Vec2::new(-20.0, 0.0),
            c + Vec2::new(-20.0, -k),
            c + Vec2::new(-k, -20.0),
            c + Vec2::new(0.0, -20.0),
            c + Vec2::new(k, -20.0),
            c + Vec2::new(20.0, -k),
            c + Vec2::new(20.0, 0.0),
        ],
        4.0,
    );
    b.closed = true;

    d.strokes.push(a);
    d.strokes.push(b);
    d.strokes.push(variable_stroke(9));

    let mut e = Stroke::new(
        2,
        vec![
            Point::new(5.0, 140.0),
            Point::new(50.0, 130.0),
            Point::new(100.0, 145.0),
            Point::new(190.0, 135.0),
        ],
        1.25,
    );
    e.freeze.stroke = true;
    d.strokes.push(e);
    d.validate().unwrap();
    d
}

/// Two G1-joined segments, tapered width of degree 3, a 16x32 texture, some freezes.
fn variable_stroke(id: u64) -> Stroke {
    let joint = Point::new(80.0, 100.0);
    let v = Vec2::new(15.0, 10.0);
    let mut s = Stroke::new(
        id,
        vec![
            Point::new(20.0, 120.0),
            Point::new(35.0, 70.0),
            joint - v,
            joint,
            joint + v,
            Point::new(120.0, 130.0),
            Point::new(130.0, 95.0),
        ],
        3.0,
    );
    s.width = vec![1.0, 9.0, -11.0, 3.5];
    let logits = (0..16 * 32)
        .map(|i| (i as f64 * 0.37).sin() * 4.0 + 1.0 / 7.0)
        .collect();
    s.texture = Texture {
        rows: 16,
        cols: 32,
        logits,
        k: 2.5,
        d: 0.25,
    };
    s.freeze.texture = true;
    s.freeze.control_points = [0, 3, 6].into_iter().collect();
    s
}

/// Equal as values and as bits (the shortest round-trip JSON of every float is equal).
fn assert_bit_identical(a: &Drawing, b: &Drawing) {
    assert_eq!(a, b);
    assert_eq!(to_json(a), to_json(b));
}

fn err_text(r: Result<Drawing, FormatError>) -> String {
    match r {
        Ok(d) => panic!(
            "expected an error, got a drawing with {} strokes",
            d.strokes.len()
        ),
        Err(e) => e.to_string(),
    }
}

/// Deterministic pseudo-random numbers for the no-panic sweeps.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.0 >> 33
    }
}

// ------------------------------------------------------------------------------ JSON

#[test]
fn json_round_trip_is_bit_exact() {
    let d = rich_drawing();
    let text = to_json(&d);
    let back = from_json(&text).unwrap();
    assert_bit_identical(&back, &d);
    assert_eq!(to_json(&back), text);
    // The bench reads width, height, strokes[].beziers / width / width_poly.
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["format"], "linesplat-drawing");
    assert_eq!(v["version"], 1);
    let s = &v["strokes"][2];
    assert_eq!(s["id"], 9);
    assert_eq!(s["beziers"].as_array().unwrap().len(), 2);
    assert_eq!(s["width_poly"], serde_json::json!([2.0, 18.0, -22.0, 7.0]));
    let mean = 2.0 + 18.0 / 2.0 - 22.0 / 3.0 + 7.0 / 4.0;
    assert!((s["width"].as_f64().unwrap() - mean).abs() < 1e-12);
    assert_eq!(s["texture"]["logits"].as_array().unwrap().len(), 512);
    assert_eq!(s["freeze"]["control_points"], serde_json::json!([0, 3, 6]));
    assert_eq!(v["strokes"][1]["closed"], true);
}

#[test]
fn bench_ground_truth_json_imports() {
    let gt = r#"{"name": "textured_000", "width": 256, "height": 128, "set": "textured",
      "source_kind": "hershey", "sources": ["hershey:futuram:a"],
      "texture": {"grain": 0.8, "streaks": 0.1, "opacity_var": 0.5, "dry_end": 0.06, "paper": 0.2, "ink": 0.1},
      "strokes": [
        {"beziers": [[[10.5, 20.0], [20.0, 20.0], [30.0, 25.0], [40.0, 30.0]],
                     [[40.0, 30.0], [50.0, 35.0], [60.0, 35.0], [70.25, 30.0]]],
         "width": 5.873, "width_poly": [2.6415, 21.471, -27.3073, 6.512]},
        {"beziers": [[[1, 2], [3, 4], [5, 6], [7, 8]]], "width": 3, "width_poly": null},
        {"beziers": [[[0, 0], [1, 0], [2, 0], [3, 0]]], "width": 1.5}
      ],
      "total_length": 123.4, "stroke_count": 3}"#;
    let d = from_json(gt).unwrap();
    assert_eq!((d.width, d.height), (256, 128));
    assert_eq!((d.ink, d.paper, d.density), (0.0, 1.0, 1.0));
    let ids: Vec<u64> = d.strokes.iter().map(|s| s.id).collect();
    assert_eq!(ids, vec![1, 2, 3]);
    let s0 = &d.strokes[0];
    assert_eq!(s0.points.len(), 7);
    assert_eq!(s0.points[6], Point::new(70.25, 30.0));
    assert_eq!(
        s0.width,
        vec![2.6415 / 2.0, 21.471 / 2.0, -27.3073 / 2.0, 6.512 / 2.0]
    );
    assert_eq!(d.strokes[1].width, vec![1.5]);
    assert_eq!(d.strokes[2].width, vec![0.75]);
    assert_eq!(d.strokes[1].texture, Texture::default());
    assert!(!d.strokes[1].closed);
    // And it goes through our own format unchanged.
    assert_bit_identical(&from_json(&to_json(&d)).unwrap(), &d);
}

#[test]
fn json_errors_name_the_field() {
    let good = to_json(&rich_drawing());
    let v: Value = serde_json::from_str(&good).unwrap();
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut v = v.clone();
        f(&mut v);
        v.to_string()
    };
    let cases: Vec<(String, &str)> = vec![
        (
            edit(&|v| {
                v["strokes"][3]["beziers"][0].as_array_mut().unwrap().pop();
            }),
            "strokes[3].beziers[0]: expected 4 points, got 3",
        ),
        (
            edit(&|v| {
                v["strokes"][1].as_object_mut().unwrap().remove("width");
            }),
            "strokes[1].width: missing",
        ),
        (
            edit(&|v| v["strokes"][0]["beziers"][2][1][0] = "12".into()),
            "strokes[0].beziers[2][1][0]: expected a number, got a string",
        ),
        (
            edit(&|v| v["strokes"][0]["width_poly"][0] = Value::Bool(true)),
            "strokes[0].width_poly[0]: expected a number, got a boolean",
        ),
        (
            edit(&|v| v["version"] = 2.into()),
            "version: unsupported drawing format version 2",
        ),
        (
            edit(&|v| v["strokes"][0]["beziers"][1][0][0] = 55.5.into()),
            "strokes[0].beziers[1][0]: segment starts at (55.5, 30) but beziers[0] ends at (40, 30)",
        ),
        (
            edit(&|v| {
                v["strokes"][2]["texture"]["logits"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            }),
            "strokes[2].texture.logits: expected 512 values (16x32, row-major), got 511",
        ),
        (
            edit(&|v| v["strokes"][2]["freeze"]["control_points"][1] = 7.into()),
            "strokes[2].freeze.control_points[1]: index 7 is past the last control point",
        ),
        (
            edit(&|v| v["strokes"][2]["id"] = 1.into()),
            "strokes[2].id: id 1 is already used by strokes[0]",
        ),
        (
            edit(&|v| v["height"] = (-3).into()),
            "height: expected an integer >= 1, got -3",
        ),
        (
            edit(&|v| v["strokes"][1]["closed"] = "yes".into()),
            "strokes[1].closed: expected true or false, got a string",
        ),
        (
            edit(&|v| v["strokes"][0]["beziers"] = serde_json::json!([])),
            "strokes[0].beziers: expected at least one segment",
        ),
        (
            edit(&|v| v["format"] = "svg".into()),
            "format: expected \"linesplat-drawing\", got \"svg\"",
        ),
        (
            edit(&|v| v["strokes"] = serde_json::json!({})),
            "strokes: expected an array, got an object",
        ),
        (
            good.replace("\"version\": 1", "\"version\": \"1\""),
            "unsupported drawing format version \"1\"",
        ),
        (good[..good.len() / 2].to_string(), "JSON syntax error at line"),
    ];
    for (doc, want) in cases {
        let e = err_text(from_json(&doc));
        assert!(e.contains(want), "error {e:?} should contain {want:?}");
    }
}

#[test]
fn broken_json_never_panics() {
    let good = to_json(&rich_drawing());
    let bytes = good.as_bytes();
    for cut in (0..bytes.len()).step_by(97) {
        let _ = read_drawing(&bytes[..cut]);
    }
    let alphabet = b"{}[]\",:-.0123456789eEtrufalsn ";
    let mut rng = Lcg(7);
    for _ in 0..400 {
        let mut b = bytes.to_vec();
        for _ in 0..3 {
            let i = (rng.next() as usize) % b.len();
            b[i] = alphabet[(rng.next() as usize) % alphabet.len()];
        }
        if let Err(e) = read_drawing(&b) {
            assert!(!e.to_string().is_empty());
        }
    }
}

#[test]
fn schema_accepts_exports_and_rejects_what_the_reader_rejects() {
    let schema: Value = serde_json::from_str(SCHEMA).unwrap();
    jsonschema::meta::validate(&schema).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    for d in [rich_drawing(), Drawing::new(1, 1)] {
        let doc: Value = serde_json::from_str(&to_json(&d)).unwrap();
        let errors: Vec<String> = validator.iter_errors(&doc).map(|e| e.to_string()).collect();
        assert!(errors.is_empty(), "{errors:?}");
    }
    let good: Value = serde_json::from_str(&to_json(&rich_drawing())).unwrap();
    type Edit = Box<dyn Fn(&mut Value)>;
    let edits: Vec<(&str, Edit)> = vec![
        (
            "3 points in a segment",
            Box::new(|v| {
                v["strokes"][0]["beziers"][0].as_array_mut().unwrap().pop();
            }),
        ),
        (
            "a string coordinate",
            Box::new(|v| v["strokes"][1]["beziers"][0][0][1] = "3".into()),
        ),
        ("version 2", Box::new(|v| v["version"] = 2.into())),
        (
            "missing width",
            Box::new(|v| {
                v["strokes"][0].as_object_mut().unwrap().remove("width");
            }),
        ),
        ("zero canvas", Box::new(|v| v["width"] = 0.into())),
        (
            "texture without rows",
            Box::new(|v| {
                v["strokes"][2]["texture"]
                    .as_object_mut()
                    .unwrap()
                    .remove("rows");
            }),
        ),
        (
            "negative density",
            Box::new(|v| v["density"] = (-1.0).into()),
        ),
        (
            "density below the range",
            Box::new(|v| v["density"] = 0.001.into()),
        ),
        (
            "density above the range",
            Box::new(|v| v["density"] = 5.0.into()),
        ),
        (
            "3-D point",
            Box::new(|v| v["strokes"][3]["beziers"][0][2] = serde_json::json!([1, 2, 3])),
        ),
    ];
    for (what, f) in edits {
        let mut doc = good.clone();
        f(&mut doc);
        assert!(!validator.is_valid(&doc), "schema accepted {what}");
        assert!(
            from_json(&doc.to_string()).is_err(),
            "from_json accepted {what}"
        );
    }
}

// ------------------------------------------------------------------------------ SVG

/// What usvg keeps of a path: id, stroke width and opacity (if stroked), whether it is filled.
#[derive(Clone, Debug)]
struct PathInfo {
    id: String,
    stroke_width: Option<f32>,
    stroke_opacity: Option<f32>,
    filled: bool,
}

fn usvg_paths(svg: &str) -> Vec<PathInfo> {
    fn walk(g: &usvg::Group, out: &mut Vec<PathInfo>) {
        for n in g.children() {
            match n {
                usvg::Node::Group(g) => walk(g, out),
                usvg::Node::Path(p) => out.push(PathInfo {
                    id: p.id().to_string(),
                    stroke_width: p.stroke().map(|s| s.width().get()),
                    stroke_opacity: p.stroke().map(|s| s.opacity().get()),
                    filled: p.fill().is_some(),
                }),
                _ => {}
            }
        }
    }
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default()).unwrap();
    let mut out = Vec::new();
    walk(tree.root(), &mut out);
    out
}

#[test]
fn svg_export_parses_with_usvg_one_path_per_stroke() {
    let d = rich_drawing();
    let svg = to_svg(&d);
    let tree = usvg::Tree::from_str(&svg, &usvg::Options::default()).unwrap();
    assert_eq!((tree.size().width(), tree.size().height()), (200.0, 150.0));
    let paths = usvg_paths(&svg);
    let ids: Vec<&str> = paths.iter().map(|p| p.id.as_str()).collect();
    assert_eq!(
        ids,
        vec![
            "paper",
            "stroke-1",
            "stroke-5",
            "stroke-9",
            "stroke-9-centerline",
            "stroke-2"
        ]
    );
    let by_id = |id: &str| paths.iter().find(|p| p.id == id).unwrap().clone();
    // Constant-width strokes: stroked centerline, width = full width, no fill.
    assert_eq!(by_id("stroke-1").stroke_width, Some(2.5));
    assert!(!by_id("stroke-1").filled);
    assert_eq!(by_id("stroke-5").stroke_width, Some(4.0));
    assert_eq!(by_id("stroke-2").stroke_width, Some(1.25));
    // Variable width: filled outline, and a centerline whose stroke is kept but transparent.
    let outline = by_id("stroke-9");
    assert!(outline.filled && outline.stroke_width.is_none());
    let center = by_id("stroke-9-centerline");
    let mean = 2.0 + 18.0 / 2.0 - 22.0 / 3.0 + 7.0 / 4.0;
    assert!((f64::from(center.stroke_width.unwrap()) - mean).abs() < 1e-4);
    assert_eq!(center.stroke_opacity, Some(0.0));
    assert!(!center.filled);
    // Ink grey 0.1 -> #1a1a1a; paper 0.97 -> #f7f7f7; the textured stroke gets its mask, or
    // its mean opacity when textures are drawn flat.
    assert!(svg.contains("stroke=\"#1a1a1a\""));
    assert!(svg.contains("fill=\"#f7f7f7\""));
    assert!(svg.contains("<mask id=\"stroke-9-texture\""));
    assert!(svg.contains("mask=\"url(#stroke-9-texture)\""));
    assert_eq!(svg.matches("<mask ").count(), 1, "only the textured stroke");
    let flat = to_svg_with(
        &d,
        &SvgOptions {
            texture: SvgTexture::MeanOpacity,
        },
    );
    assert!(!flat.contains("<mask"));
    let mean_opacity = d.strokes[2].texture.mean_opacity();
    assert!(flat.contains(&format!(
        "opacity=\"{}\"",
        format!("{mean_opacity:.4}").trim_end_matches('0')
    )));
    assert!(
        svg.contains(" Z\" fill=\"none\""),
        "closed strokes end with Z"
    );
}

fn render(svg: &str) -> Vec<u8> {
    let tree = resvg::usvg::Tree::from_str(svg, &resvg::usvg::Options::default()).unwrap();
    let size = tree.size().to_int_size();
    let mut pm = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).unwrap();
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pm.as_mut(),
    );
    pm.data().to_vec()
}

/// PSNR in dB between an RGBA rendering (its red channel) and a grey image.
fn psnr_rgba(rgba: &[u8], grey: &linesplat::engine::render::GrayImage) -> f64 {
    let mse = rgba
        .chunks(4)
        .zip(&grey.data)
        .map(|(p, &g)| (f64::from(p[0]) / 255.0 - f64::from(g)).powi(2))
        .sum::<f64>()
        / grey.data.len() as f64;
    10.0 * (1.0 / mse.max(1e-12)).log10()
}

#[test]
fn texture_masks_make_resvg_draw_the_texture_like_our_renderer() {
    use linesplat::engine::render::{cpu::CpuRenderer, Renderer};
    // A wide stroke with a coarse, high-contrast texture (constant and variable width), on
    // a paper rectangle, ink grey.
    let mut d = Drawing::new(160, 100);
    d.ink = 0.1;
    d.paper = 0.95;
    let pts = vec![
        Point::new(15.0, 70.0),
        Point::new(50.0, 10.0),
        Point::new(100.0, 95.0),
        Point::new(145.0, 30.0),
    ];
    let texture = Texture {
        rows: 3,
        cols: 8,
        logits: (0..24)
            .map(|i| [4.0, -1.5, 1.0, -3.0, 2.5][i % 5])
            .collect(),
        k: 1.5,
        d: 0.2,
    };
    let mut a = Stroke::new(0, pts.clone(), 12.0);
    a.texture = texture.clone();
    d.push(a);
    let mut b = Stroke::new(
        0,
        pts.iter().map(|p| Point::new(p.x, p.y + 8.0)).collect(),
        6.0,
    );
    b.width = vec![2.0, 4.0, -4.0];
    b.texture = texture;
    d.push(b);
    let ours = CpuRenderer::new().render(&d).unwrap();
    let masked = psnr_rgba(&render(&to_svg(&d)), &ours);
    let flat = psnr_rgba(
        &render(&to_svg_with(
            &d,
            &SvgOptions {
                texture: SvgTexture::MeanOpacity,
            },
        )),
        &ours,
    );
    eprintln!("resvg vs our renderer: masked {masked:.2} dB, flat {flat:.2} dB");
    assert!(masked >= MASKED_PSNR_DB, "masked SVG at {masked:.2} dB");
    assert!(
        masked >= flat + 15.0,
        "masks gain {masked:.2} vs {flat:.2} dB"
    );
    // Masks do not disturb the import: same drawing back.
    assert_eq!(read_drawing(to_svg(&d).as_bytes()).unwrap(), d);
}

/// Least PSNR between resvg's rendering of a masked SVG and our renderer's image.
const MASKED_PSNR_DB: f64 = 40.0;

#[test]
fn centerline_element_is_invisible_when_rendered() {
    let svg = to_svg(&rich_drawing());
    let without: String = svg
        .lines()
        .filter(|l| !l.contains("-centerline\""))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(svg, without);
    let with_px = render(&svg);
    assert_eq!(with_px, render(&without));
    // ... while the same element with an opaque stroke would draw.
    let opaque = svg.replace("stroke-opacity=\"0\"", "stroke-opacity=\"1\"");
    assert_ne!(with_px, render(&opaque));
}

#[test]
fn svg_round_trip_is_exact() {
    let d = rich_drawing();
    let back = from_svg(to_svg(&d).as_bytes()).unwrap();
    assert_bit_identical(&back, &d);
    let back = read_drawing(to_svg(&d).as_bytes()).unwrap();
    assert_bit_identical(&back, &d);
    let empty = Drawing::new(17, 9);
    assert_eq!(from_svg(to_svg(&empty).as_bytes()).unwrap(), empty);
}

/// Rewrites the `d` attribute of the element with the given id.
fn edit_d(svg: &str, id: &str, f: impl Fn(&str) -> String) -> String {
    let key = format!("id=\"{id}\" d=\"");
    let start = svg.find(&key).unwrap() + key.len();
    let end = start + svg[start..].find('"').unwrap();
    format!("{}{}{}", &svg[..start], f(&svg[start..end]), &svg[end..])
}

#[test]
fn moved_node_imports_with_metadata_kept() {
    let d = rich_drawing();
    let svg = to_svg(&d);
    // Move the first node of the variable-width stroke 9 (its centerline carries it).
    let moved = edit_d(&svg, "stroke-9-centerline", |dd| {
        let rest = dd.split_once(" C").unwrap().1;
        format!("M25.5 118.25 C{rest}")
    });
    // Move the last point of stroke 1 and change its width.
    let moved = edit_d(&moved, "stroke-1", |dd| {
        let (head, _) = dd.rsplit_once(' ').unwrap();
        let (head, _) = head.rsplit_once(' ').unwrap();
        format!("{head} 96 61.5")
    })
    .replacen("stroke-width=\"2.5\"", "stroke-width=\"3.5\"", 1);
    let back = from_svg(moved.as_bytes()).unwrap();
    assert_eq!(back.strokes.len(), 4);

    let (orig, got) = (&d.strokes[2], &back.strokes[2]);
    assert_eq!(got.id, 9);
    assert_eq!(got.points[0], Point::new(25.5, 118.25));
    assert_eq!(
        &got.points[1..],
        &orig.points[1..],
        "unmoved points stay exact"
    );
    assert_eq!(got.width, orig.width);
    assert_eq!(got.texture, orig.texture);
    assert_eq!(got.freeze, orig.freeze);

    let (orig, got) = (&d.strokes[0], &back.strokes[0]);
    assert_eq!(got.points.last(), Some(&Point::new(96.0, 61.5)));
    assert_eq!(&got.points[..9], &orig.points[..9]);
    assert_eq!(got.width, vec![1.75], "the edited stroke-width wins");
    assert_eq!(got.freeze, orig.freeze);

    // The rest is untouched.
    assert_eq!(back.strokes[1], d.strokes[1]);
    assert_eq!(back.strokes[3], d.strokes[3]);
    assert_eq!(
        (back.ink, back.paper, back.density),
        (d.ink, d.paper, d.density)
    );
    assert_eq!(back.freeze, d.freeze);
}

#[test]
fn deleted_and_added_elements() {
    let d = rich_drawing();
    let svg = to_svg(&d);
    // Delete stroke 5, add a path of our own and one with a foreign id.
    let svg: String = svg
        .lines()
        .filter(|l| !l.contains("id=\"stroke-5\""))
        .map(|l| format!("{l}\n"))
        .collect::<String>()
        .replace(
            "</svg>",
            "<path id=\"path42\" d=\"M1 1 L11 1\" stroke=\"#000\" stroke-width=\"2\"/>\n\
             <path d=\"M1 5 Q6 0 11 5 M20 20 L30 30\" fill=\"none\" stroke=\"#000\"/>\n</svg>",
        );
    let back = from_svg(svg.as_bytes()).unwrap();
    let ids: Vec<u64> = back.strokes.iter().map(|s| s.id).collect();
    // Fresh ids start after every id the metadata knows (stroke 5's id is not reused).
    assert_eq!(ids, vec![1, 9, 2, 10, 11, 12]);
    assert_eq!(back.strokes[3].points.len(), 4);
    assert_eq!(back.strokes[3].width, vec![1.0]);
    let q = &back.strokes[4];
    assert_eq!(
        q.points[1],
        Point::new(1.0 + 2.0 / 3.0 * 5.0, 5.0 - 2.0 / 3.0 * 5.0)
    );
    assert_eq!(q.width, vec![0.5]);
}

#[test]
fn hand_written_svg_with_transforms_imports() {
    let svg = r##"<?xml version="1.0"?>
<svg xmlns="http://www.w3.org/2000/svg" width="100.5" height="80" viewBox="0 0 100.5 80">
  <rect width="100%" height="100%" fill="white"/>
  <g transform="translate(10,5) scale(2)">
    <line x1="0" y1="0" x2="10" y2="0" stroke="black" stroke-width="1.5"/>
    <polyline points="0,10 10,10 10,20" fill="none" stroke="#333" stroke-width="1"/>
    <path d="M0 30 C5 25 10 35 15 30" fill="none" stroke="red" stroke-width="0.5"/>
    <circle cx="30" cy="20" r="5" fill="none" stroke="black"/>
    <rect x="40" y="0" width="5" height="5" fill="blue"/>
  </g>
</svg>"##;
    let d = from_svg(svg.as_bytes()).unwrap();
    assert_eq!((d.width, d.height), (101, 80));
    assert_eq!(d.strokes.len(), 4, "{:?}", d.strokes);
    let ids: Vec<u64> = d.strokes.iter().map(|s| s.id).collect();
    assert_eq!(ids, vec![1, 2, 3, 4]);
    let close = |p: Point, x: f64, y: f64| (p.x - x).abs() < 1e-4 && (p.y - y).abs() < 1e-4;

    let line = &d.strokes[0];
    assert_eq!(line.points.len(), 4);
    assert!(close(line.points[0], 10.0, 5.0) && close(line.points[3], 30.0, 5.0));
    assert!(close(line.points[1], 10.0 + 20.0 / 3.0, 5.0));
    assert!((line.mean_full_width() - 3.0).abs() < 1e-6);

    let poly = &d.strokes[1];
    assert_eq!(poly.points.len(), 7);
    assert!(close(poly.points[0], 10.0, 25.0));
    assert!(close(poly.points[3], 30.0, 25.0));
    assert!(close(poly.points[6], 30.0, 45.0));
    assert!((poly.mean_full_width() - 2.0).abs() < 1e-6);

    let cubic = &d.strokes[2];
    let want = [(10.0, 65.0), (20.0, 55.0), (30.0, 75.0), (40.0, 65.0)];
    for (p, (x, y)) in cubic.points.iter().zip(want) {
        assert!(close(*p, x, y), "{p:?}");
    }
    assert!((cubic.mean_full_width() - 1.0).abs() < 1e-6);

    let circle = &d.strokes[3];
    assert!(circle.closed);
    assert!(circle.segment_count() >= 4);
    for p in circle.points.iter().step_by(3) {
        assert!(
            ((*p - Point::new(70.0, 45.0)).hypot() - 10.0).abs() < 1e-3,
            "{p:?}"
        );
    }
    assert!((circle.mean_full_width() - 2.0).abs() < 1e-6);
}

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

#[test]
fn inkscape_round_trip_if_installed() {
    let dir = std::env::temp_dir().join(format!("linesplat-inkscape-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("in.svg");
    let out = dir.join("out.svg");
    let d = rich_drawing();
    std::fs::write(&src, to_svg(&d)).unwrap();
    let run = std::process::Command::new("inkscape")
        .arg(&src)
        .arg("--export-type=svg")
        .arg(format!("--export-filename={}", out.display()))
        .env("HOME", &dir)
        .output();
    match run {
        Err(e) => eprintln!("skipping: inkscape not runnable here ({e})"),
        Ok(o) if !o.status.success() || !out.exists() => {
            eprintln!(
                "skipping: inkscape failed: {}",
                String::from_utf8_lossy(&o.stderr)
            )
        }
        Ok(_) => {
            let saved = std::fs::read(&out).unwrap();
            assert_ne!(saved, to_svg(&d).into_bytes(), "inkscape rewrote the file");
            assert_bit_identical(&from_svg(&saved).unwrap(), &d);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_svg_is_an_error_naming_the_problem() {
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            b"<svg xmlns='http://www.w3.org/2000/svg'".to_vec(),
            "XML syntax",
        ),
        (b"<html><body/></html>".to_vec(), "root element is <html>"),
        (b"not xml at all".to_vec(), "XML syntax"),
        (
            b"<svg xmlns='http://www.w3.org/2000/svg' width='0' height='5'/>".to_vec(),
            "no usable size",
        ),
        (vec![0x1f, 0x8b, 8, 0], "svgz"),
        (b"<svg>\xff</svg>".to_vec(), "not UTF-8"),
        (
            to_svg(&rich_drawing())
                .replacen("\"beziers\": [", "\"beziers\": 3, \"x\": [", 1)
                .into_bytes(),
            "SVG metadata: strokes[0].beziers: expected an array of segments, got a number",
        ),
    ];
    for (bytes, want) in cases {
        let e = err_text(from_svg(&bytes));
        assert!(e.contains(want), "{e:?} should contain {want:?}");
    }
}

#[test]
fn broken_svg_never_panics() {
    let svg = to_svg(&rich_drawing());
    let bytes = svg.as_bytes();
    for cut in (0..bytes.len()).step_by(211) {
        let _ = from_svg(&bytes[..cut]);
    }
    let alphabet = b"<>/=\"' 0.-e9MCLQZz#{}[],";
    let mut rng = Lcg(11);
    for _ in 0..150 {
        let mut b = bytes.to_vec();
        for _ in 0..4 {
            let i = (rng.next() as usize) % b.len();
            b[i] = alphabet[(rng.next() as usize) % alphabet.len()];
        }
        if let Err(e) = from_svg(&b) {
            assert!(!e.to_string().is_empty());
        }
    }
}

/// `linesplat render` draws a JSON and an SVG drawing to a PNG of the canvas's size; bad
/// input (an empty file, a canvas too large to allocate, one over `--max-pixels`, a missing
/// file) exits with code 2 and a message naming the file and the problem, and writes nothing.
#[test]
fn cli_render_writes_pngs_and_refuses_bad_drawings() {
    let dir = std::env::temp_dir().join(format!("linesplat-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut d = Drawing::new(40, 30);
    d.push(Stroke::new(
        1,
        vec![
            Point::new(5.0, 15.0),
            Point::new(15.0, 15.0),
            Point::new(25.0, 15.0),
            Point::new(35.0, 15.0),
        ],
        3.0,
    ));
    let json = dir.join("line.json");
    let svg = dir.join("line.svg");
    std::fs::write(&json, to_json(&d)).unwrap();
    std::fs::write(&svg, to_svg(&d)).unwrap();
    let run = |input: &std::path::Path, out: &std::path::Path, extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
            .arg("render")
            .arg(input)
            .arg("-o")
            .arg(out)
            .args(extra)
            .output()
            .unwrap()
    };
    for input in [&json, &svg] {
        let png = dir.join("out.png");
        let out = run(input, &png, &[]);
        assert!(out.status.success(), "{input:?}: {out:?}");
        let img = image::open(&png).unwrap().to_luma8();
        assert_eq!(img.dimensions(), (40, 30));
        assert!(img.get_pixel(20, 15).0[0] < 100, "the line is drawn");
        assert!(img.get_pixel(20, 2).0[0] > 240, "the paper is left white");
        std::fs::remove_file(&png).unwrap();
    }
    let empty = dir.join("empty.json");
    std::fs::write(&empty, " \n").unwrap();
    let huge = dir.join("huge.json");
    std::fs::write(&huge, to_json(&Drawing::new(100_000, 100_000))).unwrap();
    let missing = dir.join("missing.svg");
    for (input, extra, needle) in [
        (&empty, &[][..], "the input is empty"),
        (&huge, &[][..], "the canvas is 100000x100000"),
        (&json, &["--max-pixels", "1000"][..], "--max-pixels"),
        (&missing, &[][..], "missing.svg"),
    ] {
        let png = dir.join("refused.png");
        let out = run(input, &png, extra);
        assert_eq!(out.status.code(), Some(2), "{input:?} {extra:?}: {out:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        let name = input.file_name().unwrap().to_string_lossy();
        assert!(err.contains(&*name) && err.contains(needle), "{err}");
        assert!(!png.exists(), "{input:?}: nothing written");
    }
    // An output in a folder that does not exist is refused before the render.
    let nowhere = dir.join("no-such-folder").join("out.png");
    let out = run(&json, &nowhere, &[]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("out.png: cannot be written: the folder"),
        "{err}"
    );
    // Rendering over the drawing itself would destroy it.
    let out = run(&json, &json, &[]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is also the drawing"), "{err}");
    assert!(
        read_drawing(&std::fs::read(&json).unwrap()).is_ok(),
        "the drawing is kept"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ------------------------------------------------------------------------------ brush PNG

#[test]
fn brush_png_has_one_band_per_textured_stroke() {
    let mut d = rich_drawing();
    assert_eq!(brush::brush_png(&Drawing::new(5, 5)).unwrap(), None);
    let mut small = Stroke::new(
        0,
        vec![
            Point::new(1.0, 1.0),
            Point::new(2.0, 2.0),
            Point::new(3.0, 3.0),
            Point::new(4.0, 4.0),
        ],
        1.0,
    );
    small.texture = Texture {
        rows: 2,
        cols: 1,
        logits: vec![-2.0, 3.0],
        k: 1.0,
        d: 0.0,
    };
    d.push(small);
    let png = export::brush_png(&d).unwrap().unwrap();
    let img = image::load_from_memory(&png).unwrap().to_luma_alpha8();
    assert_eq!(img.dimensions(), (32 * 8, 16 * 8 + 2 * 8));
    let tex = &d.strokes[2].texture;
    let alpha = |l: f64| (sigmoid(l) * 255.0).round() as u8;
    let ink = (0.1f64 * 255.0).round() as u8;
    for (r, c) in [(0, 0), (0, 31), (7, 12), (15, 31)] {
        let want = alpha(tex.logits[r * 32 + c]);
        for (dx, dy) in [(0, 0), (7, 7), (3, 5)] {
            let px = img.get_pixel(c as u32 * 8 + dx, r as u32 * 8 + dy).0;
            assert_eq!(px, [ink, want], "cell ({r}, {c})");
        }
    }
    // Second band under the first: 1 column wide, the rest transparent.
    assert_eq!(img.get_pixel(0, 128).0, [ink, alpha(-2.0)]);
    assert_eq!(img.get_pixel(7, 143).0, [ink, alpha(3.0)]);
    assert_eq!(img.get_pixel(8, 128).0[1], 0);
    let (bands, _, _) = brush::brush_layout(&d).unwrap();
    let ids: Vec<u64> = bands.iter().map(|b| b.stroke_id).collect();
    assert_eq!(ids, vec![9, 10]);
    assert_eq!(bands[1].y, 128);
}
