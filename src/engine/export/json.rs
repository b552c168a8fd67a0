//! JSON v1: the lossless, versioned form of a [`Drawing`], also readable by the benchmark.
//!
//! Owns [`to_json`] and [`from_json`]; `docs/format.md` documents the fields and
//! `schema/drawing-v1.schema.json` is the JSON Schema of what [`to_json`] writes.
//!
//! Algorithm: the writer prints fields in a fixed order, objects indented, innermost numeric
//! arrays on one line, and every `f64` with serde_json's shortest round-trip formatting, so
//! that reading it back (serde_json with `float_roundtrip`) gives the same bits. The reader
//! walks a `serde_json::Value`, carrying the path of the current field (`strokes[3].beziers[0]`)
//! into every error; it accepts both our documents and the benchmark's ground-truth JSON (no
//! `format`/`version`, strokes with only `beziers`, `width`, `width_poly`).
//!
//! Limits: the whole document is held in memory; a drawing with non-finite numbers (which
//! `Drawing::validate` rejects) is written with `null` there and does not read back. Unknown
//! fields are ignored. The bench clamps its width to `max(0.5, w)`; we store the polynomial
//! unclamped.

use super::FormatError;
use crate::engine::stroke::{
    Drawing, DrawingFreeze, Freeze, Stroke, StrokeId, Texture, DENSITY_MAX, DENSITY_MIN,
};
use kurbo::Point;
use serde_json::{Map, Value};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

/// Value of the top-level `format` field.
pub const FORMAT_NAME: &str = "linesplat-drawing";
/// The format version this module writes and reads.
pub const FORMAT_VERSION: u64 = 1;
/// How far (in px, per coordinate, relative above 1 px) the start of a segment may be from the
/// end of the previous one.
pub const ENDPOINT_TOLERANCE: f64 = 1e-9;

/// Writes the drawing as pretty-printed JSON v1. Reading the result with [`from_json`] gives
/// back the same drawing, bit for bit.
pub fn to_json(d: &Drawing) -> String {
    let mut o = String::with_capacity(512 + d.strokes.len() * 512);
    o.push_str("{\n");
    let _ = writeln!(o, "  \"format\": \"{FORMAT_NAME}\",");
    let _ = writeln!(o, "  \"version\": {FORMAT_VERSION},");
    let _ = writeln!(o, "  \"width\": {},", d.width);
    let _ = writeln!(o, "  \"height\": {},", d.height);
    let _ = writeln!(o, "  \"ink\": {},", num(d.ink));
    let _ = writeln!(o, "  \"paper\": {},", num(d.paper));
    let _ = writeln!(o, "  \"density\": {},", num(d.density));
    let f = &d.freeze;
    let _ = writeln!(
        o,
        "  \"freeze\": {{\"points\": {}, \"width\": {}, \"texture\": {}, \"levels\": {}, \"density\": {}}},",
        f.points, f.width, f.texture, f.levels, f.density
    );
    if d.strokes.is_empty() {
        o.push_str("  \"strokes\": []\n}\n");
        return o;
    }
    o.push_str("  \"strokes\": [\n");
    for (i, s) in d.strokes.iter().enumerate() {
        write_stroke(&mut o, s);
        o.push_str(if i + 1 < d.strokes.len() { ",\n" } else { "\n" });
    }
    o.push_str("  ]\n}\n");
    o
}

