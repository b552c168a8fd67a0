//! `linesplat-clip` v1: a [`Clip`] as JSON. Fields (docs/format.md, schema/clip-v1.schema.json):
//! `format`, `version`, `fps` (number or null), `frames` (`name`, `time` in seconds),
//! `drawing` (the base drawing, a `linesplat-drawing` v1 document) and `tracks` (one per base
//! stroke, in its order: `id`, `displacement` per frame per control point `[dx, dy]`,
//! `visibility` per frame per segment in [0, 1]).
//!
//! Limits: the whole clip is held in memory; unknown fields are ignored; errors name the
//! field's path.

use super::{Clip, ClipFrame, Track};
use crate::engine::export::{self, FormatError};
use kurbo::Vec2;
use serde_json::{json, Value};

/// Value of the top-level `format` field.
pub const CLIP_FORMAT_NAME: &str = "linesplat-clip";
/// The version this module writes and reads.
pub const CLIP_FORMAT_VERSION: u64 = 1;

/// The clip as JSON v1.
pub fn to_json(c: &Clip) -> String {
    let drawing: Value = serde_json::from_str(&export::to_json(&c.drawing)).unwrap_or(Value::Null);
    let tracks: Vec<Value> = c
        .tracks
        .iter()
        .map(|t| {
            json!({
                "id": t.id,
                "displacement": t.displacement.iter().map(|f| f.iter().map(|v| [v.x, v.y]).collect::<Vec<_>>()).collect::<Vec<_>>(),
                "visibility": t.visibility,
            })
        })
        .collect();
    let v = json!({
        "format": CLIP_FORMAT_NAME,
        "version": CLIP_FORMAT_VERSION,
        "fps": c.fps,
        "frames": c.frames.iter().map(|f| json!({"name": f.name, "time": f.time})).collect::<Vec<_>>(),
        "drawing": drawing,
        "tracks": tracks,
    });
    let mut s = serde_json::to_string_pretty(&v).unwrap_or_default();
    s.push('\n');
    s
}

/// Why a clip document was refused.
#[derive(Debug, thiserror::Error)]
pub enum ClipFormatError {
    #[error("not JSON: {0}")]
    Syntax(String),
    #[error("{path}: {message}")]
    Field { path: String, message: String },
    #[error("drawing: {0}")]
    Drawing(#[from] FormatError),
    #[error("{0}")]
    Invalid(String),
}

fn field(path: impl Into<String>, message: impl Into<String>) -> ClipFormatError {
    ClipFormatError::Field {
        path: path.into(),
        message: message.into(),
    }
}

fn num(v: &Value, path: &str) -> Result<f64, ClipFormatError> {
    v.as_f64()
        .filter(|x| x.is_finite())
        .ok_or_else(|| field(path, "expected a finite number"))
}

fn arr<'a>(v: &'a Value, path: &str) -> Result<&'a Vec<Value>, ClipFormatError> {
    v.as_array().ok_or_else(|| field(path, "expected an array"))
}

