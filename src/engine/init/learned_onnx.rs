//! The learned cues' models over ONNX Runtime (feature `onnx`): loads a depth model and/or a
//! feature model (ViT patch features) from configured paths and runs them on a drawing,
//! producing the [`LearnedMaps`] that the partition scores with eqs. 1-3 ([`super::learned`]).
//!
//! The runtime is opened at run time (`ort` with `load-dynamic`) from `--ort-library` or
//! `ORT_DYLIB_PATH`, always before any other ONNX Runtime call, so a missing or broken library is
//! an error naming it, not a panic; nothing is downloaded. A model takes one float input
//! `[1 | N, 1 | 3, H, W]` (dynamic dimensions become 1, 3 and [`OnnxConfig::input_size`]); the
//! grey drawing is resized to `H × W` (no padding: the output grid is stretched back over the
//! image) and normalised per channel with `mean`/`std` (ImageNet by default, on values in
//! [0, 1]). The used output (the only one, or the one named in the configuration) is
//! `[1, C, h, w]` or `[1, h, w]`; a depth output has one channel. Shapes are checked when the
//! model is loaded (the declared ones) and again on each run (the actual ones); a mismatch is a
//! [`LearnedError::Shape`] naming the model, the tensor and both shapes.
//!
//! Limits: CPU execution provider only; one image per run (batch 1); sessions are shared behind
//! a mutex, so concurrent jobs run the models one at a time. The first library loaded stays
//! loaded for the life of the process (ONNX Runtime cannot be unloaded): asking for a different
//! one later is an error.

use super::learned::{CueMap, CueModels, LearnedError, LearnedMaps, ShapeMismatch};
use crate::engine::render::GrayImage;
use ort::session::Session;
use ort::value::{Tensor, TensorElementType, ValueType};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Where the models and the runtime are, and how inputs are prepared.
#[derive(Clone, Debug, PartialEq)]
pub struct OnnxConfig {
    /// ViT patch-feature model (`[1, C, h, w]` output).
    pub feature_model: Option<PathBuf>,
    /// Name of the feature model's output to use (required when it has several).
    pub feature_output: Option<String>,
    /// Depth model (`[1, 1, h, w]` or `[1, h, w]` output).
    pub depth_model: Option<PathBuf>,
    /// Name of the depth model's output to use (required when it has several).
    pub depth_output: Option<String>,
    /// The ONNX Runtime shared library; `None`: the `ORT_DYLIB_PATH` environment variable.
    pub ort_library: Option<PathBuf>,
    /// Side of the square input where a model's input height/width is dynamic.
    pub input_size: usize,
    /// Per-channel normalisation `(v - mean) / std` of grey values in [0, 1].
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Default for OnnxConfig {
    fn default() -> Self {
        OnnxConfig {
            feature_model: None,
            feature_output: None,
            depth_model: None,
            depth_output: None,
            ort_library: None,
            input_size: 224,
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
        }
    }
}

impl OnnxConfig {
    /// Whether any model is configured.
    pub fn any_model(&self) -> bool {
        self.feature_model.is_some() || self.depth_model.is_some()
    }
}

/// The runtime library to open: `explicit`, else `ORT_DYLIB_PATH`.
pub fn library_path(explicit: Option<&Path>) -> Result<PathBuf, LearnedError> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    match std::env::var_os("ORT_DYLIB_PATH") {
        Some(v) if !v.is_empty() => Ok(PathBuf::from(v)),
        _ => Err(LearnedError::NoLibrary),
    }
}

/// Opens the ONNX Runtime library at `path` (once per process; see the module doc).
pub fn load_library(path: &Path) -> Result<(), LearnedError> {
    let err = |message: String| LearnedError::Library {
        path: path.display().to_string(),
        message,
    };
    if !path.is_file() {
        return Err(err("no such file".into()));
    }
    // ort resolves relative paths against the executable's folder; hand it an absolute one.
    let abs = std::path::absolute(path).map_err(|e| err(e.to_string()))?;
    let canon = abs.canonicalize().unwrap_or_else(|_| abs.clone());
    let mut loaded = LOADED
        .lock()
        .map_err(|_| err("an earlier load attempt failed".into()))?;
    if let Some(prev) = loaded.as_ref() {
        return if *prev == canon {
            Ok(())
        } else {
            Err(err(format!(
                "ONNX Runtime is already loaded from {} in this process (one library per process)",
                prev.display()
            )))
        };
    }
    let builder = ort::init_from(&abs).map_err(|e| err(e.to_string()))?;
    // `false` only means an environment exists already, which is as good.
    let _ = builder.with_name("linesplat").commit();
    *loaded = Some(canon);
    Ok(())
}

/// The library this process loaded (ort keeps the first one for the life of the process).
static LOADED: Mutex<Option<PathBuf>> = Mutex::new(None);

