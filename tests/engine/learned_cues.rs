//! Learned cues without ONNX Runtime: the feature path through the partition with precomputed
//! maps (a function of position that separates what the geometry joins), and the errors for a
//! missing or broken runtime library, which need no library to test (no test of this binary
//! loads one, so the failures are deterministic).

use crate::support::cross;
use linesplat::engine::init::learned::{CueMap, LearnedMaps};
use linesplat::engine::init::{initialise, try_initialise, InitOptions};
use std::sync::Arc;

/// An 8x8 map over the image whose single channel is the cell's column (x) or row (y).
fn ramp(along_x: bool) -> CueMap {
    let chw: Vec<f32> = (0..64)
        .map(|i| if along_x { i % 8 } else { i / 8 } as f32)
        .collect();
    CueMap::from_chw(1, 8, 8, &chw).expect("8x8 map")
}

#[test]
fn geometry_alone_joins_both_lines_of_a_plus() {
    let (d, r) = initialise(&cross::plus(), &InitOptions::default());
    assert_eq!(r.cues, vec!["geometric"]);
    assert_eq!(d.strokes.len(), 2, "{:?}", cross::extents(&d));
    assert_eq!(cross::whole_lines(&d), (true, true));
}

#[test]
fn features_that_vary_along_x_split_the_horizontal_line() {
    let maps = LearnedMaps {
        features: Some(ramp(true)),
        ..LearnedMaps::default()
    };
    let opts = InitOptions {
        learned: Some(Arc::new(maps)),
        ..InitOptions::default()
    };
    let (d, r) = try_initialise(&cross::plus(), &opts).expect("maps given");
    assert_eq!(r.cues, vec!["geometric", "features"]);
    // The vertical line stays whole (its two branches sample the same column); the horizontal
    // one is cut at the crossing into two strokes.
    assert_eq!(d.strokes.len(), 3, "{:?}", cross::extents(&d));
    assert_eq!(cross::whole_lines(&d), (true, false));
}

#[test]
fn depth_that_varies_along_y_splits_the_vertical_line() {
    let maps = LearnedMaps {
        depth: Some(ramp(false)),
        ..LearnedMaps::default()
    };
    let opts = InitOptions {
        learned: Some(Arc::new(maps)),
        ..InitOptions::default()
    };
    let (d, r) = try_initialise(&cross::plus(), &opts).expect("maps given");
    assert_eq!(r.cues, vec!["geometric", "depth"]);
    assert_eq!(d.strokes.len(), 3, "{:?}", cross::extents(&d));
    assert_eq!(cross::whole_lines(&d), (false, true));
}

#[test]
fn zero_weight_leaves_the_geometry_alone() {
    let maps = LearnedMaps {
        features: Some(ramp(true)),
        ..LearnedMaps::default()
    };
    let mut opts = InitOptions {
        learned: Some(Arc::new(maps)),
        ..InitOptions::default()
    };
    opts.partition.lambda_f = 0.0;
    let (d, _) = try_initialise(&cross::plus(), &opts).expect("maps given");
    assert_eq!(d.strokes.len(), 2);
}

#[test]
fn constant_features_are_neutral() {
    let maps = LearnedMaps {
        features: CueMap::from_chw(2, 8, 8, &[0.25; 128]),
        ..LearnedMaps::default()
    };
    let opts = InitOptions {
        learned: Some(Arc::new(maps)),
        ..InitOptions::default()
    };
    let (d, _) = try_initialise(&cross::plus(), &opts).expect("maps given");
    let (g, _) = initialise(&cross::plus(), &InitOptions::default());
    assert_eq!(d.strokes.len(), g.strokes.len());
    for (a, b) in d.strokes.iter().zip(&g.strokes) {
        assert_eq!(a.points, b.points);
    }
}

#[cfg(feature = "onnx")]
mod library {
    use linesplat::engine::init::learned::LearnedError;
    use linesplat::engine::init::learned_onnx::{OnnxConfig, OnnxModels};
    use std::path::PathBuf;

    fn fixture(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/onnx")
            .join(name)
    }

    #[test]
    fn a_missing_library_is_named() {
        let cfg = OnnxConfig {
            feature_model: Some(fixture("features_x.onnx")),
            ort_library: Some("/nonexistent/libonnxruntime.so.1".into()),
            ..OnnxConfig::default()
        };
        let e = OnnxModels::load(&cfg).expect_err("no library there");
        assert!(matches!(e, LearnedError::Library { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains("/nonexistent/libonnxruntime.so.1"), "{msg}");
        assert!(msg.contains("no such file"), "{msg}");
    }

    #[test]
    fn a_file_that_is_no_library_is_named() {
        // A model file is a file, but not a shared library: dlopen fails, ort reports it.
        let cfg = OnnxConfig {
            feature_model: Some(fixture("features_x.onnx")),
            ort_library: Some(fixture("bad_input.onnx")),
            ..OnnxConfig::default()
        };
        let e = OnnxModels::load(&cfg).expect_err("not a library");
        let msg = e.to_string();
        assert!(matches!(e, LearnedError::Library { .. }), "{e:?}");
        assert!(msg.contains("bad_input.onnx"), "{msg}");
        assert!(msg.contains("failed to load"), "{msg}");
    }

    #[cfg(feature = "cli")]
    #[test]
    fn the_cli_names_a_missing_library_with_exit_code_2() {
        let dir = tempfile::tempdir().expect("tempdir");
        let png = dir.path().join("plus.png");
        std::fs::write(&png, super::cross::plus().to_png().expect("png")).expect("write");
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
            .arg("vectorize")
            .arg(&png)
            .arg("-o")
            .arg(dir.path().join("out.svg"))
            .args(["--iterations", "0", "--feature-model"])
            .arg(fixture("features_x.onnx"))
            .args(["--ort-library", "/nonexistent/libonnxruntime.so"])
            .output()
            .expect("run linesplat");
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("/nonexistent/libonnxruntime.so"), "{err}");
        assert!(!dir.path().join("out.svg").exists());
    }
}
