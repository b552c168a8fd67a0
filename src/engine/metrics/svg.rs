//! A predicted SVG as the benchmark reads it: rasterized at the input size, and its geometry
//! classified into centerline strokes and filled outlines.
//!
//! Owns the copies of `common.py` `normalize_svg_root`, `rasterize_svg` and `parse_svg`:
//! * [`normalize_svg_root`] rewrites the root `<svg>` tag as text so that the drawing renders
//!   at `W × H` px: `width`/`height` become `W`/`H`, and when there is no `viewBox` one equal to
//!   the old pixel size (units px, pt, pc, mm, cm, in) is added.
//! * [`rasterize_svg`] renders the normalized SVG with resvg on white at `W × H` (anything
//!   beyond is cropped, the rest padded white) and converts it to grey like Pillow
//!   (`convert("L")` of the RGBA result, `/ 255`).
//! * [`svg_geometry`] walks the paths of the normalized SVG (as usvg resolves units, `viewBox`,
//!   transforms, basic shapes and arcs): a visible path with a visible fill is an outline (its
//!   subpaths counted), one with only a visible stroke a centerline (one stroke per subpath, lines
//!   and quadratics elevated to cubics, closing segments added); a fill-only path lighter than
//!   0.9 in luma is background and skipped. The kind is `centerline`, `outline`, `mixed` or
//!   `empty`.
//!
//! The crate's own importer (`export::from_svg`) is not used for the geometry: it turns every
//! stroked path into a stroke, filled or not, and restores our metadata, while the benchmark
//! counts a filled-and-stroked shape as an outline and ignores metadata.
//!
//! Limits: resvg is built without text and raster-image support, so `<text>` and `<image>` draw
//! nothing (the benchmark's resvg renders text with system fonts). The benchmark parses
//! geometry with svgelements, we with usvg: arcs become slightly different cubics, gradient and
//! pattern paints count as visible, and the element opacity is ignored for the
//! classification as there. Gzip-compressed SVG is not read.

use super::raster::pil_luma;
use super::MetricsError;
use crate::engine::render::GrayImage;
use kurbo::{CubicBez, Point};
use usvg::tiny_skia_path::PathSegment;

/// Length units accepted on the root `width`/`height`, in px (`common.py` `_UNITS`).
fn unit_px(unit: &str) -> Option<f64> {
    Some(match unit {
        "" | "px" => 1.0,
        "pt" => 4.0 / 3.0,
        "pc" => 16.0,
        "mm" => 96.0 / 25.4,
        "cm" => 96.0 / 2.54,
        "in" => 96.0,
        _ => return None,
    })
}

/// `common.py` `_len_px`: `<number><unit>` with surrounding blanks → px; `Err` when the
/// number part does not parse (Python's `float()` raises there).
fn len_px(v: Option<&str>) -> Result<Option<f64>, MetricsError> {
    let Some(v) = v else { return Ok(None) };
    let t = v.trim_matches(|c: char| c.is_whitespace());
    let num_end = t
        .find(|c: char| !matches!(c, '-' | '+' | '0'..='9' | '.' | 'e' | 'E'))
        .unwrap_or(t.len());
    if num_end == 0 {
        return Ok(None);
    }
    let (num, rest) = t.split_at(num_end);
    let unit = rest.trim_start();
    if !unit.bytes().all(|b| b.is_ascii_lowercase() || b == b'%') {
        return Ok(None);
    }
    let Some(k) = unit_px(unit) else {
        return Ok(None);
    };
    let x: f64 = num
        .parse()
        .map_err(|_| MetricsError::Svg(format!("could not convert string to float: {num:?}")))?;
    Ok(Some(x * k))
}