/// Reads a clip written by [`to_json`] (or by hand), checking it ([`Clip::validate`]).
pub fn from_json(text: &str) -> Result<Clip, ClipFormatError> {
    let root: Value =
        serde_json::from_str(text).map_err(|e| ClipFormatError::Syntax(e.to_string()))?;
    if root["format"] != CLIP_FORMAT_NAME {
        return Err(field(
            "format",
            format!("expected \"{CLIP_FORMAT_NAME}\" (is this a clip?)"),
        ));
    }
    if root["version"] != CLIP_FORMAT_VERSION {
        return Err(field(
            "version",
            format!("this linesplat reads version {CLIP_FORMAT_VERSION}"),
        ));
    }
    let fps = match &root["fps"] {
        Value::Null => None,
        v => Some(num(v, "fps")?).filter(|f| *f > 0.0),
    };
    let mut frames = Vec::new();
    for (i, f) in arr(&root["frames"], "frames")?.iter().enumerate() {
        let name = f["name"]
            .as_str()
            .ok_or_else(|| field(format!("frames[{i}].name"), "expected a string"))?;
        frames.push(ClipFrame {
            name: name.to_string(),
            time: num(&f["time"], &format!("frames[{i}].time"))?,
        });
    }
    let drawing = export::json::drawing_from_value(&root["drawing"])?;
    let mut tracks = Vec::new();
    for (i, t) in arr(&root["tracks"], "tracks")?.iter().enumerate() {
        let p = format!("tracks[{i}]");
        let id = t["id"]
            .as_u64()
            .ok_or_else(|| field(format!("{p}.id"), "expected a stroke id"))?;
        let mut displacement = Vec::new();
        for (f, fr) in arr(&t["displacement"], &format!("{p}.displacement"))?
            .iter()
            .enumerate()
        {
            let mut pts = Vec::new();
            for (k, d) in arr(fr, &format!("{p}.displacement[{f}]"))?
                .iter()
                .enumerate()
            {
                let q = format!("{p}.displacement[{f}][{k}]");
                let xy = arr(d, &q)?;
                if xy.len() != 2 {
                    return Err(field(q, "expected [dx, dy]"));
                }
                pts.push(Vec2::new(num(&xy[0], &q)?, num(&xy[1], &q)?));
            }
            displacement.push(pts);
        }
        let mut visibility = Vec::new();
        for (f, fr) in arr(&t["visibility"], &format!("{p}.visibility"))?
            .iter()
            .enumerate()
        {
            let q = format!("{p}.visibility[{f}]");
            visibility.push(
                arr(fr, &q)?
                    .iter()
                    .map(|v| num(v, &q))
                    .collect::<Result<Vec<_>, _>>()?,
            );
        }
        tracks.push(Track {
            id,
            displacement,
            visibility,
        });
    }
    let clip = Clip {
        drawing,
        frames,
        fps,
        tracks,
    };
    clip.validate().map_err(ClipFormatError::Invalid)?;
    Ok(clip)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::{Drawing, Stroke};
    use kurbo::Point;

    pub fn two_frames() -> Clip {
        let mut d = Drawing::new(32, 32);
        let pts = vec![
            Point::new(2.0, 2.0),
            Point::new(10.0, 2.0),
            Point::new(20.0, 2.0),
            Point::new(30.0, 2.0),
        ];
        d.push(Stroke::new(0, pts.clone(), 2.0));
        d.push(Stroke::new(0, pts, 3.0));
        let ids: Vec<u64> = d.strokes.iter().map(|s| s.id).collect();
        Clip {
            drawing: d,
            frames: vec![
                ClipFrame {
                    name: "a".into(),
                    time: 0.0,
                },
                ClipFrame {
                    name: "b".into(),
                    time: 0.1,
                },
            ],
            fps: Some(10.0),
            tracks: ids
                .iter()
                .enumerate()
                .map(|(k, &id)| Track {
                    id,
                    displacement: vec![vec![Vec2::ZERO; 4], vec![Vec2::new(0.25, 5.0); 4]],
                    visibility: vec![vec![1.0], vec![if k == 0 { 1.0 } else { 0.0 }]],
                })
                .collect(),
        }
    }

    #[test]
    fn a_clip_reads_back_as_written_and_its_frames_move_and_hide() {
        let c = two_frames();
        let back = from_json(&to_json(&c)).unwrap();
        assert_eq!(back, c);
        let f1 = c.frame(1);
        assert_eq!(f1.strokes.len(), 1, "the hidden stroke is left out");
        assert_eq!(f1.strokes[0].id, c.drawing.strokes[0].id);
        assert_eq!(f1.strokes[0].points[0], Point::new(2.25, 7.0));
        assert_eq!(c.frame(0).strokes.len(), 2);
    }

    #[test]
    fn bad_clips_name_the_field() {
        let c = two_frames();
        let mut v: Value = serde_json::from_str(&to_json(&c)).unwrap();
        v["tracks"][1]["displacement"][1][2] = json!([1.0]);
        let e = from_json(&v.to_string()).unwrap_err();
        assert!(
            e.to_string().contains("tracks[1].displacement[1][2]"),
            "{e}"
        );
        let mut v: Value = serde_json::from_str(&to_json(&c)).unwrap();
        v["tracks"][0]["visibility"][0] = json!([1.0, 1.0]);
        let e = from_json(&v.to_string()).unwrap_err();
        assert!(
            e.to_string().contains("2 visibilities for 1 segments"),
            "{e}"
        );
        let e = from_json(&export::to_json(&c.drawing)).unwrap_err();
        assert!(e.to_string().contains("is this a clip"), "{e}");
        assert!(from_json("{").is_err());
    }
}