fn write_stroke(o: &mut String, s: &Stroke) {
    o.push_str("    {\n");
    let _ = writeln!(o, "      \"id\": {},", s.id);
    let _ = writeln!(o, "      \"closed\": {},", s.closed);
    let _ = writeln!(o, "      \"width\": {},", num(s.drawn_mean_full_width()));
    let poly: Vec<f64> = s.width.iter().map(|a| 2.0 * a).collect();
    let _ = writeln!(o, "      \"width_poly\": {},", num_list(&poly));
    o.push_str("      \"beziers\": [\n");
    let segs: Vec<&[Point]> = s.points.windows(4).step_by(3).collect();
    for (i, seg) in segs.iter().enumerate() {
        let pts: Vec<String> = seg
            .iter()
            .map(|p| format!("[{}, {}]", num(p.x), num(p.y)))
            .collect();
        let _ = write!(o, "        [{}]", pts.join(", "));
        o.push_str(if i + 1 < segs.len() { ",\n" } else { "\n" });
    }
    o.push_str("      ],\n");
    let t = &s.texture;
    if t.logits.len() <= 1 {
        let _ = writeln!(
            o,
            "      \"texture\": {{\"rows\": {}, \"cols\": {}, \"k\": {}, \"d\": {}, \"logits\": {}}},",
            t.rows,
            t.cols,
            num(t.k),
            num(t.d),
            num_list(&t.logits)
        );
    } else {
        o.push_str("      \"texture\": {\n");
        let _ = writeln!(
            o,
            "        \"rows\": {}, \"cols\": {}, \"k\": {}, \"d\": {},",
            t.rows,
            t.cols,
            num(t.k),
            num(t.d)
        );
        o.push_str("        \"logits\": [\n");
        // One texture row per line (a malformed texture falls back to a single line).
        let per_line = if t.cols > 0 && t.logits.len() == t.rows * t.cols {
            t.cols
        } else {
            t.logits.len()
        };
        let lines: Vec<&[f64]> = t.logits.chunks(per_line.max(1)).collect();
        for (i, row) in lines.iter().enumerate() {
            let vals: Vec<String> = row.iter().map(|&v| num(v)).collect();
            let _ = write!(o, "          {}", vals.join(", "));
            o.push_str(if i + 1 < lines.len() { ",\n" } else { "\n" });
        }
        o.push_str("        ]\n      },\n");
    }
    let f = &s.freeze;
    let cps: Vec<String> = f.control_points.iter().map(|i| i.to_string()).collect();
    let _ = writeln!(
        o,
        "      \"freeze\": {{\"stroke\": {}, \"points\": {}, \"width\": {}, \"texture\": {}, \"control_points\": [{}]}}",
        f.stroke,
        f.points,
        f.width,
        f.texture,
        cps.join(", ")
    );
    o.push_str("    }");
}

/// Shortest text that parses back to the same `f64` (`null` for non-finite values).
fn num(v: f64) -> String {
    serde_json::Number::from_f64(v).map_or_else(|| "null".to_string(), |n| n.to_string())
}

fn num_list(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|&x| num(x)).collect();
    format!("[{}]", items.join(", "))
}

/// Reads a drawing from JSON v1 or from the benchmark's ground-truth JSON.
///
/// A document with `format` or `version` must be `"linesplat-drawing"` version 1. Required:
/// `width`, `height`, `strokes`, and per stroke `beziers` and `width`. Everything else has a
/// default (ink 0, paper 1, density 1, nothing frozen, solid texture, `width_poly` = the
/// constant `width`, ids assigned after the largest explicit id). The result is validated.
pub fn from_json(text: &str) -> Result<Drawing, FormatError> {
    let root: Value = serde_json::from_str(text).map_err(|e| FormatError::JsonSyntax {
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })?;
    drawing_from_value(&root)
}

