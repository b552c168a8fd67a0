//! SVG export ([`to_svg`]) and import ([`super::from_svg`], in `svg_import`).
//!
//! Export writes one `<path id="stroke-{id}">` per stroke over a paper-coloured `<rect>`:
//! constant-width strokes as their centerline (`fill="none"`, `stroke-width` = full width,
//! round caps and joins), variable-width strokes as their filled outline (see [`outline`])
//! plus an invisible centerline `<path id="stroke-{id}-centerline">` drawn with
//! `stroke-opacity="0"` (usvg keeps such a path with its stroke, renderers draw nothing).
//! Textured strokes get a luminance `<mask id="stroke-{id}-texture">` holding their opacity as a
//! grey PNG ([`texture_mask`]), so SVG renderers draw the brush texture; the mask's `<image>`
//! names its PNG both by SVG 2's `href` and by SVG 1.1's `xlink:href` (Inkscape 1.2, still the
//! Debian 12 package many studios run, reads only the latter and would draw nothing);
//! with [`SvgTexture::MeanOpacity`] (or when a stroke gets no mask) they get `opacity` = mean
//! texture opacity instead. The drawing's JSON v1 is embedded in
//! `<metadata><linesplat:drawing>`, namespace [`METADATA_NS`], so that the file imports again
//! with texture, width polynomial and freeze flags.
//!
//! Algorithm: coordinates are printed with at most 4 decimals (trimmed); the importer
//! recognises unedited points by comparing the parsed path with the metadata's points as
//! printed, and then restores the exact `f64` values.
//!
//! Limits: only a valid drawing (`Drawing::validate`) gives a meaningful file; coordinates
//! beyond `f32` range do not survive any SVG reader. Ink and paper are written as grey levels
//! rounded to 8 bits (exact values live in the metadata). A texture mask is a raster fixed in
//! canvas space: it does not follow a path edited in a vector editor.
//!
//! [`outline`]: super::outline

use super::{fmt_svg_num, outline, texture_mask, to_json};
use crate::engine::stroke::{Drawing, Stroke};
use base64::Engine as _;
use kurbo::{BezPath, PathEl, Point};
use std::fmt::Write as _;

/// XML namespace of the `<drawing>` element that carries the JSON inside `<metadata>`.
pub const METADATA_NS: &str = "urn:x-linesplat:drawing:v1";
/// Prefix used for [`METADATA_NS`] in the files we write.
pub const METADATA_PREFIX: &str = "linesplat";
/// Element id of a stroke's visible path.
pub fn stroke_element_id(id: u64) -> String {
    format!("stroke-{id}")
}
/// Element id of a variable-width stroke's invisible centerline path.
pub fn centerline_element_id(id: u64) -> String {
    format!("stroke-{id}-centerline")
}

/// Smallest `stroke-width` written; SVG readers drop strokes of width 0.
pub(crate) const MIN_SVG_STROKE_WIDTH: f64 = 1e-4;

/// True when the width polynomial has no non-zero coefficient of degree ≥ 1.
pub fn is_constant_width(s: &Stroke) -> bool {
    s.width.iter().skip(1).all(|&a| a == 0.0)
}

/// True when the stroke's texture has more than one cell.
pub fn is_textured(s: &Stroke) -> bool {
    s.texture.rows.saturating_mul(s.texture.cols) > 1
}

/// The `stroke-width` value written for a stroke (mean full width, at least
/// [`MIN_SVG_STROKE_WIDTH`]), as text.
pub(crate) fn stroke_width_text(s: &Stroke) -> String {
    let w = fmt_svg_num(s.mean_full_width());
    match w.parse::<f64>() {
        Ok(v) if v >= MIN_SVG_STROKE_WIDTH => w,
        _ => fmt_svg_num(MIN_SVG_STROKE_WIDTH),
    }
}

/// `#rrggbb` for a grey level in [0, 1] (clamped, rounded to 8 bits).
pub fn grey_hex(level: f64) -> String {
    let v = (level.clamp(0.0, 1.0) * 255.0).round() as u8;
    format!("#{v:02x}{v:02x}{v:02x}")
}

/// Path data of a stroke's centerline: `M p0 C p1 p2 p3 C ...`, ending with `Z` when closed.
pub(crate) fn centerline_d(s: &Stroke) -> String {
    let mut d = String::with_capacity(s.points.len() * 16);
    let mut pts = s.points.iter();
    if let Some(p) = pts.next() {
        let _ = write!(d, "M{} {}", fmt_svg_num(p.x), fmt_svg_num(p.y));
    }
    let rest: Vec<&Point> = pts.collect();
    for c in rest.chunks_exact(3) {
        d.push_str(" C");
        let coords: Vec<String> = c
            .iter()
            .flat_map(|p| [fmt_svg_num(p.x), fmt_svg_num(p.y)])
            .collect();
        d.push_str(&coords.join(" "));
    }
    if s.closed {
        d.push_str(" Z");
    }
    d
}

