//! Learned cues through ONNX Runtime with the tiny models of tests/fixtures/onnx (made by
//! scripts/make_test_onnx.py): loading, shape errors naming model and shapes, the maps a model
//! produces, and the feature and depth paths end to end (library and CLI).
//!
//! Needs the runtime library: `ORT_DYLIB_PATH` pointing at libonnxruntime.so* (CI installs the
//! PyPI wheel). Without it every test here prints that it is skipped and passes.
//!
//! A test binary of its own: ONNX Runtime, once loaded, stays loaded for the process (ort keeps
//! the library and its API in process-wide statics), and tests/engine/learned_cues.rs checks the
//! errors of loading a missing or broken library, which hold only in a process that loaded none.

#![cfg(feature = "onnx")]

#[path = "../support/mod.rs"]
mod support;

use linesplat::engine::init::learned::{CueModels, LearnedError};
use linesplat::engine::init::learned_onnx::{OnnxConfig, OnnxModels};
use linesplat::engine::init::{try_initialise, InitOptions};
use std::path::PathBuf;
use std::sync::Arc;
use support::cross;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/onnx")
        .join(name)
}

/// The runtime library from ORT_DYLIB_PATH, or `None` (and a line saying the test is skipped).
fn library(test: &str) -> Option<PathBuf> {
    match std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from) {
        Some(p) if p.is_file() => Some(p),
        other => {
            eprintln!(
                "SKIPPED {test}: set ORT_DYLIB_PATH to libonnxruntime.so* (pip install \
                 onnxruntime; now {other:?})"
            );
            None
        }
    }
}

fn config(lib: PathBuf, features: Option<&str>, depth: Option<&str>) -> OnnxConfig {
    OnnxConfig {
        feature_model: features.map(fixture),
        depth_model: depth.map(fixture),
        ort_library: Some(lib),
        ..OnnxConfig::default()
    }
}

fn shape_error(e: LearnedError) -> (String, String, &'static str) {
    let msg = e.to_string();
    match e {
        LearnedError::Shape(m) => (msg, m.shape.clone(), m.what),
        other => panic!("expected a shape error, got {other:?}"),
    }
}

#[test]
fn loads_a_model_and_reads_its_shapes() {
    let Some(lib) = library("loads_a_model_and_reads_its_shapes") else {
        return;
    };
    let m = OnnxModels::load(&config(lib, Some("features_x.onnx"), Some("depth_y.onnx")))
        .expect("load the tiny models");
    assert_eq!(m.input_shapes(), (Some((3, 32, 32)), Some((3, 32, 32))));
    // The feature grid: channel 0 is the column, channel 1 zero; the depth grid is the row.
    let maps = m.maps(&cross::plus()).expect("run");
    let f = maps.features.expect("features");
    assert_eq!((f.width, f.height, f.channels), (8, 8, 2));
    for y in 0..8 {
        for x in 0..8 {
            assert_eq!(f.data[(y * 8 + x) * 2], x as f32);
            assert_eq!(f.data[(y * 8 + x) * 2 + 1], 0.0);
        }
    }
    let z = maps.depth.expect("depth");
    assert_eq!((z.width, z.height, z.channels), (8, 8, 1));
    assert_eq!(z.data[5 * 8 + 2], 5.0);
    assert_eq!((maps.image_width, maps.image_height), (64, 64));
}

#[test]
fn a_model_that_takes_no_image_is_named_with_its_shape() {
    let Some(lib) = library("a_model_that_takes_no_image_is_named_with_its_shape") else {
        return;
    };
    let e = OnnxModels::load(&config(lib, Some("bad_input.onnx"), None)).expect_err("bad input");
    let (msg, shape, what) = shape_error(e);
    assert_eq!((shape.as_str(), what), ("[1, 10]", "input"));
    assert!(
        msg.contains("feature model") && msg.contains("bad_input.onnx"),
        "{msg}"
    );
    assert!(msg.contains("[1, 1|3, H, W]"), "{msg}");
}

#[test]
fn a_model_without_a_grid_output_is_named_with_its_shape() {
    let Some(lib) = library("a_model_without_a_grid_output_is_named_with_its_shape") else {
        return;
    };
    let e = OnnxModels::load(&config(lib, Some("bad_output.onnx"), None)).expect_err("bad output");
    let (msg, shape, what) = shape_error(e);
    assert_eq!((shape.as_str(), what), ("[1, 3]", "output"));
    assert!(
        msg.contains("bad_output.onnx") && msg.contains("'flat'"),
        "{msg}"
    );
}