/// [`from_json`] on an already parsed value.
pub fn drawing_from_value(root: &Value) -> Result<Drawing, FormatError> {
    let obj = root
        .as_object()
        .ok_or_else(|| FormatError::field("(document)", expected("an object", root)))?;
    check_format_and_version(obj)?;

    let width = req_uint(obj, "", "width", 1, u32::MAX as u64)? as u32;
    let height = req_uint(obj, "", "height", 1, u32::MAX as u64)? as u32;
    let mut d = Drawing::new(width, height);
    if let Some(v) = opt(obj, "ink") {
        d.ink = as_f64(v, "ink")?;
    }
    if let Some(v) = opt(obj, "paper") {
        d.paper = as_f64(v, "paper")?;
    }
    if let Some(v) = opt(obj, "density") {
        d.density = as_f64(v, "density")?;
        if !(DENSITY_MIN..=DENSITY_MAX).contains(&d.density) {
            return Err(FormatError::field(
                "density",
                format!(
                    "must be within [{DENSITY_MIN}, {DENSITY_MAX}], got {}",
                    d.density
                ),
            ));
        }
    }
    if let Some(v) = opt(obj, "freeze") {
        d.freeze = drawing_freeze(v)?;
    }

    let strokes_v = obj
        .get("strokes")
        .ok_or_else(|| FormatError::field("strokes", "missing (required)"))?;
    let strokes_a = strokes_v
        .as_array()
        .ok_or_else(|| FormatError::field("strokes", expected("an array", strokes_v)))?;
    let mut ids: Vec<Option<StrokeId>> = Vec::with_capacity(strokes_a.len());
    let mut first_use: BTreeMap<StrokeId, usize> = BTreeMap::new();
    for (i, sv) in strokes_a.iter().enumerate() {
        let at = format!("strokes[{i}]");
        let (stroke, id) = stroke_from_value(sv, &at)?;
        if let Some(id) = id {
            if let Some(prev) = first_use.insert(id, i) {
                return Err(FormatError::field(
                    format!("{at}.id"),
                    format!("id {id} is already used by strokes[{prev}]"),
                ));
            }
        }
        ids.push(id);
        d.strokes.push(stroke);
    }
    // Strokes without an id get fresh ones after the largest explicit id (1..n for bench GT).
    let mut next: Option<StrokeId> = match first_use.keys().next_back() {
        Some(max) => max.checked_add(1),
        None => Some(1),
    };
    for (i, (s, id)) in d.strokes.iter_mut().zip(&ids).enumerate() {
        match id {
            Some(id) => s.id = *id,
            None => {
                let n = next.ok_or_else(|| {
                    FormatError::field(format!("strokes[{i}].id"), "no free stroke id is left")
                })?;
                s.id = n;
                next = n.checked_add(1);
            }
        }
    }
    for (i, s) in d.strokes.iter().enumerate() {
        s.validate()
            .map_err(|m| FormatError::field(format!("strokes[{i}]"), m))?;
    }
    d.validate().map_err(FormatError::Invalid)?;
    Ok(d)
}

fn check_format_and_version(obj: &Map<String, Value>) -> Result<(), FormatError> {
    let format = obj.get("format");
    let version = obj.get("version");
    if let Some(f) = format {
        if f.as_str() != Some(FORMAT_NAME) {
            return Err(FormatError::field(
                "format",
                format!("expected \"{FORMAT_NAME}\", got {}", short(f)),
            ));
        }
    }
    match version {
        None if format.is_some() => Err(FormatError::field("version", "missing (required)")),
        None => Ok(()),
        Some(v) if v.as_u64() == Some(FORMAT_VERSION) => Ok(()),
        Some(v) if v.as_f64() == Some(FORMAT_VERSION as f64) => Ok(()),
        Some(v) => Err(FormatError::UnsupportedVersion { found: short(v) }),
    }
}

fn stroke_from_value(v: &Value, at: &str) -> Result<(Stroke, Option<StrokeId>), FormatError> {
    let obj = v
        .as_object()
        .ok_or_else(|| FormatError::field(at, expected("an object", v)))?;
    let id = match opt(obj, "id") {
        Some(iv) => Some(as_uint(iv, &format!("{at}.id"), 0, u64::MAX)?),
        None => None,
    };
    let closed = match opt(obj, "closed") {
        Some(cv) => as_bool(cv, &format!("{at}.closed"))?,
        None => false,
    };
    let points = beziers(obj, at)?;

    let width_at = format!("{at}.width");
    let width_v = obj
        .get("width")
        .ok_or_else(|| FormatError::field(&width_at, "missing (required)"))?;
    let full_width = as_f64(width_v, &width_at)?;
    // Export never writes a negative width (the fit keeps widths at 0.6 px or more, and a
    // varying polynomial's `width` is its drawn mean); a negative one would draw nothing.
    if full_width < 0.0 {
        return Err(FormatError::field(
            width_at,
            format!("a stroke's full width must be at least 0 px, got {full_width}"),
        ));
    }
    let width = match opt(obj, "width_poly") {
        None => vec![full_width / 2.0],
        Some(pv) => {
            let pat = format!("{at}.width_poly");
            let coeffs = num_array(pv, &pat)?;
            if coeffs.is_empty() {
                return Err(FormatError::field(pat, "expected at least one coefficient"));
            }
            let mut half: Vec<f64> = coeffs.iter().map(|c| c / 2.0).collect();
            // A constant polynomial is the same thing as `width`: if they disagree, the user
            // edited `width`, and it wins. A varying polynomial always wins over its mean.
            let constant = coeffs.iter().skip(1).all(|&c| c == 0.0);
            if constant && coeffs.first() != Some(&full_width) {
                if let Some(a0) = half.first_mut() {
                    *a0 = full_width / 2.0;
                }
            }
            half
        }
    };
    let texture = match opt(obj, "texture") {
        Some(tv) => texture(tv, &format!("{at}.texture"))?,
        None => Texture::default(),
    };
    let freeze = match opt(obj, "freeze") {
        Some(fv) => stroke_freeze(fv, &format!("{at}.freeze"), points.len())?,
        None => Freeze::default(),
    };
    let stroke = Stroke {
        id: id.unwrap_or(0),
        points,
        closed,
        width,
        texture,
        freeze,
    };
    Ok((stroke, id))
}