/// `common.py` `fmt`: three decimals, trailing zeros and point trimmed.
fn fmt3(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn is_space(b: u8) -> bool {
    // Python's `\s` on ASCII.
    matches!(b, b' ' | b'\t' | b'\n' | b'\r' | 0x0b | 0x0c)
}

/// Position of the first `<svg\b[^>]*>` in `text`, as (start, end) byte offsets.
fn find_svg_tag(text: &str) -> Option<(usize, usize)> {
    let b = text.as_bytes();
    let mut from = 0;
    while let Some(i) = text[from..].find("<svg").map(|i| i + from) {
        let next = b.get(i + 4).copied();
        let boundary = !next.is_some_and(|c| c.is_ascii_alphanumeric() || c == b'_' || c >= 0x80);
        if boundary {
            let end = text[i..].find('>').map(|j| i + j + 1)?;
            return Some((i, end));
        }
        from = i + 4;
    }
    None
}

/// Matches `\s NAME \s* = \s* ["'] ([^"']*) ["']` at byte `i` (the blank); returns the value's
/// range and the end of the match.
fn attr_at(tag: &str, i: usize, name: &str) -> Option<((usize, usize), usize)> {
    let b = tag.as_bytes();
    if !is_space(*b.get(i)?) || !tag[i + 1..].starts_with(name) {
        return None;
    }
    let mut j = i + 1 + name.len();
    while b.get(j).is_some_and(|&c| is_space(c)) {
        j += 1;
    }
    if b.get(j) != Some(&b'=') {
        return None;
    }
    j += 1;
    while b.get(j).is_some_and(|&c| is_space(c)) {
        j += 1;
    }
    if !matches!(b.get(j), Some(b'"' | b'\'')) {
        return None;
    }
    let start = j + 1;
    let mut k = start;
    while b.get(k).is_some_and(|&c| c != b'"' && c != b'\'') {
        k += 1;
    }
    b.get(k)?;
    Some(((start, k), k + 1))
}

/// The first value of attribute `name` in the tag (Python's `re.search`).
fn attr(tag: &str, name: &str) -> Option<String> {
    (0..tag.len()).find_map(|i| attr_at(tag, i, name).map(|((s, e), _)| tag[s..e].to_string()))
}

/// Rewrites the root `<svg>` tag so that the SVG renders at `w × h` px (module doc). Text
/// without an `<svg` tag is returned unchanged.
pub fn normalize_svg_root(text: &str, w: u32, h: u32) -> Result<String, MetricsError> {
    let Some((start, end)) = find_svg_tag(text) else {
        return Ok(text.to_string());
    };
    let tag = &text[start..end];
    let (ow, oh) = (
        len_px(attr(tag, "width").as_deref())?,
        len_px(attr(tag, "height").as_deref())?,
    );
    let vb = attr(tag, "viewBox");
    // Drop every `\s(width|height)\s*=\s*["'][^"']*["']`.
    let mut new = String::with_capacity(tag.len() + 64);
    let mut i = 0;
    let mut copied = 0;
    while i < tag.len() {
        let m = attr_at(tag, i, "width").or_else(|| attr_at(tag, i, "height"));
        if let Some((_, e)) = m {
            new.push_str(&tag[copied..i]);
            copied = e;
            i = e;
        } else {
            i += 1;
        }
    }
    new.push_str(&tag[copied..]);
    let mut extra = format!(" width=\"{w}\" height=\"{h}\"");
    if let (None, Some(ow), Some(oh)) = (&vb, ow, oh) {
        if ow != 0.0 && oh != 0.0 {
            extra.push_str(&format!(" viewBox=\"0 0 {} {}\"", fmt3(ow), fmt3(oh)));
        }
    }
    new.insert_str(4, &extra);
    Ok(format!("{}{}{}", &text[..start], new, &text[end..]))
}

fn parse_tree(text: &str) -> Result<usvg::Tree, MetricsError> {
    let opts = usvg::Options::default();
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        usvg::Tree::from_str(text, &opts)
    }))
    .map_err(|_| MetricsError::Svg("the SVG parser failed on this input".into()))?
    .map_err(|e| MetricsError::Svg(e.to_string()))
}