/// Path data of a kurbo path, numbers as in [`fmt_svg_num`].
pub(crate) fn bez_path_d(path: &BezPath) -> String {
    let mut d = String::new();
    let mut put = |cmd: &str, pts: &[Point]| {
        if !d.is_empty() {
            d.push(' ');
        }
        d.push_str(cmd);
        let coords: Vec<String> = pts
            .iter()
            .flat_map(|p| [fmt_svg_num(p.x), fmt_svg_num(p.y)])
            .collect();
        d.push_str(&coords.join(" "));
    };
    for el in path.elements() {
        match *el {
            PathEl::MoveTo(p) => put("M", &[p]),
            PathEl::LineTo(p) => put("L", &[p]),
            PathEl::QuadTo(a, p) => put("Q", &[a, p]),
            PathEl::CurveTo(a, b, p) => put("C", &[a, b, p]),
            PathEl::ClosePath => put("Z", &[]),
        }
    }
    d
}

/// Escapes text for XML character data (`&`, `<`, `>`; quotes need no escape there, so the
/// embedded JSON stays readable).
pub(crate) fn xml_escape_text(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            _ => o.push(c),
        }
    }
    o
}

/// How textured strokes are drawn in the SVG.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SvgTexture {
    /// A luminance mask with the texture baked in (what our renderer draws).
    #[default]
    Mask,
    /// Flat, at the texture's mean opacity (smaller files; progress snapshots).
    MeanOpacity,
}

/// Options of [`to_svg_with`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SvgOptions {
    pub texture: SvgTexture,
}

/// Element id of a textured stroke's mask.
pub fn mask_element_id(id: u64) -> String {
    format!("stroke-{id}-texture")
}

/// The visible path of a stroke as `(path data, paint attributes)`: the stroked centerline of a
/// constant-width stroke, the filled outline of a variable-width one (`None` when that outline
/// is empty).
fn visible_path(s: &Stroke, ink: &str) -> Option<(String, String)> {
    if is_constant_width(s) {
        let width = stroke_width_text(s);
        Some((
            centerline_d(s),
            format!("fill=\"none\" stroke=\"{ink}\" stroke-width=\"{width}\" stroke-linecap=\"round\" stroke-linejoin=\"round\""),
        ))
    } else {
        let shape = outline::stroke_outline(s, outline::DEFAULT_TOLERANCE);
        (!shape.is_empty()).then(|| {
            (
                bez_path_d(&shape),
                format!("fill=\"{ink}\" fill-rule=\"nonzero\" stroke=\"none\""),
            )
        })
    }
}

/// Writes the drawing as SVG 1.1 with the default options (see the module doc and
/// `docs/format.md`).
pub fn to_svg(d: &Drawing) -> String {
    to_svg_with(d, &SvgOptions::default())
}