fn dims_str(shape: &[i64]) -> String {
    let d: Vec<String> = shape
        .iter()
        .map(|&v| {
            if v < 0 {
                "?".to_string()
            } else {
                v.to_string()
            }
        })
        .collect();
    format!("[{}]", d.join(", "))
}

fn dtype_str(t: &ValueType) -> String {
    match t.tensor_type() {
        Some(e) => format!("{e}"),
        None => format!("{t}"),
    }
}

/// A model input's (channels, height, width).
pub type InputShape = (usize, usize, usize);

/// One loaded model.
#[derive(Debug)]
struct Model {
    role: &'static str,
    path: String,
    session: Mutex<Session>,
    input_name: String,
    /// Channels, height, width of the input.
    input: (usize, usize, usize),
    output_name: String,
    /// Required channel count of the output (1 for depth).
    channels: Option<usize>,
    mean: [f32; 3],
    std: [f32; 3],
}

impl Model {
    fn load(
        role: &'static str,
        path: &Path,
        output: Option<&str>,
        channels: Option<usize>,
        cfg: &OnnxConfig,
    ) -> Result<Self, LearnedError> {
        let spath = path.display().to_string();
        let model_err = |message: String| LearnedError::Model {
            role,
            path: spath.clone(),
            message,
        };
        if !path.is_file() {
            return Err(model_err("no such file".into()));
        }
        let session = Session::builder()
            .map_err(|e| model_err(e.to_string()))?
            .commit_from_file(path)
            .map_err(|e| model_err(e.to_string()))?;
        let shape_err = |what: &'static str, name: &str, t: &ValueType, expected: &str| {
            LearnedError::Shape(Box::new(ShapeMismatch {
                role,
                path: spath.clone(),
                what,
                name: name.to_string(),
                shape: t
                    .tensor_shape()
                    .map_or_else(|| "(not a tensor)".into(), |s| dims_str(s)),
                dtype: dtype_str(t),
                expected: expected.to_string(),
            }))
        };
        let inputs = session.inputs();
        if inputs.len() != 1 {
            let list: Vec<String> = inputs
                .iter()
                .map(|i| format!("{} {}", i.name(), i.dtype()))
                .collect();
            return Err(model_err(format!(
                "has {} inputs ({}); expected one image input [1, 1|3, H, W]",
                inputs.len(),
                list.join(", ")
            )));
        }
        let inp = &inputs[0];
        let expected_in = "float32 [1, 1|3, H, W]";
        let in_shape: Vec<i64> = match (inp.dtype().tensor_type(), inp.dtype().tensor_shape()) {
            (Some(TensorElementType::Float32), Some(s)) if s.len() == 4 => s.to_vec(),
            _ => return Err(shape_err("input", inp.name(), inp.dtype(), expected_in)),
        };
        let ok_in = (in_shape[0] == 1 || in_shape[0] < 0)
            && matches!(in_shape[1], 1 | 3 | -1)
            && in_shape[2] != 0
            && in_shape[3] != 0;
        if !ok_in {
            return Err(shape_err("input", inp.name(), inp.dtype(), expected_in));
        }
        let side = |v: i64| {
            if v > 0 {
                v as usize
            } else {
                cfg.input_size.max(1)
            }
        };
        let input = (
            if in_shape[1] == 1 { 1 } else { 3 },
            side(in_shape[2]),
            side(in_shape[3]),
        );
        let input_name = inp.name().to_string();
        let outputs = session.outputs();
        let out = match output {
            Some(name) => outputs.iter().find(|o| o.name() == name).ok_or_else(|| {
                let names: Vec<&str> = outputs.iter().map(|o| o.name()).collect();
                model_err(format!(
                    "has no output '{name}' (its outputs: {})",
                    names.join(", ")
                ))
            })?,
            None if outputs.len() == 1 => &outputs[0],
            None => {
                let list: Vec<String> = outputs
                    .iter()
                    .map(|o| format!("{} {}", o.name(), o.dtype()))
                    .collect();
                return Err(model_err(format!(
                    "has {} outputs ({}); name the one to use (--{role}-output NAME)",
                    outputs.len(),
                    list.join(", ")
                )));
            }
        };
        let expected_out = match channels {
            Some(1) => "float32 [1, 1, h, w] or [1, h, w]",
            _ => "float32 [1, C, h, w] or [1, h, w]",
        };
        let out_shape: Vec<i64> = match (out.dtype().tensor_type(), out.dtype().tensor_shape()) {
            (Some(TensorElementType::Float32), Some(s)) => s.to_vec(),
            _ => return Err(shape_err("output", out.name(), out.dtype(), expected_out)),
        };
        if Self::grid(&out_shape, channels, true).is_none() {
            return Err(shape_err("output", out.name(), out.dtype(), expected_out));
        }
        let output_name = out.name().to_string();
        Ok(Model {
            role,
            path: spath,
            session: Mutex::new(session),
            input_name,
            input,
            output_name,
            channels,
            mean: cfg.mean,
            std: cfg.std,
        })
    }

    /// (channels, height, width) of an output shape; with `declared`, unknown dimensions
    /// (negative) pass.
    fn grid(shape: &[i64], channels: Option<usize>, declared: bool) -> Option<(i64, i64, i64)> {
        let dim_ok = |v: i64| v > 0 || (declared && v < 0);
        let batch_ok = |v: i64| v == 1 || (declared && v < 0);
        let (c, h, w) = match shape {
            [n, c, h, w] if batch_ok(*n) => (*c, *h, *w),
            [n, h, w] if batch_ok(*n) => (1, *h, *w),
            _ => return None,
        };
        if !(dim_ok(c) && dim_ok(h) && dim_ok(w)) {
            return None;
        }
        if let Some(want) = channels {
            if c >= 0 && c as usize != want {
                return None;
            }
        }
        Some((c, h, w))
    }

    /// The model's input tensor for `img`: resized (bilinear, `image` crate) and normalised.
    fn prepare(&self, img: &GrayImage) -> Vec<f32> {
        let (c, h, w) = self.input;
        let src = image::ImageBuffer::<image::Luma<f32>, Vec<f32>>::from_raw(
            img.width,
            img.height,
            img.data.clone(),
        );
        let plane: Vec<f32> = match src {
            Some(buf) if img.width as usize == w && img.height as usize == h => buf.into_raw(),
            Some(buf) => image::imageops::resize(
                &buf,
                w as u32,
                h as u32,
                image::imageops::FilterType::Triangle,
            )
            .into_raw(),
            None => vec![1.0; w * h],
        };
        let mut out = Vec::with_capacity(c * h * w);
        for ch in 0..c {
            let (m, s) = (self.mean[ch], self.std[ch]);
            let s = if s.abs() > 1e-12 { s } else { 1.0 };
            out.extend(plane.iter().map(|&v| (v.clamp(0.0, 1.0) - m) / s));
        }
        out
    }

    fn run(&self, img: &GrayImage) -> Result<CueMap, LearnedError> {
        let run_err = |message: String| LearnedError::Run {
            role: self.role,
            path: self.path.clone(),
            message,
        };
        let (c, h, w) = self.input;
        let tensor = Tensor::from_array(([1usize, c, h, w], self.prepare(img)))
            .map_err(|e| run_err(e.to_string()))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| run_err("the session was poisoned by an earlier failure".into()))?;
        let outputs = session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(|e| run_err(e.to_string()))?;
        let value = outputs
            .get(&self.output_name)
            .ok_or_else(|| run_err(format!("output '{}' missing", self.output_name)))?;
        let (shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| run_err(e.to_string()))?;
        let shape: Vec<i64> = shape.to_vec();
        let bad = || {
            LearnedError::Shape(Box::new(ShapeMismatch {
                role: self.role,
                path: self.path.clone(),
                what: "output",
                name: self.output_name.clone(),
                shape: dims_str(&shape),
                dtype: "float32".into(),
                expected: match self.channels {
                    Some(1) => "[1, 1, h, w] or [1, h, w] at run time".into(),
                    _ => "[1, C, h, w] or [1, h, w] at run time".into(),
                },
            }))
        };
        let (oc, oh, ow) = Self::grid(&shape, self.channels, false).ok_or_else(bad)?;
        CueMap::from_chw(oc as usize, oh as usize, ow as usize, data).ok_or_else(bad)
    }
}