fn svg_text(svg: &[u8]) -> String {
    let body = svg.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(svg);
    String::from_utf8_lossy(body).into_owned()
}

/// Rasterizes an SVG as the benchmark does (module doc): `w × h` grey in [0, 1] on white.
pub fn rasterize_svg(svg: &[u8], w: u32, h: u32) -> Result<GrayImage, MetricsError> {
    let text = normalize_svg_root(&svg_text(svg), w, h)?;
    let tree = parse_tree(&text)?;
    let mut pm = resvg::tiny_skia::Pixmap::new(w, h).ok_or(MetricsError::TooSmall {
        width: w,
        height: h,
        min: 1,
    })?;
    pm.fill(resvg::tiny_skia::Color::WHITE);
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        resvg::render(
            &tree,
            resvg::tiny_skia::Transform::identity(),
            &mut pm.as_mut(),
        )
    }))
    .map_err(|_| MetricsError::Svg("the SVG renderer failed on this input".into()))?;
    // The pixmap is opaque (white under everything), so premultiplied equals straight RGB.
    let data = pm
        .pixels()
        .iter()
        .map(|p| {
            let c = p.demultiply();
            f32::from(pil_luma(c.red(), c.green(), c.blue())) / 255.0
        })
        .collect();
    Ok(GrayImage {
        width: w,
        height: h,
        data,
    })
}

/// How an SVG draws: the benchmark's `kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SvgKind {
    /// Only stroked (unfilled) geometry.
    Centerline,
    /// Only filled geometry.
    Outline,
    /// Both.
    Mixed,
    /// Nothing visible but background.
    Empty,
}

impl SvgKind {
    /// The benchmark's name of the kind.
    pub fn as_str(self) -> &'static str {
        match self {
            SvgKind::Centerline => "centerline",
            SvgKind::Outline => "outline",
            SvgKind::Mixed => "mixed",
            SvgKind::Empty => "empty",
        }
    }
}

/// The geometry of an SVG in image pixels (module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct SvgGeometry {
    pub kind: SvgKind,
    /// One stroke per subpath of every stroked, unfilled path.
    pub strokes: Vec<Vec<CubicBez>>,
    pub n_stroked_elements: usize,
    pub n_filled_elements: usize,
    pub n_filled_subpaths: usize,
}

impl SvgGeometry {
    /// The benchmark's `n_paths`: filled subpaths plus strokes.
    pub fn n_paths(&self) -> usize {
        self.n_filled_subpaths + self.strokes.len()
    }
}

/// Reads the geometry of an SVG rendered at `w × h` (module doc).
pub fn svg_geometry(svg: &[u8], w: u32, h: u32) -> Result<SvgGeometry, MetricsError> {
    if svg.starts_with(&[0x1f, 0x8b]) {
        return Err(MetricsError::Svg(
            "gzip-compressed SVG (svgz) is not supported".into(),
        ));
    }
    let text = normalize_svg_root(&svg_text(svg), w, h)?;
    let tree = parse_tree(&text)?;
    let mut g = SvgGeometry {
        kind: SvgKind::Empty,
        strokes: Vec::new(),
        n_stroked_elements: 0,
        n_filled_elements: 0,
        n_filled_subpaths: 0,
    };
    walk(tree.root(), &mut g);
    g.kind = match (g.n_stroked_elements > 0, g.n_filled_elements > 0) {
        (true, true) => SvgKind::Mixed,
        (true, false) => SvgKind::Centerline,
        (false, true) => SvgKind::Outline,
        (false, false) => SvgKind::Empty,
    };
    Ok(g)
}

fn walk(group: &usvg::Group, g: &mut SvgGeometry) {
    for node in group.children() {
        match node {
            usvg::Node::Group(child) => walk(child, g),
            usvg::Node::Path(p) => add_path(p, g),
            _ => {}
        }
    }
}

