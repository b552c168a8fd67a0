//! Learned affinity cues of the initialisation (paper section 3.1, eqs. 1-3): per-pixel maps
//! from a depth model and from ViT patch features, and the silhouette score that turns them into
//! a pair affinity at a junction.
//!
//! This module owns the model-independent half: [`CueMap`] (a grid of vectors covering the whole
//! image), [`LearnedMaps`] (the depth and feature maps of one drawing), the [`CueModels`] trait
//! that produces them (implemented over ONNX Runtime in `learned_onnx`, feature `onnx`), the
//! silhouette score ([`silhouette`], Rousseeuw 1987, Euclidean distances) and eq. 3
//! ([`learned_affinity`]). The partition samples the maps at the skeleton pixels of the k-hop
//! neighbourhoods on either side of a junction (the first `k` px of each branch past the junction
//! blob) and scores each pair of branches with `A = (1 - λz Sz - λf Sf) / 2`; the weights are
//! taken relative to the cues present (`λ / Σλ` over the configured models), so one model alone
//! spans the full range [0, 1]. A pair whose learned affinity is below τ is never a passage.
//!
//! Limits: a map is sampled bilinearly on its own grid stretched over the image (the model's
//! input is the image resized without padding), so features coarser than the neighbourhoods
//! (a 16×16 ViT grid on a large image) give the same vectors on both sides and a neutral score
//! (S = 0, A = 1/2) that leaves the decision to the geometric cues.

use crate::engine::render::GrayImage;
use kurbo::Point;

/// A grid of `channels`-vectors covering the whole image (cell `(x, y)` centred at
/// `((x + 0.5) W / width, (y + 0.5) H / height)` in image coordinates). Channel-last layout.
#[derive(Clone, Debug, PartialEq)]
pub struct CueMap {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    /// `width * height * channels` values, row-major, channels innermost.
    pub data: Vec<f32>,
}

impl CueMap {
    /// A map from a channels-first tensor `[channels, height, width]` (the layout of a
    /// `[1, C, h, w]` model output). `None` when the lengths disagree.
    pub fn from_chw(channels: usize, height: usize, width: usize, chw: &[f32]) -> Option<Self> {
        let n = channels.checked_mul(height)?.checked_mul(width)?;
        if n == 0 || chw.len() != n {
            return None;
        }
        let mut data = vec![0.0f32; n];
        for c in 0..channels {
            for i in 0..height * width {
                data[i * channels + c] = chw[c * height * width + i];
            }
        }
        Some(CueMap {
            width,
            height,
            channels,
            data,
        })
    }

    /// The vector at image point `p` of an image `img_w × img_h`, bilinear between cell
    /// centres (clamped at the border), appended to `out`. Non-finite values read as 0.
    pub fn sample_into(&self, p: Point, img_w: u32, img_h: u32, out: &mut Vec<f32>) {
        let cells = self.width.checked_mul(self.height);
        let needed = cells.and_then(|n| n.checked_mul(self.channels));
        if self.width == 0 || self.height == 0 || needed.is_none_or(|n| self.data.len() < n) {
            // A map built by hand with inconsistent fields: neutral zeros, never a panic.
            out.extend(std::iter::repeat_n(0.0, self.channels));
            return;
        }
        let axis = |v: f64, img: u32, cells: usize| -> (usize, usize, f32) {
            let f = (v * cells as f64 / img.max(1) as f64 - 0.5).clamp(0.0, (cells - 1) as f64);
            let f = if f.is_finite() { f } else { 0.0 };
            let i0 = (f.floor() as usize).min(cells - 1);
            (i0, (i0 + 1).min(cells - 1), (f - i0 as f64) as f32)
        };
        let (x0, x1, fx) = axis(p.x, img_w, self.width);
        let (y0, y1, fy) = axis(p.y, img_h, self.height);
        let at = |x: usize, y: usize, c: usize| {
            let v = self.data[(y * self.width + x) * self.channels + c];
            if v.is_finite() {
                v
            } else {
                0.0
            }
        };
        for c in 0..self.channels {
            let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
            let bottom = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
            out.push(top * (1.0 - fy) + bottom * fy);
        }
    }
}