/// Control points from `beziers`: 4 points per segment, consecutive segments sharing endpoints.
fn beziers(obj: &Map<String, Value>, at: &str) -> Result<Vec<Point>, FormatError> {
    let bat = format!("{at}.beziers");
    let bv = obj
        .get("beziers")
        .ok_or_else(|| FormatError::field(&bat, "missing (required)"))?;
    let segs = bv
        .as_array()
        .ok_or_else(|| FormatError::field(&bat, expected("an array of segments", bv)))?;
    if segs.is_empty() {
        return Err(FormatError::field(&bat, "expected at least one segment"));
    }
    let mut points: Vec<Point> = Vec::with_capacity(3 * segs.len() + 1);
    for (j, sv) in segs.iter().enumerate() {
        let sat = format!("{bat}[{j}]");
        let pts = sv
            .as_array()
            .ok_or_else(|| FormatError::field(&sat, expected("an array of 4 points", sv)))?;
        if pts.len() != 4 {
            return Err(FormatError::field(
                &sat,
                format!("expected 4 points, got {}", pts.len()),
            ));
        }
        let mut seg = [Point::ORIGIN; 4];
        for (k, (pv, slot)) in pts.iter().zip(seg.iter_mut()).enumerate() {
            *slot = point(pv, &format!("{sat}[{k}]"))?;
        }
        if let Some(&prev) = points.last() {
            let start = seg[0];
            let tol_x = ENDPOINT_TOLERANCE * prev.x.abs().max(1.0);
            let tol_y = ENDPOINT_TOLERANCE * prev.y.abs().max(1.0);
            if (start.x - prev.x).abs() > tol_x || (start.y - prev.y).abs() > tol_y {
                return Err(FormatError::field(
                    format!("{sat}[0]"),
                    format!(
                        "segment starts at ({}, {}) but beziers[{}] ends at ({}, {}); consecutive segments must share their endpoint",
                        start.x,
                        start.y,
                        j - 1,
                        prev.x,
                        prev.y
                    ),
                ));
            }
            points.extend_from_slice(&seg[1..]);
        } else {
            points.extend_from_slice(&seg);
        }
    }
    Ok(points)
}

fn point(v: &Value, at: &str) -> Result<Point, FormatError> {
    let a = v
        .as_array()
        .ok_or_else(|| FormatError::field(at, expected("a point [x, y]", v)))?;
    match a.as_slice() {
        [x, y] => Ok(Point::new(
            as_f64(x, &format!("{at}[0]"))?,
            as_f64(y, &format!("{at}[1]"))?,
        )),
        _ => Err(FormatError::field(
            at,
            format!("expected a point [x, y], got {} values", a.len()),
        )),
    }
}