/// The configured models, loaded and checked.
#[derive(Debug)]
pub struct OnnxModels {
    depth: Option<Model>,
    features: Option<Model>,
}

impl OnnxModels {
    /// Opens the runtime library and loads the configured models, checking their shapes.
    pub fn load(cfg: &OnnxConfig) -> Result<Self, LearnedError> {
        let lib = library_path(cfg.ort_library.as_deref())?;
        load_library(&lib)?;
        let depth = cfg
            .depth_model
            .as_deref()
            .map(|p| Model::load("depth", p, cfg.depth_output.as_deref(), Some(1), cfg))
            .transpose()?;
        let features = cfg
            .feature_model
            .as_deref()
            .map(|p| Model::load("feature", p, cfg.feature_output.as_deref(), None, cfg))
            .transpose()?;
        Ok(OnnxModels { depth, features })
    }

    /// Input (channels, height, width) of the depth and feature models.
    pub fn input_shapes(&self) -> (Option<InputShape>, Option<InputShape>) {
        (
            self.depth.as_ref().map(|m| m.input),
            self.features.as_ref().map(|m| m.input),
        )
    }
}

impl CueModels for OnnxModels {
    fn maps(&self, img: &GrayImage) -> Result<LearnedMaps, LearnedError> {
        Ok(LearnedMaps {
            depth: self.depth.as_ref().map(|m| m.run(img)).transpose()?,
            features: self.features.as_ref().map(|m| m.run(img)).transpose()?,
            image_width: img.width,
            image_height: img.height,
        })
    }
}
