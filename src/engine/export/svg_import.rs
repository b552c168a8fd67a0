//! SVG import: any SVG with stroked paths becomes a [`Drawing`]; our own SVGs come back exactly.
//!
//! Geometry is read from the paths as usvg resolves them (units, `viewBox`, transforms, basic
//! shapes, arcs): every visible path with a stroke gives one stroke per subpath, lines and
//! quadratics elevated to cubics exactly, full width = `stroke-width` times the scale of the
//! path's absolute transform (square root of its determinant). What a path cannot carry —
//! texture, width polynomial, freeze flags, ink, paper, density — comes from the drawing JSON in
//! `<metadata>` (namespace [`METADATA_NS`], read with roxmltree), matched by the element ids
//! `stroke-{id}` / `stroke-{id}-centerline`.
//!
//! Algorithm: for a matched stroke, each path point that equals the metadata's point as we
//! printed it (within `f32` noise) is replaced by the exact `f64` from the metadata, so an
//! unedited file imports bit-identically while edited points take the path's value. The
//! width polynomial is kept when `stroke-width` is unchanged, else rescaled to the new mean
//! (a constant width simply becomes the path's width).
//!
//! Limits: filled paths without a stroke are not strokes (outline tracers' output gives an
//! empty drawing); a `stroke-{id}` element whose metadata stroke has variable width is our
//! outline and is skipped even if a stroke was added to it; paths with a fully transparent
//! stroke are skipped unless they are our centerline elements. Text, images and
//! `visibility="hidden"` paths are ignored. Non-uniform transforms scale the width by the
//! geometric mean of the axis scales. Gzip-compressed SVG (svgz) is not read.
//!
//! [`METADATA_NS`]: super::svg::METADATA_NS

use super::svg::{is_constant_width, stroke_width_text, METADATA_NS};
use super::{from_json, svg_printed, FormatError};
use crate::engine::stroke::{Drawing, Freeze, Stroke, StrokeId, Texture};
use kurbo::Point;
use std::collections::{BTreeSet, HashMap};
use usvg::roxmltree;
use usvg::tiny_skia_path::PathSegment;

/// Reads a drawing from SVG bytes (see the module doc for the rules).
pub fn from_svg(bytes: &[u8]) -> Result<Drawing, FormatError> {
    if bytes.starts_with(&[0x1f, 0x8b]) {
        return Err(FormatError::Svg(
            "gzip-compressed SVG (svgz) is not supported; decompress it first".into(),
        ));
    }
    let body = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let text = std::str::from_utf8(body).map_err(|e| FormatError::Encoding(e.to_string()))?;
    let xml_opt = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..Default::default()
    };
    let doc = roxmltree::Document::parse_with_options(text, xml_opt)
        .map_err(|e| FormatError::Svg(format!("XML syntax: {e}")))?;
    let root = doc.root_element();
    let svg_ns = "http://www.w3.org/2000/svg";
    let ns_ok = root.tag_name().namespace().is_none_or(|n| n == svg_ns);
    if root.tag_name().name() != "svg" || !ns_ok {
        return Err(FormatError::Svg(format!(
            "the root element is <{}>, expected <svg>",
            root.tag_name().name()
        )));
    }
    let meta = read_metadata(&doc)?;

    let opts = usvg::Options::default();
    let tree = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        usvg::Tree::from_xmltree(&doc, &opts)
    }))
    .map_err(|_| FormatError::Svg("the SVG parser failed on this input".into()))?
    .map_err(|e| match e {
        usvg::Error::InvalidSize => FormatError::Svg(
            "the <svg> element has no usable size (positive width and height, or a viewBox)".into(),
        ),
        other => FormatError::Svg(other.to_string()),
    })?;

    let size = tree.size();
    let mut d = Drawing::new(canvas_side(size.width()), canvas_side(size.height()));
    if let Some(m) = &meta {
        d.ink = m.ink;
        d.paper = m.paper;
        d.density = m.density;
        d.freeze = m.freeze.clone();
    }

    let mut found = Vec::new();
    collect_paths(tree.root(), &mut found);
    d.strokes = assemble(found, meta.as_ref())?;
    d.validate().map_err(FormatError::Invalid)?;
    Ok(d)
}