/// Writes the drawing as SVG 1.1.
pub fn to_svg_with(d: &Drawing, opts: &SvgOptions) -> String {
    let (w, h) = (d.width, d.height);
    let ink = grey_hex(d.ink);
    let mut o = String::with_capacity(4096 + d.strokes.len() * 1024);
    o.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        o,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" xmlns:xlink=\"http://www.w3.org/1999/xlink\" xmlns:{METADATA_PREFIX}=\"{METADATA_NS}\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">"
    );
    let _ = writeln!(
        o,
        "<metadata><{METADATA_PREFIX}:drawing version=\"1\">\n{}</{METADATA_PREFIX}:drawing></metadata>",
        xml_escape_text(&to_json(d))
    );
    let _ = writeln!(
        o,
        "<rect id=\"paper\" x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"{}\"/>",
        grey_hex(d.paper)
    );
    // Masks are baked in parallel (each renders its stroke and rasterises its path); the
    // order is kept.
    let masks: Vec<Option<texture_mask::TextureMask>> = {
        use rayon::prelude::*;
        d.strokes
            .par_iter()
            .map(|s| {
                if opts.texture != SvgTexture::Mask || !is_textured(s) {
                    return None;
                }
                let (path_d, paint) = visible_path(s, "#000000")?;
                texture_mask::texture_mask(d, s, &path_d, &paint)
            })
            .collect()
    };
    if masks.iter().any(Option::is_some) {
        o.push_str("<defs>\n");
        for (s, m) in d.strokes.iter().zip(&masks) {
            if let Some(m) = m {
                let b64 = base64::engine::general_purpose::STANDARD.encode(&m.png);
                let _ = writeln!(
                    o,
                    "<mask id=\"{}\" maskUnits=\"userSpaceOnUse\" x=\"{x}\" y=\"{y}\" width=\"{mw}\" height=\"{mh}\"><image x=\"{x}\" y=\"{y}\" width=\"{mw}\" height=\"{mh}\" xlink:href=\"data:image/png;base64,{b64}\" href=\"data:image/png;base64,{b64}\"/></mask>",
                    mask_element_id(s.id),
                    x = m.x,
                    y = m.y,
                    mw = m.width,
                    mh = m.height,
                );
            }
        }
        o.push_str("</defs>\n");
    }
    for (s, mask) in d.strokes.iter().zip(&masks) {
        let opacity = if mask.is_some() {
            format!(" mask=\"url(#{})\"", mask_element_id(s.id))
        } else if is_textured(s) {
            format!(" opacity=\"{}\"", fmt_svg_num(s.texture.mean_opacity()))
        } else {
            String::new()
        };
        if let Some((path_d, paint)) = visible_path(s, &ink) {
            let _ = writeln!(
                o,
                "<path id=\"{}\" d=\"{path_d}\" {paint}{opacity}/>",
                stroke_element_id(s.id),
            );
        }
        if !is_constant_width(s) {
            let _ = writeln!(
                o,
                "<path id=\"{}\" d=\"{}\" fill=\"none\" stroke=\"{ink}\" stroke-opacity=\"0\" stroke-width=\"{}\" stroke-linecap=\"round\" stroke-linejoin=\"round\"/>",
                centerline_element_id(s.id),
                centerline_d(s),
                stroke_width_text(s),
            );
        }
    }
    o.push_str("</svg>\n");
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::Texture;

    fn drawing() -> Drawing {
        let mut d = Drawing::new(40, 30);
        let pts = vec![
            Point::new(1.0, 2.0),
            Point::new(5.0, 2.0),
            Point::new(9.0, 6.0),
            Point::new(12.345_678, 8.0),
        ];
        d.push(Stroke::new(0, pts.clone(), 3.0));
        let mut v = Stroke::new(0, pts, 3.0);
        v.width = vec![1.0, 2.0];
        v.texture = Texture {
            rows: 1,
            cols: 2,
            logits: vec![0.0, 0.0],
            k: 1.0,
            d: 0.0,
        };
        d.push(v);
        d
    }

    #[test]
    fn writes_centerline_outline_and_metadata() {
        let svg = to_svg(&drawing());
        assert!(svg.contains("viewBox=\"0 0 40 30\""));
        assert!(svg.contains(
            "<rect id=\"paper\" x=\"0\" y=\"0\" width=\"40\" height=\"30\" fill=\"#ffffff\"/>"
        ));
        assert!(svg.contains("id=\"stroke-1\" d=\"M1 2 C5 2 9 6 12.3457 8\" fill=\"none\" stroke=\"#000000\" stroke-width=\"3\""));
        assert!(svg.contains("id=\"stroke-2\" d=\"M"));
        assert!(svg.contains(
            "fill=\"#000000\" fill-rule=\"nonzero\" stroke=\"none\" mask=\"url(#stroke-2-texture)\"/>"
        ));
        let flat = to_svg_with(
            &drawing(),
            &SvgOptions {
                texture: SvgTexture::MeanOpacity,
            },
        );
        assert!(flat
            .contains("fill=\"#000000\" fill-rule=\"nonzero\" stroke=\"none\" opacity=\"0.5\"/>"));
        // Mean full width of w = 1 + 2T is 2 * (1 + 1) = 4.
        assert!(svg.contains("id=\"stroke-2-centerline\" d=\"M1 2 C5 2 9 6 12.3457 8\" fill=\"none\" stroke=\"#000000\" stroke-opacity=\"0\" stroke-width=\"4\""));
        assert!(svg.contains(&format!("xmlns:linesplat=\"{METADATA_NS}\"")));
        assert!(roxmltree_ok(&svg));
    }

    fn roxmltree_ok(s: &str) -> bool {
        usvg::roxmltree::Document::parse(s).is_ok()
    }

    #[test]
    fn colours_and_widths() {
        assert_eq!(grey_hex(0.0), "#000000");
        assert_eq!(grey_hex(1.0), "#ffffff");
        assert_eq!(grey_hex(0.5), "#808080");
        assert_eq!(grey_hex(-3.0), "#000000");
        let mut s = Stroke::new(1, vec![Point::ORIGIN; 4], 0.0);
        assert_eq!(stroke_width_text(&s), "0.0001");
        s.closed = true;
        assert_eq!(centerline_d(&s), "M0 0 C0 0 0 0 0 0 Z");
        assert_eq!(xml_escape_text("a<&>\"b"), "a&lt;&amp;&gt;\"b");
    }
}
