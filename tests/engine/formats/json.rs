//! JSON v1: the bit-exact round trip, the bench's ground truth, errors naming the field, no
//! panic on broken input, and the JSON Schema agreeing with the reader.

use super::{assert_bit_identical, err_text, rich_drawing, Lcg};
use kurbo::Point;
use linesplat::engine::export::{from_json, read_drawing, to_json};
use linesplat::engine::stroke::{Drawing, Texture};
use serde_json::Value;

const SCHEMA: &str = include_str!("../../../schema/drawing-v1.schema.json");

#[test]
fn json_round_trip_is_bit_exact() {
    let d = rich_drawing();
    let text = to_json(&d);
    let back = from_json(&text).unwrap();
    assert_bit_identical(&back, &d);
    assert_eq!(to_json(&back), text);
    // The bench reads width, height, strokes[].beziers / width / width_poly.
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["format"], "linesplat-drawing");
    assert_eq!(v["version"], 1);
    let s = &v["strokes"][2];
    assert_eq!(s["id"], 9);
    assert_eq!(s["beziers"].as_array().unwrap().len(), 2);
    assert_eq!(s["width_poly"], serde_json::json!([2.0, 18.0, -22.0, 7.0]));
    let mean = 2.0 + 18.0 / 2.0 - 22.0 / 3.0 + 7.0 / 4.0;
    assert!((s["width"].as_f64().unwrap() - mean).abs() < 1e-12);
    assert_eq!(s["texture"]["logits"].as_array().unwrap().len(), 512);
    assert_eq!(s["freeze"]["control_points"], serde_json::json!([0, 3, 6]));
    assert_eq!(v["strokes"][1]["closed"], true);
}

#[test]
fn bench_ground_truth_json_imports() {
    let gt = r#"{"name": "textured_000", "width": 256, "height": 128, "set": "textured",
      "source_kind": "hershey", "sources": ["hershey:futuram:a"],
      "texture": {"grain": 0.8, "streaks": 0.1, "opacity_var": 0.5, "dry_end": 0.06, "paper": 0.2, "ink": 0.1},
      "strokes": [
        {"beziers": [[[10.5, 20.0], [20.0, 20.0], [30.0, 25.0], [40.0, 30.0]],
                     [[40.0, 30.0], [50.0, 35.0], [60.0, 35.0], [70.25, 30.0]]],
         "width": 5.873, "width_poly": [2.6415, 21.471, -27.3073, 6.512]},
        {"beziers": [[[1, 2], [3, 4], [5, 6], [7, 8]]], "width": 3, "width_poly": null},
        {"beziers": [[[0, 0], [1, 0], [2, 0], [3, 0]]], "width": 1.5}
      ],
      "total_length": 123.4, "stroke_count": 3}"#;
    let d = from_json(gt).unwrap();
    assert_eq!((d.width, d.height), (256, 128));
    assert_eq!((d.ink, d.paper, d.density), (0.0, 1.0, 1.0));
    let ids: Vec<u64> = d.strokes.iter().map(|s| s.id).collect();
    assert_eq!(ids, vec![1, 2, 3]);
    let s0 = &d.strokes[0];
    assert_eq!(s0.points.len(), 7);
    assert_eq!(s0.points[6], Point::new(70.25, 30.0));
    assert_eq!(
        s0.width,
        vec![2.6415 / 2.0, 21.471 / 2.0, -27.3073 / 2.0, 6.512 / 2.0]
    );
    assert_eq!(d.strokes[1].width, vec![1.5]);
    assert_eq!(d.strokes[2].width, vec![0.75]);
    assert_eq!(d.strokes[1].texture, Texture::default());
    assert!(!d.strokes[1].closed);
    // And it goes through our own format unchanged.
    assert_bit_identical(&from_json(&to_json(&d)).unwrap(), &d);
}