fn texture(v: &Value, at: &str) -> Result<Texture, FormatError> {
    let obj = v
        .as_object()
        .ok_or_else(|| FormatError::field(at, expected("an object", v)))?;
    let rows = req_uint(obj, at, "rows", 1, u32::MAX as u64)? as usize;
    let cols = req_uint(obj, at, "cols", 1, u32::MAX as u64)? as usize;
    let lat = format!("{at}.logits");
    let lv = obj
        .get("logits")
        .ok_or_else(|| FormatError::field(&lat, "missing (required)"))?;
    let logits = num_array(lv, &lat)?;
    let want = rows.checked_mul(cols);
    if want != Some(logits.len()) {
        return Err(FormatError::field(
            lat,
            format!(
                "expected {} values ({rows}x{cols}, row-major), got {}",
                rows.saturating_mul(cols),
                logits.len()
            ),
        ));
    }
    let k = match opt(obj, "k") {
        Some(kv) => as_f64(kv, &format!("{at}.k"))?,
        None => 1.0,
    };
    let d = match opt(obj, "d") {
        Some(dv) => as_f64(dv, &format!("{at}.d"))?,
        None => 0.0,
    };
    Ok(Texture {
        rows,
        cols,
        logits,
        k,
        d,
    })
}

fn stroke_freeze(v: &Value, at: &str, n_points: usize) -> Result<Freeze, FormatError> {
    let obj = v
        .as_object()
        .ok_or_else(|| FormatError::field(at, expected("an object", v)))?;
    let mut f = Freeze {
        stroke: flag(obj, at, "stroke")?,
        points: flag(obj, at, "points")?,
        width: flag(obj, at, "width")?,
        texture: flag(obj, at, "texture")?,
        control_points: BTreeSet::new(),
    };
    if let Some(cv) = opt(obj, "control_points") {
        let cat = format!("{at}.control_points");
        let arr = cv
            .as_array()
            .ok_or_else(|| FormatError::field(&cat, expected("an array of indices", cv)))?;
        for (i, iv) in arr.iter().enumerate() {
            let iat = format!("{cat}[{i}]");
            let idx = as_uint(iv, &iat, 0, u64::MAX)?;
            match usize::try_from(idx) {
                Ok(idx) if idx < n_points => {
                    f.control_points.insert(idx);
                }
                _ => {
                    let msg = format!(
                        "index {idx} is past the last control point (the stroke has {n_points})"
                    );
                    return Err(FormatError::field(iat, msg));
                }
            }
        }
    }
    Ok(f)
}

fn drawing_freeze(v: &Value) -> Result<DrawingFreeze, FormatError> {
    let at = "freeze";
    let obj = v
        .as_object()
        .ok_or_else(|| FormatError::field(at, expected("an object", v)))?;
    Ok(DrawingFreeze {
        points: flag(obj, at, "points")?,
        width: flag(obj, at, "width")?,
        texture: flag(obj, at, "texture")?,
        levels: flag(obj, at, "levels")?,
        density: flag(obj, at, "density")?,
    })
}

// ---------------------------------------------------------------------------- value helpers

/// A field that is present and not `null`.
fn opt<'a>(obj: &'a Map<String, Value>, key: &str) -> Option<&'a Value> {
    obj.get(key).filter(|v| !v.is_null())
}

fn join(at: &str, key: &str) -> String {
    if at.is_empty() {
        key.to_string()
    } else {
        format!("{at}.{key}")
    }
}

fn flag(obj: &Map<String, Value>, at: &str, key: &str) -> Result<bool, FormatError> {
    match opt(obj, key) {
        Some(v) => as_bool(v, &join(at, key)),
        None => Ok(false),
    }
}