/// Canvas side from a usvg size: rounded up, tolerating `f32` noise, at least 1.
fn canvas_side(v: f32) -> u32 {
    let c = (f64::from(v) - 1e-3).ceil();
    if c.is_finite() && c >= 1.0 {
        c.min(f64::from(u32::MAX)) as u32
    } else {
        1
    }
}

/// The drawing JSON in the first `<drawing>` element of our namespace, if any.
fn read_metadata(doc: &roxmltree::Document) -> Result<Option<Drawing>, FormatError> {
    let Some(node) = doc.descendants().find(|n| {
        n.tag_name().namespace() == Some(METADATA_NS) && n.tag_name().name() == "drawing"
    }) else {
        return Ok(None);
    };
    let text: String = node
        .descendants()
        .filter(|n| n.is_text())
        .filter_map(|n| n.text())
        .collect();
    from_json(&text)
        .map(Some)
        .map_err(|e| FormatError::Metadata(Box::new(e)))
}

/// One subpath: its points (a line or quad elevated to a cubic), without the closing segment.
struct SubPath {
    points: Vec<Point>,
    closed: bool,
}

/// A visible stroked path, in canvas pixel coordinates.
struct FoundPath {
    id: String,
    full_width: f64,
    transparent: bool,
    subpaths: Vec<SubPath>,
}

fn collect_paths(g: &usvg::Group, out: &mut Vec<FoundPath>) {
    for node in g.children() {
        match node {
            usvg::Node::Group(g) => collect_paths(g, out),
            usvg::Node::Path(p) => {
                if let Some(f) = found_path(p) {
                    out.push(f);
                }
            }
            _ => {}
        }
    }
}

/// Maps a path's points to canvas pixels through its absolute transform (shared with the
/// metrics' SVG reader).
pub(crate) fn absolute_point_map(p: &usvg::Path) -> impl Fn(usvg::tiny_skia_path::Point) -> Point {
    let ts = p.abs_transform();
    let (sx, kx, ky, sy, tx, ty) = (
        f64::from(ts.sx),
        f64::from(ts.kx),
        f64::from(ts.ky),
        f64::from(ts.sy),
        f64::from(ts.tx),
        f64::from(ts.ty),
    );
    move |q| {
        let (x, y) = (f64::from(q.x), f64::from(q.y));
        Point::new(sx * x + kx * y + tx, ky * x + sy * y + ty)
    }
}

fn found_path(p: &usvg::Path) -> Option<FoundPath> {
    if !p.is_visible() {
        return None;
    }
    let stroke = p.stroke()?;
    let ts = p.abs_transform();
    let map = absolute_point_map(p);
    let scale = (f64::from(ts.sx) * f64::from(ts.sy) - f64::from(ts.kx) * f64::from(ts.ky))
        .abs()
        .sqrt();

    let mut subpaths = Vec::new();
    let mut cur: Option<SubPath> = None;
    let mut last = Point::ORIGIN;
    let mut start = Point::ORIGIN;
    let flush = |cur: &mut Option<SubPath>, subpaths: &mut Vec<SubPath>| {
        if let Some(s) = cur.take() {
            if s.points.len() >= 4 {
                subpaths.push(s);
            }
        }
    };
    for seg in p.data().segments() {
        match seg {
            PathSegment::MoveTo(q) => {
                flush(&mut cur, &mut subpaths);
                last = map(q);
                start = last;
                cur = Some(SubPath {
                    points: vec![last],
                    closed: false,
                });
            }
            PathSegment::LineTo(q) => {
                let q = map(q);
                let s = cur.get_or_insert_with(|| new_sub(last));
                s.points.extend(line_cubic(last, q));
                last = q;
            }
            PathSegment::QuadTo(a, q) => {
                let (a, q) = (map(a), map(q));
                let s = cur.get_or_insert_with(|| new_sub(last));
                s.points.extend(quad_cubic(last, a, q));
                last = q;
            }
            PathSegment::CubicTo(a, b, q) => {
                let (a, b, q) = (map(a), map(b), map(q));
                let s = cur.get_or_insert_with(|| new_sub(last));
                s.points.extend([a, b, q]);
                last = q;
            }
            PathSegment::Close => {
                if let Some(s) = cur.as_mut() {
                    s.closed = true;
                }
                flush(&mut cur, &mut subpaths);
                last = start;
            }
        }
    }
    flush(&mut cur, &mut subpaths);
    Some(FoundPath {
        id: p.id().to_string(),
        full_width: f64::from(stroke.width().get()) * scale,
        transparent: stroke.opacity().get() <= 0.0,
        subpaths,
    })
}