fn add_path(p: &usvg::Path, g: &mut SvgGeometry) {
    if !p.is_visible() {
        return;
    }
    let fill = p.fill().filter(|f| f.opacity().get() > 0.0);
    let stroke = p
        .stroke()
        .filter(|s| s.opacity().get() > 0.0 && s.width().get() > 0.0);
    match (fill, stroke) {
        (None, None) => {}
        (Some(f), None) => {
            if let usvg::Paint::Color(c) = f.paint() {
                let lum = (0.299 * f64::from(c.red)
                    + 0.587 * f64::from(c.green)
                    + 0.114 * f64::from(c.blue))
                    / 255.0;
                if lum > 0.9 {
                    return; // background or a white hole
                }
            }
            g.n_filled_elements += 1;
            g.n_filled_subpaths += subpaths(p).len();
        }
        (Some(_), Some(_)) => {
            g.n_filled_elements += 1;
            g.n_filled_subpaths += subpaths(p).len();
        }
        (None, Some(_)) => {
            g.n_stroked_elements += 1;
            g.strokes.extend(subpaths(p));
        }
    }
}

fn line_cubic(a: Point, b: Point) -> CubicBez {
    let d = b - a;
    CubicBez::new(a, a + d / 3.0, a + d * (2.0 / 3.0), b)
}

