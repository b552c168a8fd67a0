//! Command-line flags of the initialisation's cues (`vectorize`): the learned models
//! (`--feature-model`, `--depth-model`, `--ort-library`, ...) and the affinity's weights
//! (`--lambda-z`, `--lambda-f`, `--tau`, `--k-hops`). Turns them into [`InitOptions`]; a model
//! or library that cannot be used is a [`Failure`] with exit code 2 naming it. Limits: without
//! the `onnx` feature, naming a model is that error.

use super::output::Failure;
use linesplat::engine::init::InitOptions;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct LearnedArgs {
    /// ONNX model of ViT patch features (one image input [1, 1|3, H, W], output [1, C, h, w]);
    /// adds the feature cue of the junction affinity.
    #[arg(long, value_name = "PATH.onnx")]
    pub feature_model: Option<PathBuf>,
    /// The feature model's output to use, when it has several.
    #[arg(long, value_name = "NAME")]
    pub feature_output: Option<String>,
    /// ONNX depth model (output [1, 1, h, w] or [1, h, w]); adds the depth cue.
    #[arg(long, value_name = "PATH.onnx")]
    pub depth_model: Option<PathBuf>,
    /// The depth model's output to use, when it has several.
    #[arg(long, value_name = "NAME")]
    pub depth_output: Option<String>,
    /// The ONNX Runtime library (libonnxruntime.so*); default: $ORT_DYLIB_PATH.
    #[arg(long, value_name = "PATH")]
    pub ort_library: Option<PathBuf>,
    /// Side of the square model input where the model leaves it dynamic.
    #[arg(long, default_value_t = 224, value_name = "PX")]
    pub model_input_size: usize,
    /// Weight of the depth cue in the learned affinity (paper λz).
    #[arg(long, default_value_t = 0.7)]
    pub lambda_z: f64,
    /// Weight of the feature cue in the learned affinity (paper λf).
    #[arg(long, default_value_t = 0.3)]
    pub lambda_f: f64,
    /// Smallest affinity of a passage through a junction (paper τ).
    #[arg(long, default_value_t = 0.2)]
    pub tau: f64,
    /// Neighbourhood on either side of a junction for the learned cues, in skeleton pixels.
    #[arg(long, default_value_t = 16)]
    pub k_hops: usize,
}

fn bad_value(flag: &str, v: f64) -> Failure {
    Failure {
        code: 2,
        message: format!("{flag} {v}: expected a finite number in [0, 1]"),
    }
}

impl LearnedArgs {
    /// The initialisation options these flags ask for (models loaded and checked).
    pub fn init_options(&self) -> Result<InitOptions, Failure> {
        let mut o = InitOptions::default();
        for (flag, v) in [
            ("--lambda-z", self.lambda_z),
            ("--lambda-f", self.lambda_f),
            ("--tau", self.tau),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad_value(flag, v));
            }
        }
        if self.k_hops == 0 {
            return Err(Failure {
                code: 2,
                message: "--k-hops 0: expected at least 1".into(),
            });
        }
        if self.model_input_size == 0 || self.model_input_size > 4096 {
            return Err(Failure {
                code: 2,
                message: format!(
                    "--model-input-size {}: expected 1 to 4096",
                    self.model_input_size
                ),
            });
        }
        o.partition.lambda_z = self.lambda_z;
        o.partition.lambda_f = self.lambda_f;
        o.partition.tau = self.tau;
        o.partition.k_hops = self.k_hops;
        if self.feature_model.is_none() && self.depth_model.is_none() {
            return Ok(o);
        }
        o.learned = Some(self.load()?);
        Ok(o)
    }

    #[cfg(feature = "onnx")]
    fn load(
        &self,
    ) -> Result<std::sync::Arc<dyn linesplat::engine::init::learned::CueModels>, Failure> {
        use linesplat::engine::init::learned_onnx::{OnnxConfig, OnnxModels};
        let cfg = OnnxConfig {
            feature_model: self.feature_model.clone(),
            feature_output: self.feature_output.clone(),
            depth_model: self.depth_model.clone(),
            depth_output: self.depth_output.clone(),
            ort_library: self.ort_library.clone(),
            input_size: self.model_input_size,
            ..OnnxConfig::default()
        };
        let models = OnnxModels::load(&cfg).map_err(|e| Failure {
            code: 2,
            message: e.to_string(),
        })?;
        Ok(std::sync::Arc::new(models))
    }

    #[cfg(not(feature = "onnx"))]
    fn load(
        &self,
    ) -> Result<std::sync::Arc<dyn linesplat::engine::init::learned::CueModels>, Failure> {
        Err(Failure {
            code: 2,
            message: linesplat::engine::init::learned::LearnedError::Unsupported.to_string(),
        })
    }
}