/// The learned maps of one drawing: what the configured models produced.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LearnedMaps {
    /// Depth (one channel), when a depth model is configured.
    pub depth: Option<CueMap>,
    /// Patch features (C channels), when a feature model is configured.
    pub features: Option<CueMap>,
    /// Size of the image the maps cover.
    pub image_width: u32,
    pub image_height: u32,
}

impl LearnedMaps {
    /// The cue names these maps add to `"geometric"`, for [`super::InitReport::cues`].
    pub fn cue_names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.depth.is_some() {
            v.push("depth");
        }
        if self.features.is_some() {
            v.push("features");
        }
        v
    }
}

/// Why learned cues could not be had. Every message names the model or library concerned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LearnedError {
    /// No runtime library was configured.
    #[error(
        "no ONNX Runtime library configured: set ORT_DYLIB_PATH or pass --ort-library PATH \
         (the PyPI wheel `onnxruntime` ships onnxruntime/capi/libonnxruntime.so.*)"
    )]
    NoLibrary,
    /// The runtime library could not be loaded.
    #[error("ONNX Runtime library {path}: {message}")]
    Library { path: String, message: String },
    /// A model file could not be opened or parsed.
    #[error("{role} model {path}: {message}")]
    Model {
        role: &'static str,
        path: String,
        message: String,
    },
    /// A model's input or output does not have a shape we can use.
    #[error("{0}")]
    Shape(Box<ShapeMismatch>),
    /// Running a model failed.
    #[error("{role} model {path}: inference failed: {message}")]
    Run {
        role: &'static str,
        path: String,
        message: String,
    },
    /// This build has no ONNX support.
    #[error("learned cues need the `onnx` feature, which this build of linesplat lacks")]
    Unsupported,
}

/// A model tensor whose shape or element type does not fit (see [`LearnedError::Shape`]).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{role} model {path}: {what} '{name}' has shape {shape} ({dtype}); expected {expected}")]
pub struct ShapeMismatch {
    /// `"depth"` or `"feature"`.
    pub role: &'static str,
    /// The model file.
    pub path: String,
    /// `"input"` or `"output"`.
    pub what: &'static str,
    /// The tensor's name in the model.
    pub name: String,
    /// Its shape, `?` for dynamic dimensions.
    pub shape: String,
    pub dtype: String,
    /// What would fit.
    pub expected: String,
}

/// Something that turns a drawing into learned maps (the ONNX models, or a test double).
pub trait CueModels: Send + Sync + std::fmt::Debug {
    /// The maps for this image.
    fn maps(&self, img: &GrayImage) -> Result<LearnedMaps, LearnedError>;
}

/// Mean silhouette score (Rousseeuw 1987) of two sets of `dim`-vectors (`a` and `b` are flat,
/// `dim` values per vector), Euclidean distance. In [-1, 1]: near 1 for well-separated sets,
/// near -1 for mixed ones; 0 when either set is empty, `dim` is 0, or all vectors are equal.
/// A point alone in its set scores 0 (sklearn's convention).
pub fn silhouette(a: &[f32], b: &[f32], dim: usize) -> f64 {
    if dim == 0 || a.len() < dim || b.len() < dim {
        return 0.0;
    }
    let (na, nb) = (a.len() / dim, b.len() / dim);
    fn point(s: &[f32], dim: usize, i: usize) -> &[f32] {
        &s[i * dim..(i + 1) * dim]
    }
    let dist = |p: &[f32], q: &[f32]| -> f64 {
        p.iter()
            .zip(q)
            .map(|(x, y)| {
                let d = *x as f64 - *y as f64;
                d * d
            })
            .sum::<f64>()
            .sqrt()
    };
    let mut total = 0.0;
    for (own, n_own, other, n_other) in [(a, na, b, nb), (b, nb, a, na)] {
        for i in 0..n_own {
            if n_own < 2 {
                continue;
            }
            let p = point(own, dim, i);
            let intra: f64 = (0..n_own)
                .filter(|&j| j != i)
                .map(|j| dist(p, point(own, dim, j)))
                .sum::<f64>()
                / (n_own - 1) as f64;
            let inter: f64 = (0..n_other)
                .map(|j| dist(p, point(other, dim, j)))
                .sum::<f64>()
                / n_other as f64;
            let m = intra.max(inter);
            if m > 0.0 && m.is_finite() {
                total += (inter - intra) / m;
            }
        }
    }
    total / (na + nb) as f64
}

