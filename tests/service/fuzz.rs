//! Property-based fuzzing of the `options` part of a submission (proptest): random bytes,
//! mutated valid options and random JSON objects of the right field names go through
//! `SubmitOptions::parse` and `resolve` without a panic, ending in resolved options within the
//! server's limits or an error with a message. Cases: `LINESPLAT_FUZZ_CASES` (default 400);
//! failures stay in `tests/service/fuzz.proptest-regressions`.

use linesplat::service::jobs::SubmitOptions;
use linesplat::service::Config;
use proptest::prelude::*;
use serde_json::{json, Value};

fn config() -> ProptestConfig {
    let cases = std::env::var("LINESPLAT_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(400);
    ProptestConfig {
        cases,
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::Direct(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/service/fuzz.proptest-regressions"
            )),
        )),
        ..ProptestConfig::default()
    }
}

fn check(bytes: &[u8]) {
    let cfg = Config::for_dir("/nonexistent-linesplat-fuzz").unwrap();
    match SubmitOptions::parse(bytes) {
        Err((_, m)) => assert!(!m.is_empty()),
        Ok(o) => match o.resolve(&cfg, 7) {
            Err((_, m)) => assert!(!m.is_empty()),
            Ok(r) => {
                assert!(r.time_limit > 0.0 && r.time_limit <= cfg.max_job_time.as_secs_f64());
                assert!(r.iterations.is_none_or(|n| n <= cfg.max_iterations));
                assert!(r.outputs.iter().any(|f| f == "svg" || f == "json"));
            }
        },
    }
}

/// A JSON value of any shape, a few levels deep.
fn value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        any::<u64>().prop_map(Value::from),
        any::<f64>().prop_map(|v| json!(v)),
        "[a-z_,]{0,12}".prop_map(Value::from),
        prop_oneof![
            Just("svg"),
            Just("json"),
            Just("brush"),
            Just("points"),
            Just("width")
        ]
        .prop_map(Value::from),
    ];
    leaf.prop_recursive(3, 16, 4, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..4).prop_map(Value::from),
            proptest::collection::btree_map("[a-z]{1,6}", inner, 0..4)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

const FIELDS: &[&str] = &[
    "mode",
    "iterations",
    "time_limit",
    "seed",
    "freeze",
    "frozen_strokes",
    "relayout_every",
    "width_degree",
    "init",
    "outputs",
    "webhook_url",
];

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        check(&bytes);
    }

    #[test]
    fn objects_of_the_option_fields(fields in proptest::collection::vec((0..FIELDS.len(), value()), 0..6)) {
        let obj: serde_json::Map<String, Value> =
            fields.into_iter().map(|(k, v)| (FIELDS[k].to_string(), v)).collect();
        check(Value::Object(obj).to_string().as_bytes());
    }

    #[test]
    fn mutated_valid_options(at in any::<usize>(), with in proptest::collection::vec(any::<u8>(), 0..8), cut in any::<bool>()) {
        let mut b = br#"{"mode":"clean","iterations":100,"time_limit":12.5,"seed":3,"freeze":"points,width","relayout_every":2,"width_degree":3,"outputs":["svg","json"]}"#.to_vec();
        let i = at % (b.len() + 1);
        if cut {
            b.truncate(i);
        }
        b.splice(i..i, with);
        check(&b);
    }
}