fn new_sub(p: Point) -> SubPath {
    SubPath {
        points: vec![p],
        closed: false,
    }
}

/// The three control points after `p0` of the cubic equal to the line `p0 → p1`.
fn line_cubic(p0: Point, p1: Point) -> [Point; 3] {
    let d = p1 - p0;
    [p0 + d / 3.0, p0 + d * (2.0 / 3.0), p1]
}

/// The three control points after `p0` of the cubic equal to the quadratic `p0, q, p1`.
fn quad_cubic(p0: Point, q: Point, p1: Point) -> [Point; 3] {
    [p0 + (q - p0) * (2.0 / 3.0), p1 + (q - p1) * (2.0 / 3.0), p1]
}

/// `stroke-{n}` → (n, false), `stroke-{n}-centerline` → (n, true).
fn parse_element_id(id: &str) -> Option<(StrokeId, bool)> {
    let rest = id.strip_prefix("stroke-")?;
    let (num, centerline) = match rest.strip_suffix("-centerline") {
        Some(n) => (n, true),
        None => (rest, false),
    };
    if num.is_empty() || !num.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    num.parse().ok().map(|n| (n, centerline))
}

/// True when a value read back from the SVG is the printed value (up to `f32` rounding).
fn same_printed(read: f64, printed: f64) -> bool {
    (read - printed).abs() <= 1e-5 + printed.abs() * 1e-6
}

fn assemble(found: Vec<FoundPath>, meta: Option<&Drawing>) -> Result<Vec<Stroke>, FormatError> {
    let meta_by_id: HashMap<StrokeId, &Stroke> = meta
        .map(|m| m.strokes.iter().map(|s| (s.id, s)).collect())
        .unwrap_or_default();
    let mut used: BTreeSet<StrokeId> = BTreeSet::new();
    let mut out: Vec<(Option<StrokeId>, Stroke)> = Vec::new();
    for f in found {
        let parsed = parse_element_id(&f.id);
        let is_centerline = matches!(parsed, Some((_, true)));
        if f.transparent && !is_centerline {
            continue;
        }
        if let Some((n, false)) = parsed {
            if meta_by_id.get(&n).is_some_and(|m| !is_constant_width(m)) {
                continue; // our outline; the centerline element carries the stroke
            }
        }
        for (k, sub) in f.subpaths.iter().enumerate() {
            let claim = match parsed {
                Some((n, _)) if k == 0 && !used.contains(&n) => Some(n),
                _ => None,
            };
            if let Some(n) = claim {
                used.insert(n);
            }
            let m = claim.and_then(|n| meta_by_id.get(&n).copied());
            out.push((claim, build_stroke(sub, f.full_width, m)));
        }
    }
    let max_id = used
        .iter()
        .chain(meta_by_id.keys())
        .copied()
        .max()
        .unwrap_or(0);
    let mut next = max_id.checked_add(1);
    let mut strokes = Vec::with_capacity(out.len());
    for (claim, mut s) in out {
        s.id = match claim {
            Some(n) => n,
            None => {
                let n = next.ok_or_else(|| FormatError::Svg("no free stroke id is left".into()))?;
                next = n.checked_add(1);
                n
            }
        };
        strokes.push(s);
    }
    Ok(strokes)
}