/// The subpaths of a path as chains of cubics in canvas pixels; subpaths without a segment
/// are dropped, a closing segment is a line when it has length.
fn subpaths(p: &usvg::Path) -> Vec<Vec<CubicBez>> {
    let map = crate::engine::export::absolute_point_map(p);
    let mut out = Vec::new();
    let mut cur: Vec<CubicBez> = Vec::new();
    let mut last = Point::ORIGIN;
    let mut start = Point::ORIGIN;
    for seg in p.data().segments() {
        match seg {
            PathSegment::MoveTo(q) => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
                last = map(q);
                start = last;
            }
            PathSegment::LineTo(q) => {
                let q = map(q);
                cur.push(line_cubic(last, q));
                last = q;
            }
            PathSegment::QuadTo(a, q) => {
                let (a, q) = (map(a), map(q));
                cur.push(CubicBez::new(
                    last,
                    last + (a - last) * (2.0 / 3.0),
                    q + (a - q) * (2.0 / 3.0),
                    q,
                ));
                last = q;
            }
            PathSegment::CubicTo(a, b, q) => {
                let (a, b, q) = (map(a), map(b), map(q));
                cur.push(CubicBez::new(last, a, b, q));
                last = q;
            }
            PathSegment::Close => {
                if (last.x - start.x).abs() + (last.y - start.y).abs() > 1e-9 {
                    cur.push(line_cubic(last, start));
                }
                last = start;
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn root_normalization_matches_the_benchmark() {
        let t = r#"<?xml version="1.0"?><svg xmlns="http://www.w3.org/2000/svg" width="512.000000pt" height='256pt' version="1.1"><g/></svg>"#;
        let n = normalize_svg_root(t, 683, 341).unwrap();
        assert_eq!(
            n,
            r#"<?xml version="1.0"?><svg width="683" height="341" viewBox="0 0 682.667 341.333" xmlns="http://www.w3.org/2000/svg" version="1.1"><g/></svg>"#
        );
        // A viewBox is kept and not added twice; stroke-width is not a width attribute.
        let t = r#"<svg viewBox="0 0 10 10" width="100%" stroke-width="3"></svg>"#;
        assert_eq!(
            normalize_svg_root(t, 20, 20).unwrap(),
            r#"<svg width="20" height="20" viewBox="0 0 10 10" stroke-width="3"></svg>"#
        );
        // No size at all: only width/height are set. `<svgfoo` is not the root.
        let t = "<svgfoo/><svg>";
        assert_eq!(
            normalize_svg_root(t, 5, 6).unwrap(),
            "<svgfoo/><svg width=\"5\" height=\"6\">"
        );
        assert_eq!(normalize_svg_root("hello", 5, 6).unwrap(), "hello");
        assert!(normalize_svg_root("<svg width='1.2.3'>", 5, 6).is_err());
        assert_eq!(fmt3(512.0), "512");
        assert_eq!(fmt3(0.1), "0.1");
    }

    const SVG: &str = r##"<svg xmlns="http://www.w3.org/2000/svg" width="20" height="10" viewBox="0 0 40 20">
<rect width="40" height="20" fill="#fefefe"/>
<path d="M2 2 L38 2 M2 6 Q20 12 38 6" fill="none" stroke="#000" stroke-width="2"/>
<path d="M2 14 L10 14 L10 18 Z" fill="#000"/>
<path d="M20 14 L30 14" fill="none" stroke="#000" stroke-opacity="0"/>
<circle cx="35" cy="15" r="2" fill="red" stroke="blue"/>
</svg>"##;

    #[test]
    fn geometry_is_classified_and_scaled() {
        let g = svg_geometry(SVG.as_bytes(), 20, 10).unwrap();
        assert_eq!(g.kind, SvgKind::Mixed);
        assert_eq!((g.n_stroked_elements, g.n_filled_elements), (1, 2));
        assert_eq!(g.n_filled_subpaths, 2);
        assert_eq!(g.strokes.len(), 2);
        assert_eq!(g.n_paths(), 4);
        // viewBox 40×20 on a 20×10 canvas: coordinates halved.
        let first = g.strokes[0][0];
        assert!((first.p0.x - 1.0).abs() < 1e-6 && (first.p3.x - 19.0).abs() < 1e-6);
        assert!((first.p0.y - 1.0).abs() < 1e-6);
        let only_strokes = r#"<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"><path d="M1 1 L9 9" stroke="black" fill="none"/></svg>"#;
        assert_eq!(
            svg_geometry(only_strokes.as_bytes(), 10, 10).unwrap().kind,
            SvgKind::Centerline
        );
        for bad in [&b"<svg"[..], b"", b"\x1f\x8b\x08", b"<html/>"] {
            assert!(svg_geometry(bad, 10, 10).is_err());
        }
    }

    #[test]
    fn rasterization_is_on_white_at_the_requested_size() {
        let img = rasterize_svg(SVG.as_bytes(), 20, 10).unwrap();
        assert_eq!((img.width, img.height), (20, 10));
        // The #fefefe background rect: Pillow luma 254.
        assert_eq!(img.get(5, 8), 254.0 / 255.0);
        // The black horizontal stroke at y = 2 in the viewBox, 2 wide: y in [0.5, 1.5] here,
        // half of rows 0 and 1.
        let (r0, r1) = (img.get(10, 0), img.get(10, 1));
        assert!(
            (r0 - 0.5).abs() < 0.05 && (r1 - 0.5).abs() < 0.05,
            "{r0} {r1}"
        );
        // Colour to grey as Pillow: (255, 0, 0) -> 76, (0, 0, 255) -> 29.
        let rgb = rasterize_svg(
            br#"<svg xmlns="http://www.w3.org/2000/svg" width="8" height="8"><rect width="4" height="8" fill="red"/><rect x="4" width="4" height="8" fill="blue"/></svg>"#,
            8,
            8,
        )
        .unwrap();
        assert_eq!((rgb.get(1, 1), rgb.get(6, 6)), (76.0 / 255.0, 29.0 / 255.0));
        // An empty drawing is white everywhere.
        let blank = rasterize_svg(
            br#"<svg xmlns="http://www.w3.org/2000/svg" width="4" height="4"/>"#,
            6,
            3,
        )
        .unwrap();
        assert!(blank.data.iter().all(|&v| v == 1.0));
        assert!(rasterize_svg(b"not svg", 6, 3).is_err());
    }
}