#[test]
fn a_depth_model_must_have_one_channel() {
    let Some(lib) = library("a_depth_model_must_have_one_channel") else {
        return;
    };
    let e = OnnxModels::load(&config(lib, None, Some("features_x.onnx"))).expect_err("2 channels");
    let (msg, shape, _) = shape_error(e);
    assert_eq!(shape, "[1, 2, 8, 8]");
    assert!(msg.starts_with("depth model"), "{msg}");
}

#[test]
fn missing_model_file_and_unknown_output_are_named() {
    let Some(lib) = library("missing_model_file_and_unknown_output_are_named") else {
        return;
    };
    let e = OnnxModels::load(&config(lib.clone(), Some("nope.onnx"), None)).expect_err("no file");
    assert!(matches!(e, LearnedError::Model { .. }), "{e:?}");
    assert!(e.to_string().contains("nope.onnx"), "{e}");
    let mut cfg = config(lib, Some("features_x.onnx"), None);
    cfg.feature_output = Some("patch_tokens".into());
    let e = OnnxModels::load(&cfg).expect_err("no such output");
    let msg = e.to_string();
    assert!(
        msg.contains("patch_tokens") && msg.contains("cues"),
        "{msg}"
    );
}

#[test]
fn feature_model_splits_what_the_geometry_joins() {
    let Some(lib) = library("feature_model_splits_what_the_geometry_joins") else {
        return;
    };
    let models = OnnxModels::load(&config(lib, Some("features_x.onnx"), None)).expect("load");
    let opts = InitOptions {
        learned: Some(Arc::new(models)),
        ..InitOptions::default()
    };
    let (d, r) = try_initialise(&cross::plus(), &opts).expect("init");
    assert_eq!(r.cues, vec!["geometric", "features"]);
    assert_eq!(d.strokes.len(), 3, "{:?}", cross::extents(&d));
    assert_eq!(cross::whole_lines(&d), (true, false));
}

#[test]
fn depth_model_splits_the_other_line() {
    let Some(lib) = library("depth_model_splits_the_other_line") else {
        return;
    };
    let models = OnnxModels::load(&config(lib, None, Some("depth_y.onnx"))).expect("load");
    let opts = InitOptions {
        learned: Some(Arc::new(models)),
        ..InitOptions::default()
    };
    let (d, r) = try_initialise(&cross::plus(), &opts).expect("init");
    assert_eq!(r.cues, vec!["geometric", "depth"]);
    assert_eq!(d.strokes.len(), 3, "{:?}", cross::extents(&d));
    assert_eq!(cross::whole_lines(&d), (false, true));
}

#[cfg(feature = "cli")]
mod cli {
    use super::*;

    fn vectorize(extra: &[&std::ffi::OsStr]) -> (Option<i32>, String, usize) {
        let dir = tempfile::tempdir().expect("tempdir");
        let png = dir.path().join("plus.png");
        std::fs::write(&png, cross::plus().to_png().expect("png")).expect("write");
        let json = dir.path().join("out.json");
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
            .arg("vectorize")
            .arg(&png)
            .arg("-o")
            .arg(dir.path().join("out.svg"))
            .arg("--json")
            .arg(&json)
            .args(["--iterations", "0"])
            .args(extra)
            .output()
            .expect("run linesplat");
        let strokes = std::fs::read_to_string(&json)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["strokes"].as_array().map(|a| a.len()))
            .unwrap_or(0);
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
            strokes,
        )
    }

    #[test]
    fn cli_uses_the_feature_model_and_says_so() {
        let Some(lib) = library("cli_uses_the_feature_model_and_says_so") else {
            return;
        };
        let model = fixture("features_x.onnx");
        let (code, err, strokes) = vectorize(&[
            "--feature-model".as_ref(),
            model.as_os_str(),
            "--ort-library".as_ref(),
            lib.as_os_str(),
        ]);
        assert_eq!(code, Some(0), "{err}");
        assert!(err.contains("cues geometric+features"), "{err}");
        assert_eq!(strokes, 3, "{err}");
        let (code, err, strokes) = vectorize(&[]);
        assert_eq!(code, Some(0), "{err}");
        assert!(
            err.contains("cues geometric,") || err.contains("cues geometric, "),
            "{err}"
        );
        assert_eq!(strokes, 2, "{err}");
    }

    #[test]
    fn cli_names_a_bad_model_and_its_shape_with_exit_code_2() {
        let Some(lib) = library("cli_names_a_bad_model_and_its_shape_with_exit_code_2") else {
            return;
        };
        let model = fixture("bad_output.onnx");
        let (code, err, _) = vectorize(&[
            "--feature-model".as_ref(),
            model.as_os_str(),
            "--ort-library".as_ref(),
            lib.as_os_str(),
        ]);
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains("bad_output.onnx") && err.contains("[1, 3]"),
            "{err}"
        );
    }
}