#[test]
fn json_errors_name_the_field() {
    let good = to_json(&rich_drawing());
    let v: Value = serde_json::from_str(&good).unwrap();
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut v = v.clone();
        f(&mut v);
        v.to_string()
    };
    let cases: Vec<(String, &str)> = vec![
        (
            edit(&|v| {
                v["strokes"][3]["beziers"][0].as_array_mut().unwrap().pop();
            }),
            "strokes[3].beziers[0]: expected 4 points, got 3",
        ),
        (
            edit(&|v| {
                v["strokes"][1].as_object_mut().unwrap().remove("width");
            }),
            "strokes[1].width: missing",
        ),
        (
            edit(&|v| v["strokes"][0]["beziers"][2][1][0] = "12".into()),
            "strokes[0].beziers[2][1][0]: expected a number, got a string",
        ),
        (
            edit(&|v| v["strokes"][0]["width_poly"][0] = Value::Bool(true)),
            "strokes[0].width_poly[0]: expected a number, got a boolean",
        ),
        (
            edit(&|v| v["version"] = 2.into()),
            "version: unsupported drawing format version 2",
        ),
        (
            edit(&|v| v["strokes"][0]["beziers"][1][0][0] = 55.5.into()),
            "strokes[0].beziers[1][0]: segment starts at (55.5, 30) but beziers[0] ends at (40, 30)",
        ),
        (
            edit(&|v| {
                v["strokes"][2]["texture"]["logits"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            }),
            "strokes[2].texture.logits: expected 512 values (16x32, row-major), got 511",
        ),
        (
            edit(&|v| v["strokes"][2]["freeze"]["control_points"][1] = 7.into()),
            "strokes[2].freeze.control_points[1]: index 7 is past the last control point",
        ),
        (
            edit(&|v| v["strokes"][2]["id"] = 1.into()),
            "strokes[2].id: id 1 is already used by strokes[0]",
        ),
        (
            edit(&|v| v["height"] = (-3).into()),
            "height: expected an integer >= 1, got -3",
        ),
        (
            edit(&|v| v["strokes"][1]["closed"] = "yes".into()),
            "strokes[1].closed: expected true or false, got a string",
        ),
        (
            edit(&|v| v["strokes"][0]["beziers"] = serde_json::json!([])),
            "strokes[0].beziers: expected at least one segment",
        ),
        (
            edit(&|v| v["format"] = "svg".into()),
            "format: expected \"linesplat-drawing\", got \"svg\"",
        ),
        (
            edit(&|v| v["strokes"] = serde_json::json!({})),
            "strokes: expected an array, got an object",
        ),
        (
            good.replace("\"version\": 1", "\"version\": \"1\""),
            "unsupported drawing format version \"1\"",
        ),
        (good[..good.len() / 2].to_string(), "JSON syntax error at line"),
    ];
    for (doc, want) in cases {
        let e = err_text(from_json(&doc));
        assert!(e.contains(want), "error {e:?} should contain {want:?}");
    }
}

#[test]
fn broken_json_never_panics() {
    let good = to_json(&rich_drawing());
    let bytes = good.as_bytes();
    for cut in (0..bytes.len()).step_by(97) {
        let _ = read_drawing(&bytes[..cut]);
    }
    let alphabet = b"{}[]\",:-.0123456789eEtrufalsn ";
    let mut rng = Lcg(7);
    for _ in 0..400 {
        let mut b = bytes.to_vec();
        for _ in 0..3 {
            let i = (rng.next() as usize) % b.len();
            b[i] = alphabet[(rng.next() as usize) % alphabet.len()];
        }
        if let Err(e) = read_drawing(&b) {
            assert!(!e.to_string().is_empty());
        }
    }
}

#[test]
fn schema_accepts_exports_and_rejects_what_the_reader_rejects() {
    let schema: Value = serde_json::from_str(SCHEMA).unwrap();
    jsonschema::meta::validate(&schema).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    for d in [rich_drawing(), Drawing::new(1, 1)] {
        let doc: Value = serde_json::from_str(&to_json(&d)).unwrap();
        let errors: Vec<String> = validator.iter_errors(&doc).map(|e| e.to_string()).collect();
        assert!(errors.is_empty(), "{errors:?}");
    }
    let good: Value = serde_json::from_str(&to_json(&rich_drawing())).unwrap();
    type Edit = Box<dyn Fn(&mut Value)>;
    let edits: Vec<(&str, Edit)> = vec![
        (
            "3 points in a segment",
            Box::new(|v| {
                v["strokes"][0]["beziers"][0].as_array_mut().unwrap().pop();
            }),
        ),
        (
            "a string coordinate",
            Box::new(|v| v["strokes"][1]["beziers"][0][0][1] = "3".into()),
        ),
        ("version 2", Box::new(|v| v["version"] = 2.into())),
        (
            "missing width",
            Box::new(|v| {
                v["strokes"][0].as_object_mut().unwrap().remove("width");
            }),
        ),
        ("zero canvas", Box::new(|v| v["width"] = 0.into())),
        (
            "texture without rows",
            Box::new(|v| {
                v["strokes"][2]["texture"]
                    .as_object_mut()
                    .unwrap()
                    .remove("rows");
            }),
        ),
        (
            "negative density",
            Box::new(|v| v["density"] = (-1.0).into()),
        ),
        (
            "density below the range",
            Box::new(|v| v["density"] = 0.001.into()),
        ),
        (
            "density above the range",
            Box::new(|v| v["density"] = 5.0.into()),
        ),
        (
            "3-D point",
            Box::new(|v| v["strokes"][3]["beziers"][0][2] = serde_json::json!([1, 2, 3])),
        ),
    ];
    for (what, f) in edits {
        let mut doc = good.clone();
        f(&mut doc);
        assert!(!validator.is_valid(&doc), "schema accepted {what}");
        assert!(
            from_json(&doc.to_string()).is_err(),
            "from_json accepted {what}"
        );
    }
}
