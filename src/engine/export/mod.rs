//! File formats: the drawing as JSON v1, as SVG (export and import), and the brush-texture PNG.
//!
//! Owns everything that turns a [`Drawing`] into bytes and back: [`json`] (the versioned,
//! lossless form, readable by the benchmark), [`svg`] (centerline or outline paths plus the
//! drawing's JSON in `<metadata>`, and an importer for any SVG with stroked paths), [`outline`]
//! (the filled outline of a variable-width stroke), [`texture_mask`] (a textured stroke's
//! opacity baked for the SVG) and [`brush`] (texture atlas PNG).
//! [`read_drawing`] picks the reader by content. `docs/format.md` documents every format.
//!
//! Algorithm: JSON is written by hand (fixed key order, `f64` printed by serde_json's shortest
//! round-trip formatting) and read through `serde_json::Value` with a path-tracking walker, so
//! each error names the field at fault. SVG import reads geometry from the paths as usvg
//! resolves them and everything a path cannot carry from the embedded JSON.
//!
//! Limits: readers hold the whole input in memory; SVG geometry passes through usvg's `f32`
//! paths, so points that were edited in an SVG are exact only to `f32` precision (unedited
//! points are restored bit-exactly from the metadata).

pub mod brush;
pub mod json;
pub mod outline;
pub mod svg;
mod svg_import;
pub mod texture_mask;
pub(crate) use svg_import::absolute_point_map;

use crate::engine::stroke::Drawing;

pub use brush::brush_png;
pub use json::{from_json, to_json};
pub use svg::{to_svg, to_svg_with, SvgOptions, SvgTexture};
pub use svg_import::from_svg;

/// Why a drawing could not be read or written. Every message names the field, element or
/// value at fault, e.g. `strokes[3].beziers[0]: expected 4 points, got 3`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The input has nothing in it but whitespace.
    #[error("the input is empty (expected a drawing as JSON or SVG)")]
    Empty,
    /// The input bytes are not UTF-8 text.
    #[error("input is not UTF-8 text: {0}")]
    Encoding(String),
    /// The input is not well-formed JSON.
    #[error("JSON syntax error at line {line}, column {column}: {message}")]
    JsonSyntax {
        line: usize,
        column: usize,
        message: String,
    },
    /// A field or element has the wrong shape or value; `at` is its path, like
    /// `strokes[3].beziers[0]` or `width`.
    #[error("{at}: {message}")]
    Field { at: String, message: String },
    /// The document declares a format version this reader does not know.
    #[error("version: unsupported drawing format version {found}; this reader knows version 1")]
    UnsupportedVersion { found: String },
    /// The decoded drawing breaks an invariant of the stroke model (`Drawing::validate`).
    #[error("invalid drawing: {0}")]
    Invalid(String),
    /// The SVG could not be parsed (XML syntax, missing size, compressed input, ...).
    #[error("SVG: {0}")]
    Svg(String),
    /// The drawing JSON embedded in an SVG's `<metadata>` is broken.
    #[error("SVG metadata: {0}")]
    Metadata(Box<FormatError>),
    /// The brush PNG could not be made.
    #[error("brush PNG: {0}")]
    Brush(String),
}

impl FormatError {
    pub(crate) fn field(at: impl Into<String>, message: impl Into<String>) -> Self {
        FormatError::Field {
            at: at.into(),
            message: message.into(),
        }
    }
}

/// Reads a drawing from JSON v1, bench ground-truth JSON or SVG, chosen by content: after
/// leading whitespace (and a UTF-8 byte-order mark), `{` means JSON, anything else SVG;
/// nothing but whitespace is [`FormatError::Empty`].
pub fn read_drawing(bytes: &[u8]) -> Result<Drawing, FormatError> {
    let body = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let first = body.iter().find(|b| !b.is_ascii_whitespace());
    if first.is_none() {
        return Err(FormatError::Empty);
    }
    if first == Some(&b'{') {
        let text = std::str::from_utf8(body).map_err(|e| FormatError::Encoding(e.to_string()))?;
        from_json(text)
    } else {
        from_svg(bytes)
    }
}

/// Formats a number for SVG: at most 4 decimals, trailing zeros trimmed, no `-0`.
/// Non-finite values (which a valid drawing never has) are written as `0`.
pub(crate) fn fmt_svg_num(v: f64) -> String {
    if !v.is_finite() {
        return "0".to_string();
    }
    let mut s = format!("{v:.4}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" {
        s = "0".to_string();
    }
    s
}

/// The value a reader of our SVG gets back for `v`: `v` printed by [`fmt_svg_num`] and parsed.
pub(crate) fn svg_printed(v: f64) -> f64 {
    fmt_svg_num(v).parse().unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svg_numbers_are_short_and_round_to_four_decimals() {
        assert_eq!(fmt_svg_num(3.0), "3");
        assert_eq!(fmt_svg_num(0.5), "0.5");
        assert_eq!(fmt_svg_num(1.234_56), "1.2346");
        assert_eq!(fmt_svg_num(-0.000_01), "0");
        assert_eq!(fmt_svg_num(-12.5), "-12.5");
        assert_eq!(fmt_svg_num(f64::NAN), "0");
        assert_eq!(svg_printed(2.000_04), 2.0);
    }

    #[test]
    fn read_drawing_dispatches_on_content() {
        let mut d = Drawing::new(8, 8);
        d.push(crate::engine::Stroke::new(
            1,
            vec![
                kurbo::Point::new(1.0, 1.0),
                kurbo::Point::new(2.0, 1.0),
                kurbo::Point::new(3.0, 1.0),
                kurbo::Point::new(4.0, 1.0),
            ],
            1.5,
        ));
        let json = format!("\u{feff}\n  {}", to_json(&d));
        assert_eq!(read_drawing(json.as_bytes()).unwrap(), d);
        assert_eq!(read_drawing(to_svg(&d).as_bytes()).unwrap(), d);
        assert!(matches!(
            read_drawing(b"  {\xff"),
            Err(FormatError::Encoding(_))
        ));
        // Nothing but whitespace (or a byte-order mark) is neither, and says so.
        for empty in [&b""[..], b" \n\t", b"\xEF\xBB\xBF\n"] {
            assert!(
                matches!(read_drawing(empty), Err(FormatError::Empty)),
                "{empty:?}"
            );
        }
        assert!(matches!(read_drawing(b"<svg"), Err(FormatError::Svg(_))));
    }
}