/// Eq. 3 with the weights taken relative to the cues present: `sz` / `sf` are the silhouette
/// scores of the depth and feature cues (`None` where that model is absent). `None` when no
/// learned cue is present (or both weights are 0). In [0, 1].
pub fn learned_affinity(
    sz: Option<f64>,
    sf: Option<f64>,
    lambda_z: f64,
    lambda_f: f64,
) -> Option<f64> {
    let wz = if sz.is_some() { lambda_z.max(0.0) } else { 0.0 };
    let wf = if sf.is_some() { lambda_f.max(0.0) } else { 0.0 };
    let sum = wz + wf;
    if sum <= 0.0 || !sum.is_finite() {
        return None;
    }
    let s = (wz * sz.unwrap_or(0.0) + wf * sf.unwrap_or(0.0)) / sum;
    Some(((1.0 - s) / 2.0).clamp(0.0, 1.0))
}

/// Samples `map` at `points` into one flat vector list (`map.channels` values per point).
pub fn sample_points(map: &CueMap, points: &[Point], img_w: u32, img_h: u32) -> Vec<f32> {
    let mut out = Vec::with_capacity(points.len() * map.channels);
    for &p in points {
        map.sample_into(p, img_w, img_h, &mut out);
    }
    out
}

/// The learned affinity of a pair of branches whose k-hop neighbourhoods are `side_a` and
/// `side_b` (image points), under `maps`; `None` without learned maps.
pub fn pair_affinity(
    maps: &LearnedMaps,
    side_a: &[Point],
    side_b: &[Point],
    lambda_z: f64,
    lambda_f: f64,
) -> Option<f64> {
    let (w, h) = (maps.image_width, maps.image_height);
    let score = |m: &CueMap| {
        silhouette(
            &sample_points(m, side_a, w, h),
            &sample_points(m, side_b, w, h),
            m.channels,
        )
    };
    let sz = maps.depth.as_ref().map(score);
    let sf = maps.features.as_ref().map(score);
    learned_affinity(sz, sf, lambda_z, lambda_f)
}

