//! SVG: usvg's view of our files, texture masks drawn by resvg like our renderer, the
//! invisible centerline element, the exact round trip, files edited by hand or by Inkscape,
//! hand-written files with transforms, and errors (never panics) on malformed input.

use super::{assert_bit_identical, err_text, render, rich_drawing, Lcg};
use kurbo::Point;
use linesplat::engine::export::{
    from_svg, read_drawing, to_svg, to_svg_with, SvgOptions, SvgTexture,
};
use linesplat::engine::stroke::{Drawing, Stroke, Texture};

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