fn build_stroke(sub: &SubPath, full_width: f64, meta: Option<&Stroke>) -> Stroke {
    let Some(m) = meta else {
        return Stroke {
            id: 0,
            points: closed_points(&sub.points, sub.closed),
            closed: sub.closed,
            width: vec![full_width / 2.0],
            texture: Texture::default(),
            freeze: Freeze::default(),
        };
    };
    let same_count = sub.points.len() == m.points.len();
    let (points, unchanged) = if same_count {
        let mut all = true;
        let pts: Vec<Point> = sub
            .points
            .iter()
            .zip(&m.points)
            .map(|(p, q)| {
                if same_printed(p.x, svg_printed(q.x)) && same_printed(p.y, svg_printed(q.y)) {
                    *q
                } else {
                    all = false;
                    *p
                }
            })
            .collect();
        (pts, all)
    } else {
        (sub.points.clone(), false)
    };
    let points = if unchanged {
        points
    } else {
        closed_points(&points, sub.closed)
    };

    let printed_width = stroke_width_text(m).parse::<f64>().unwrap_or(0.0);
    let width = if same_printed(full_width, printed_width) {
        m.width.clone()
    } else if is_constant_width(m) {
        vec![full_width / 2.0]
    } else {
        let mean = m.mean_full_width();
        if mean > 0.0 && mean.is_finite() {
            let k = full_width / mean;
            m.width.iter().map(|a| a * k).collect()
        } else {
            vec![full_width / 2.0]
        }
    };
    let mut freeze = m.freeze.clone();
    if points.len() != m.points.len() {
        // Point indices no longer mean the same points.
        freeze.control_points.clear();
    }
    Stroke {
        id: m.id,
        points,
        closed: sub.closed,
        width,
        texture: m.texture.clone(),
        freeze,
    }
}

/// The points of a closed subpath that does not end at its start get the closing line.
fn closed_points(points: &[Point], closed: bool) -> Vec<Point> {
    let mut pts = points.to_vec();
    if let (true, Some(&first), Some(&last)) = (closed, points.first(), points.last()) {
        if first != last {
            pts.extend(line_cubic(last, first));
        }
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn element_ids() {
        assert_eq!(parse_element_id("stroke-12"), Some((12, false)));
        assert_eq!(parse_element_id("stroke-3-centerline"), Some((3, true)));
        assert_eq!(parse_element_id("stroke-+3"), None);
        assert_eq!(parse_element_id("stroke-"), None);
        assert_eq!(parse_element_id("path12"), None);
        assert_eq!(parse_element_id("stroke-99999999999999999999999"), None);
    }

    #[test]
    fn elevation_is_exact_for_lines_and_quads() {
        let [a, b, c] = line_cubic(Point::new(0.0, 0.0), Point::new(3.0, 6.0));
        assert_eq!(
            (a, b, c),
            (
                Point::new(1.0, 2.0),
                Point::new(2.0, 4.0),
                Point::new(3.0, 6.0)
            )
        );
        let [a, b, _] = quad_cubic(
            Point::new(0.0, 0.0),
            Point::new(3.0, 3.0),
            Point::new(6.0, 0.0),
        );
        assert_eq!((a, b), (Point::new(2.0, 2.0), Point::new(4.0, 2.0)));
    }

    #[test]
    fn malformed_input_is_an_error_not_a_panic() {
        for bad in [
            &b"<svg"[..],
            b"<html/>",
            b"\x1f\x8b\x08",
            b"\xff\xfe<svg/>",
            b"<svg xmlns='http://www.w3.org/2000/svg' width='0' height='10'/>",
            b"<svg xmlns='http://www.w3.org/2000/svg' width='10' height='10'><metadata><x:drawing xmlns:x='urn:x-linesplat:drawing:v1'>{]</x:drawing></metadata></svg>",
        ] {
            let e = from_svg(bad).unwrap_err();
            assert!(!e.to_string().is_empty());
        }
        let e = from_svg(b"<svg xmlns='http://www.w3.org/2000/svg' width='10' height='10'><metadata><x:drawing xmlns:x='urn:x-linesplat:drawing:v1'>{\"width\":1}</x:drawing></metadata></svg>").unwrap_err();
        assert_eq!(e.to_string(), "SVG metadata: height: missing (required)");
    }

    #[test]
    fn canvas_rounds_up() {
        assert_eq!(canvas_side(40.0), 40);
        assert_eq!(canvas_side(40.2), 41);
        assert_eq!(canvas_side(0.0), 1);
        assert_eq!(canvas_side(f32::NAN), 1);
    }
}