/// Maps computed beforehand (a cache, a test) serve as models: returned as they are, sized to the
/// image they are asked for.
impl CueModels for LearnedMaps {
    fn maps(&self, img: &GrayImage) -> Result<LearnedMaps, LearnedError> {
        let mut m = self.clone();
        m.image_width = img.width;
        m.image_height = img.height;
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silhouette_separated_mixed_and_equal_sets() {
        // Two tight clusters far apart: close to 1.
        let a = [0.0, 0.1, 0.2];
        let b = [10.0, 10.1, 10.2];
        let s = silhouette(&a, &b, 1);
        assert!(s > 0.95, "{s}");
        // Interleaved sets: negative.
        let a = [0.0, 2.0, 4.0];
        let b = [1.0, 3.0, 5.0];
        assert!(silhouette(&a, &b, 1) < 0.1);
        let a = [0.0, 10.0, 0.0, 10.0];
        let b = [0.1, 9.9, 9.9, 0.1];
        assert!(silhouette(&a, &b, 1) < 0.0);
        // All equal: 0.
        assert_eq!(silhouette(&[1.0; 6], &[1.0; 6], 2), 0.0);
        // Empty: 0.
        assert_eq!(silhouette(&[], &[1.0], 1), 0.0);
    }

    #[test]
    fn silhouette_matches_a_hand_computation() {
        // a = {0, 1}, b = {4}: for 0: a=1, b=4 -> 0.75; for 1: a=1, b=3 -> 2/3; 4 alone -> 0.
        let s = silhouette(&[0.0, 1.0], &[4.0], 1);
        assert!((s - (0.75 + 2.0 / 3.0) / 3.0).abs() < 1e-12, "{s}");
    }

    #[test]
    fn eq3_weights_are_relative_to_the_cues_present() {
        assert_eq!(learned_affinity(None, None, 0.7, 0.3), None);
        // Features alone span [0, 1].
        assert_eq!(learned_affinity(None, Some(1.0), 0.7, 0.3), Some(0.0));
        assert_eq!(learned_affinity(None, Some(-1.0), 0.7, 0.3), Some(1.0));
        assert_eq!(learned_affinity(Some(0.0), None, 0.7, 0.3), Some(0.5));
        // Both: the paper's eq. 3.
        let a = learned_affinity(Some(0.5), Some(-0.2), 0.7, 0.3).unwrap();
        assert!((a - (1.0 - 0.7 * 0.5 + 0.3 * 0.2) / 2.0).abs() < 1e-12);
        assert_eq!(learned_affinity(Some(1.0), None, 0.0, 0.3), None);
    }

    #[test]
    fn map_layout_and_bilinear_sampling() {
        // 2 channels on a 2x1 grid, channels first: c0 = [0, 1], c1 = [5, 7].
        let m = CueMap::from_chw(2, 1, 2, &[0.0, 1.0, 5.0, 7.0]).unwrap();
        assert_eq!(m.data, vec![0.0, 5.0, 1.0, 7.0]);
        let mut out = Vec::new();
        // Image 20 px wide: cell centres at x = 5 and 15; x = 10 is half way.
        m.sample_into(Point::new(10.0, 3.0), 20, 10, &mut out);
        assert_eq!(out, vec![0.5, 6.0]);
        out.clear();
        m.sample_into(Point::new(-4.0, 3.0), 20, 10, &mut out);
        assert_eq!(out, vec![0.0, 5.0]);
        assert!(CueMap::from_chw(2, 2, 2, &[0.0; 3]).is_none());
        // Inconsistent fields set by hand: zeros, no panic.
        let broken = CueMap {
            width: 0,
            height: 3,
            channels: 2,
            data: vec![],
        };
        out.clear();
        broken.sample_into(Point::new(1.0, 1.0), 10, 10, &mut out);
        assert_eq!(out, vec![0.0, 0.0]);
    }

    #[test]
    fn pair_affinity_cuts_where_the_features_differ() {
        // A feature that is the x coordinate: left and right halves are well separated.
        let chw: Vec<f32> = (0..8 * 8).map(|i| (i % 8) as f32).collect();
        let maps = LearnedMaps {
            depth: None,
            features: CueMap::from_chw(1, 8, 8, &chw),
            image_width: 64,
            image_height: 64,
        };
        let left: Vec<Point> = (0..10).map(|i| Point::new(10.0 + i as f64, 32.0)).collect();
        let right: Vec<Point> = (0..10).map(|i| Point::new(44.0 + i as f64, 32.0)).collect();
        let up: Vec<Point> = (0..10).map(|i| Point::new(32.0, 10.0 + i as f64)).collect();
        let down: Vec<Point> = (0..10).map(|i| Point::new(32.0, 44.0 + i as f64)).collect();
        let lr = pair_affinity(&maps, &left, &right, 0.7, 0.3).unwrap();
        let ud = pair_affinity(&maps, &up, &down, 0.7, 0.3).unwrap();
        assert!(lr < 0.2, "{lr}");
        assert!((ud - 0.5).abs() < 1e-9, "{ud}");
        assert_eq!(maps.cue_names(), vec!["features"]);
    }
}