fn req_uint(
    obj: &Map<String, Value>,
    at: &str,
    key: &str,
    min: u64,
    max: u64,
) -> Result<u64, FormatError> {
    let path = join(at, key);
    let v = obj
        .get(key)
        .ok_or_else(|| FormatError::field(&path, "missing (required)"))?;
    as_uint(v, &path, min, max)
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// A value for an error message: scalars as written, containers by kind.
fn short(v: &Value) -> String {
    match v {
        Value::Array(_) | Value::Object(_) => kind(v).to_string(),
        Value::String(s) if s.chars().count() > 40 => {
            format!("\"{}...\"", s.chars().take(40).collect::<String>())
        }
        _ => v.to_string(),
    }
}

fn expected(what: &str, got: &Value) -> String {
    format!("expected {what}, got {}", kind(got))
}

fn as_f64(v: &Value, at: &str) -> Result<f64, FormatError> {
    v.as_f64()
        .filter(|x| x.is_finite())
        .ok_or_else(|| FormatError::field(at, expected("a number", v)))
}

fn as_bool(v: &Value, at: &str) -> Result<bool, FormatError> {
    v.as_bool()
        .ok_or_else(|| FormatError::field(at, expected("true or false", v)))
}

/// An integer in `[min, max]`; integral floats like `3.0` are accepted.
fn as_uint(v: &Value, at: &str, min: u64, max: u64) -> Result<u64, FormatError> {
    let n = match v.as_u64() {
        Some(n) => Some(n),
        None => v
            .as_f64()
            .filter(|x| x.fract() == 0.0 && *x >= 0.0 && *x <= u64::MAX as f64)
            .map(|x| x as u64),
    };
    let n = n.ok_or_else(|| {
        let what = if v.is_number() {
            format!("expected an integer >= {min}, got {}", short(v))
        } else {
            expected("an integer", v)
        };
        FormatError::field(at, what)
    })?;
    if n < min || n > max {
        return Err(FormatError::field(
            at,
            format!("expected an integer in {min}..={max}, got {n}"),
        ));
    }
    Ok(n)
}

fn num_array(v: &Value, at: &str) -> Result<Vec<f64>, FormatError> {
    let a = v
        .as_array()
        .ok_or_else(|| FormatError::field(at, expected("an array of numbers", v)))?;
    a.iter()
        .enumerate()
        .map(|(i, x)| as_f64(x, &format!("{at}[{i}]")))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Drawing {
        let mut d = Drawing::new(64, 48);
        let mut s = Stroke::new(
            7,
            vec![
                Point::new(0.1, 0.2),
                Point::new(10.0 / 3.0, 1e-7),
                Point::new(20.0, 30.000_000_000_000_004),
                Point::new(40.5, -2.25),
            ],
            2.5,
        );
        s.width = vec![1.0, 0.1 + 0.2, -0.7, 1e-300];
        s.texture = Texture {
            rows: 2,
            cols: 3,
            logits: vec![6.0, -1.5, 0.333, 1e10, -0.0, 2.0],
            k: 3.5,
            d: 0.125,
        };
        s.freeze.control_points.insert(3);
        s.freeze.width = true;
        d.strokes.push(s);
        d.ink = 0.1;
        d.paper = 0.95;
        d.density = 1.1;
        d.freeze.levels = true;
        d
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let d = sample();
        let text = to_json(&d);
        let back = from_json(&text).unwrap();
        assert_eq!(back, d);
        for (a, b) in back.strokes[0].points.iter().zip(&d.strokes[0].points) {
            assert_eq!(a.x.to_bits(), b.x.to_bits());
            assert_eq!(a.y.to_bits(), b.y.to_bits());
        }
        assert_eq!(to_json(&back), text);
    }

    #[test]
    fn random_bit_patterns_survive() {
        // Arbitrary finite doubles (subnormals, 17-digit values, huge exponents) must come back
        // with the same bits: this needs serde_json's `float_roundtrip` parser.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || loop {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let v = f64::from_bits(state);
            if v.is_finite() {
                return v;
            }
        };
        let mut d = Drawing::new(5, 5);
        for _ in 0..50 {
            let pts = (0..7).map(|_| Point::new(next(), next())).collect();
            let mut s = Stroke::new(0, pts, 1.0);
            s.width = (0..4).map(|_| next() * 1e-10).collect();
            s.texture = Texture {
                rows: 2,
                cols: 4,
                logits: (0..8).map(|_| next()).collect(),
                k: next(),
                d: next(),
            };
            d.push(s);
        }
        d.ink = next();
        let back = from_json(&to_json(&d)).unwrap();
        let bits = |d: &Drawing| -> Vec<u64> {
            let mut v = vec![d.ink.to_bits()];
            for s in &d.strokes {
                v.extend(s.points.iter().flat_map(|p| [p.x.to_bits(), p.y.to_bits()]));
                v.extend(s.width.iter().map(|x| x.to_bits()));
                v.extend(s.texture.logits.iter().map(|x| x.to_bits()));
                v.extend([s.texture.k.to_bits(), s.texture.d.to_bits()]);
            }
            v
        };
        assert_eq!(bits(&back), bits(&d));
    }

    #[test]
    fn output_is_valid_json_with_fixed_header() {
        let text = to_json(&sample());
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["format"], FORMAT_NAME);
        assert_eq!(v["version"], 1);
        assert_eq!(v["strokes"][0]["width_poly"][0], 2.0);
        assert!(text.starts_with("{\n  \"format\": \"linesplat-drawing\",\n  \"version\": 1,"));
        let empty = to_json(&Drawing::new(3, 4));
        assert_eq!(from_json(&empty).unwrap(), Drawing::new(3, 4));
    }

    #[test]
    fn edited_constant_width_wins_over_constant_poly() {
        let doc = r#"{"format":"linesplat-drawing","version":1,"width":10,"height":10,
            "strokes":[{"beziers":[[[0,0],[1,0],[2,0],[3,0]]],"width":5,"width_poly":[3,0]}]}"#;
        let d = from_json(doc).unwrap();
        assert_eq!(d.strokes[0].width, vec![2.5, 0.0]);
        let doc = doc.replace("[3,0]", "[3,1]");
        assert_eq!(from_json(&doc).unwrap().strokes[0].width, vec![1.5, 0.5]);
    }

    #[test]
    fn ids_are_kept_and_missing_ones_are_fresh() {
        let doc = r#"{"width":10,"height":10,"strokes":[
            {"beziers":[[[0,0],[1,0],[2,0],[3,0]]],"width":1},
            {"id":9,"beziers":[[[0,0],[1,0],[2,0],[3,0]]],"width":1},
            {"beziers":[[[0,0],[1,0],[2,0],[3,0]]],"width":1}]}"#;
        let ids: Vec<_> = from_json(doc)
            .unwrap()
            .strokes
            .iter()
            .map(|s| s.id)
            .collect();
        assert_eq!(ids, vec![10, 9, 11]);
        let dup = doc.replace(r#"{"beziers"#, r#"{"id":9,"beziers"#);
        let e = from_json(&dup).unwrap_err().to_string();
        assert!(
            e.contains("strokes[1].id") && e.contains("strokes[0]"),
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_field() {
        let base = r#"{"width":10,"height":10,"strokes":[{"beziers":[[[0,0],[1,0],[2,0],[3,0]]],"width":1}]}"#;
        let cases = [
            (
                base.replace("[3,0]]]", "[3,0],[4,0]]]"),
                "strokes[0].beziers[0]: expected 4 points, got 5",
            ),
            (
                base.replace("\"width\":10", "\"width\":0"),
                "width: expected an integer in 1",
            ),
            (
                base.replace("[2,0]", "[2,\"a\"]"),
                "strokes[0].beziers[0][2][1]: expected a number, got a string",
            ),
            (
                base.replace("[2,0]", "[2]"),
                "strokes[0].beziers[0][2]: expected a point [x, y], got 1 values",
            ),
            (
                base.replace(",\"width\":1}", "}"),
                "strokes[0].width: missing",
            ),
            (
                base.replace(",\"width\":1}", ",\"width\":-3}"),
                "strokes[0].width: a stroke's full width must be at least 0 px, got -3",
            ),
            (
                base.replace("{\"width\"", "{\"version\":3,\"width\""),
                "unsupported drawing format version 3",
            ),
            (
                base.replace("{\"width\"", "{\"format\":\"x\",\"width\""),
                "format: expected \"linesplat-drawing\"",
            ),
            (
                base.replace("\"strokes\":[", "\"density\":-1,\"strokes\":["),
                "density: must be within [0.25, 4], got -1",
            ),
            (
                // Gaussians hundreds of pixels wide: a render would take minutes.
                base.replace("\"strokes\":[", "\"density\":0.001,\"strokes\":["),
                "density: must be within [0.25, 4], got 0.001",
            ),
            (
                base.replace("\"strokes\":[", "\"density\":1e300,\"strokes\":["),
                "density: must be within [0.25, 4]",
            ),
            ("[1]".to_string(), "(document): expected an object"),
            ("{\"width\":".to_string(), "JSON syntax error at line 1"),
        ];
        for (doc, want) in cases {
            let e = from_json(&doc).unwrap_err().to_string();
            assert!(e.contains(want), "{e:?} does not contain {want:?}");
        }
    }
}
