//! Clips: one drawing of strokes with stable ids that moves through the frames of a short
//! line-art animation (paper §4, eqs. 12-14). A [`Clip`] is the base drawing, and per frame a
//! displacement of every control point of every stroke and a visibility per Bézier segment;
//! frame `f` is the base moved by its displacements, with the strokes that are hidden there
//! left out ([`Clip::frame`]). Edits to the base drawing follow to every frame.
//!
//! Modules: [`frames`] (decoding a clip's frames, with its limits), [`track`] (carrying strokes
//! from frame to frame), [`sequence`] (fitting a clip), [`format`] (the `linesplat-clip` v1
//! JSON) and [`svg`] (the animated SVG).
//!
//! Limits: visibility is decided per stroke (every segment of a stroke shares it) and is 0 or
//! 1; the joint fit of all frames under one loss (eq. 14) and adaptive keyframes chosen by the
//! highest error (§4) are not built: [`sequence`] fits frame after frame, see its doc.

pub mod format;
pub mod frames;
pub mod sequence;
pub mod svg;
pub mod track;

use crate::engine::stroke::{Drawing, StrokeId};
use kurbo::{Point, Vec2};

/// One frame of a clip.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipFrame {
    /// The input frame's file stem, or `frame_00000`... for a video or animated file.
    pub name: String,
    /// Seconds from the start.
    pub time: f64,
}

/// The motion of one stroke of the base drawing over the clip.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub id: StrokeId,
    /// Per frame, the displacement of each control point from the base drawing.
    pub displacement: Vec<Vec<Vec2>>,
    /// Per frame, the visibility of each Bézier segment, in [0, 1] (the texture's opacity is
    /// multiplied by it; a stroke whose segments are all below 0.5 is hidden in that frame).
    pub visibility: Vec<Vec<f64>>,
}

/// A fitted clip.
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    pub drawing: Drawing,
    pub frames: Vec<ClipFrame>,
    /// Frames per second, where the input has a rate.
    pub fps: Option<f64>,
    /// One per stroke of `drawing`, in its order.
    pub tracks: Vec<Track>,
}

impl Clip {
    /// Whether stroke `k` of the base drawing shows in frame `f`.
    pub fn visible(&self, k: usize, f: usize) -> bool {
        self.tracks[k].visibility[f].iter().any(|&v| v >= 0.5)
    }

    /// Frame `f`: the base drawing moved by the frame's displacements, without its hidden
    /// strokes. Stroke ids are the base drawing's.
    pub fn frame(&self, f: usize) -> Drawing {
        let mut d = self.drawing.clone();
        let mut keep = Vec::with_capacity(d.strokes.len());
        for (k, mut s) in d.strokes.drain(..).enumerate() {
            if !self.visible(k, f) {
                continue;
            }
            for (p, dv) in s.points.iter_mut().zip(&self.tracks[k].displacement[f]) {
                *p += *dv;
            }
            keep.push(s);
        }
        d.strokes = keep;
        d
    }

    /// Control points of stroke `k` in frame `f`, hidden or not.
    pub fn points_at(&self, k: usize, f: usize) -> Vec<Point> {
        self.drawing.strokes[k]
            .points
            .iter()
            .zip(&self.tracks[k].displacement[f])
            .map(|(p, d)| *p + *d)
            .collect()
    }

    /// Checks that every track matches its stroke and the frame count.
    pub fn validate(&self) -> Result<(), String> {
        self.drawing.validate()?;
        if self.frames.is_empty() {
            return Err("the clip has no frames".into());
        }
        if self.tracks.len() != self.drawing.strokes.len() {
            return Err(format!(
                "{} tracks for {} strokes",
                self.tracks.len(),
                self.drawing.strokes.len()
            ));
        }
        let n = self.frames.len();
        for (t, s) in self.tracks.iter().zip(&self.drawing.strokes) {
            if t.id != s.id {
                return Err(format!("track {} is not stroke {}'s", t.id, s.id));
            }
            if t.displacement.len() != n || t.visibility.len() != n {
                return Err(format!("track {}: not one entry per frame ({n})", t.id));
            }
            for (f, (d, v)) in t.displacement.iter().zip(&t.visibility).enumerate() {
                if d.len() != s.points.len() {
                    return Err(format!(
                        "track {} frame {f}: {} displacements for {} control points",
                        t.id,
                        d.len(),
                        s.points.len()
                    ));
                }
                if v.len() != s.segment_count() {
                    return Err(format!(
                        "track {} frame {f}: {} visibilities for {} segments",
                        t.id,
                        v.len(),
                        s.segment_count()
                    ));
                }
                if d.iter().any(|v| !v.x.is_finite() || !v.y.is_finite())
                    || v.iter().any(|v| !(0.0..=1.0).contains(v))
                {
                    return Err(format!("track {} frame {f}: a value out of range", t.id));
                }
            }
        }
        Ok(())
    }
}
