use std::collections::BTreeSet;
use std::path::PathBuf;

use serde_json::Value as Json;

use super::*;

/// The shipped params files and their schemas, by node.
fn config(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(name)
}

/// Dotted leaf keys of a JSON value (mappings descend; lists and scalars are leaves).
fn leaf_keys(v: &Json, prefix: &str, out: &mut BTreeSet<String>) {
    if let Json::Object(m) = v {
        for (k, v) in m {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if v.is_object() {
                leaf_keys(v, &key, out);
            } else {
                out.insert(key);
            }
        }
    }
}

/// Dotted leaf keys a JSON schema describes (`properties` descend; `oneOf` alternatives too).
fn schema_keys(s: &Json, prefix: &str, out: &mut BTreeSet<String>) {
    if let Some(props) = s.get("properties").and_then(Json::as_object) {
        for (k, v) in props {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if v.get("properties").is_some() {
                schema_keys(v, &key, out);
            } else if let Some(alts) = v.get("oneOf").and_then(Json::as_array) {
                let before = out.len();
                for alt in alts {
                    schema_keys(alt, &key, out);
                }
                if out.len() == before {
                    out.insert(key);
                }
            } else {
                out.insert(key);
            }
        }
    }
}

/// Every object of the schema closes its properties and requires the ones it has (but `flow`,
/// whose presence turns scene flow on).
fn check_schema_shape(s: &Json, at: &str) {
    if let Some(props) = s.get("properties").and_then(Json::as_object) {
        assert_eq!(
            s.get("additionalProperties"),
            Some(&Json::Bool(false)),
            "{at}: additionalProperties must be false"
        );
        let required: BTreeSet<&str> = s
            .get("required")
            .and_then(Json::as_array)
            .map(|r| r.iter().filter_map(Json::as_str).collect())
            .unwrap_or_default();
        for (k, v) in props {
            if k != "flow" {
                assert!(required.contains(k.as_str()), "{at}.{k} is not required");
            }
            assert!(
                v.get("description").and_then(Json::as_str).is_some(),
                "{at}.{k} has no description"
            );
            check_schema_shape(v, &format!("{at}.{k}"));
        }
    }
    if let Some(alts) = s.get("oneOf").and_then(Json::as_array) {
        for alt in alts {
            check_schema_shape(alt, at);
        }
    }
}

/// The `ros__parameters` of a schema (the ROS 2 params-file shape wraps them).
fn schema_params(node_file: &str) -> Json {
    let text = std::fs::read_to_string(config(node_file)).unwrap();
    let s: Json = serde_json::from_str(&text).unwrap();
    s["properties"]["/**"]["properties"]["ros__parameters"].clone()
}

fn serde_keys<P: Serialize>(p: &P) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    leaf_keys(&serde_json::to_value(p).unwrap(), "", &mut out);
    out
}

fn discovery_with_flow() -> DiscoveryNodeParams {
    let mut p = DiscoveryNodeParams::default();
    p.discovery.flow = Some(Default::default());
    p
}

#[test]
fn schema_keys_equal_serde_keys() {
    let cases = [
        (
            "rsu_discovery.params.schema.json",
            serde_keys(&discovery_with_flow()),
        ),
        (
            "rsu_tracker.params.schema.json",
            serde_keys(&TrackerNodeParams::default()),
        ),
        (
            "rsu_recorder.params.schema.json",
            serde_keys(&RecorderNodeParams::default()),
        ),
    ];
    for (file, keys) in cases {
        let schema = schema_params(file);
        let mut from_schema = BTreeSet::new();
        schema_keys(&schema, "", &mut from_schema);
        assert_eq!(
            from_schema.difference(&keys).collect::<Vec<_>>(),
            Vec::<&String>::new(),
            "{file}: in the schema, not in the struct"
        );
        assert_eq!(
            keys.difference(&from_schema).collect::<Vec<_>>(),
            Vec::<&String>::new(),
            "{file}: in the struct, not in the schema"
        );
        check_schema_shape(&schema, file);
    }
}

#[test]
fn shipped_files_load_validate_and_equal_the_defaults() {
    let d: Valid<DiscoveryNodeParams> =
        load_node_file::<DiscoveryNodeParams>(&config("rsu_discovery.params.yaml"), DISCOVERY_NODE)
            .unwrap();
    assert_eq!(d.get(), &DiscoveryNodeParams::default());
    let t = load_node_file::<TrackerNodeParams>(&config("rsu_tracker.params.yaml"), TRACKER_NODE)
        .unwrap();
    assert_eq!(t.get(), &TrackerNodeParams::default());
    let r =
        load_node_file::<RecorderNodeParams>(&config("rsu_recorder.params.yaml"), RECORDER_NODE)
            .unwrap();
    assert_eq!(r.get(), &RecorderNodeParams::default());
    let all = LabelParams::load(&[
        config("rsu_discovery.params.yaml"),
        config("rsu_tracker.params.yaml"),
        config("rsu_recorder.params.yaml"),
    ])
    .unwrap();
    assert_eq!(all, LabelParams::load(&[]).unwrap());
}

#[test]
fn shipped_files_give_every_key_of_their_schema() {
    for (yaml, schema) in [
        (
            "rsu_discovery.params.yaml",
            "rsu_discovery.params.schema.json",
        ),
        ("rsu_tracker.params.yaml", "rsu_tracker.params.schema.json"),
        (
            "rsu_recorder.params.yaml",
            "rsu_recorder.params.schema.json",
        ),
    ] {
        let text = std::fs::read_to_string(config(yaml)).unwrap();
        let section = file::node_section(&text, &config(yaml), "any").unwrap();
        let json = serde_json::to_value(&section).unwrap();
        let mut in_file = BTreeSet::new();
        leaf_keys(&json, "", &mut in_file);
        let mut in_schema = BTreeSet::new();
        schema_keys(&schema_params(schema), "", &mut in_schema);
        in_schema.retain(|k| !k.starts_with("discovery.flow."));
        assert_eq!(in_file, in_schema, "{yaml}");
    }
}

fn write_file(dir: &tempfile::TempDir, text: &str) -> PathBuf {
    let p = dir.path().join("p.yaml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn misspelled_key_is_an_error_naming_the_dotted_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_file(
        &dir,
        "/**:\n  ros__parameters:\n    discovery:\n      multi_scale:\n        eps_mm: 1.0\n",
    );
    let err = LabelParams::load(&[p]).unwrap_err();
    assert_eq!(err.key(), Some("discovery.multi_scale.eps_mm"), "{err}");
    let p = write_file(&dir, "/**:\n  ros__parameters:\n    max_sync_gap: 5\n");
    let err = LabelParams::load(&[p]).unwrap_err();
    assert_eq!(err.key(), Some("max_sync_gap"), "{err}");
}

#[test]
fn out_of_range_value_is_an_error_naming_the_dotted_key() {
    let dir = tempfile::tempdir().unwrap();
    for (yaml, key) in [
        (
            "discovery:\n      multi_scale:\n        eps_m: -1.0\n",
            "discovery.multi_scale.eps_m",
        ),
        (
            "discovery:\n      window_frames: 0\n",
            "discovery.window_frames",
        ),
        (
            "discovery:\n      ground:\n        surface_every_frames: 0\n",
            "discovery.ground.surface_every_frames",
        ),
        ("max_sync_gap_ms: -5\n", "max_sync_gap_ms"),
        ("source: detector\n", "detector.checkpoint"),
        (
            "detector:\n      score_threshold: 1.0\n",
            "detector.score_threshold",
        ),
        ("tracker:\n      min_hits: 0\n", "tracker.min_hits"),
        (
            "refine:\n      online_refit_every: 0\n",
            "refine.online_refit_every",
        ),
        (
            "refine:\n      icp:\n        max_iterations: 0\n",
            "refine.icp.max_iterations",
        ),
    ] {
        let p = write_file(&dir, &format!("/**:\n  ros__parameters:\n    {yaml}"));
        let err = LabelParams::load(&[p]).unwrap_err();
        assert_eq!(err.key(), Some(key), "{err}");
        assert!(err.to_string().contains(key), "{err}");
    }
}

#[test]
fn later_files_override_earlier_ones_key_by_key() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.yaml");
    let b = dir.path().join("b.yaml");
    std::fs::write(
        &a,
        "/**:\n  ros__parameters:\n    max_sync_gap_ms: 20.0\n    tracker:\n      min_hits: 2\n",
    )
    .unwrap();
    std::fs::write(
        &b,
        "/rsu_recorder:\n  ros__parameters:\n    tracker:\n      min_hits: 4\n",
    )
    .unwrap();
    let p = LabelParams::load(&[a, b]).unwrap();
    assert_eq!(p.discovery.max_sync_gap_ms, 20.0);
    assert_eq!(p.tracker.tracker.min_hits, 2);
    assert_eq!(p.recorder.tracker.min_hits, 4);
    assert_eq!(
        p.recorder.tracker.max_age_s,
        TrackerParams::default().max_age_s
    );
}

/// Prints the serialized defaults (the source of the shipped files' values); run with
/// `--ignored --nocapture` when a default changes.
#[test]
#[ignore]
fn print_defaults() {
    println!(
        "{}",
        serde_json::to_string(&serde_json::json!({
            "discovery": discovery_with_flow(),
            "tracker": TrackerNodeParams::default(),
            "recorder": RecorderNodeParams::default(),
        }))
        .unwrap()
    );
}

/// Every numeric leaf of a schema with its bounds: (dotted key, integer?, bounds).
fn bounded_leaves(s: &Json, prefix: &str, out: &mut Vec<(String, bool, Json)>) {
    if let Some(props) = s.get("properties").and_then(Json::as_object) {
        for (k, v) in props {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if v.get("properties").is_some() {
                bounded_leaves(v, &key, out);
            } else if let Some(t) = v.get("type").and_then(Json::as_str)
                && (t == "number" || t == "integer")
            {
                out.push((key, t == "integer", v.clone()));
            }
        }
    }
}

/// `{a: {b: {c: value}}}` for `a.b.c`.
fn nested(key: &str, value: serde_norway::Value) -> Mapping {
    let mut parts: Vec<&str> = key.split('.').collect();
    let leaf = parts.pop().unwrap();
    let mut m = Mapping::new();
    m.insert(leaf.into(), value);
    for p in parts.into_iter().rev() {
        let mut outer = Mapping::new();
        outer.insert(p.into(), serde_norway::Value::Mapping(m));
        m = outer;
    }
    m
}

/// Near misses of the schema's ranges (just past each bound) are validation errors naming the
/// key: the schema and `validate` agree on every bound the schema states.
#[test]
fn values_just_outside_the_schema_ranges_are_errors_naming_the_key() {
    fn check<P: DeserializeOwned + Validate>(schema: &str, node: &str) -> usize {
        let mut leaves = Vec::new();
        bounded_leaves(&schema_params(schema), "", &mut leaves);
        let mut checked = 0;
        for (key, integer, s) in leaves {
            let step = if integer { 1.0 } else { 1e-3 };
            let mut misses = Vec::new();
            if let Some(m) = s.get("minimum").and_then(Json::as_f64) {
                misses.push(m - step);
            }
            if let Some(m) = s.get("exclusiveMinimum").and_then(Json::as_f64) {
                misses.push(m);
            }
            if let Some(m) = s.get("maximum").and_then(Json::as_f64) {
                misses.push(m + step);
            }
            if let Some(m) = s.get("exclusiveMaximum").and_then(Json::as_f64) {
                misses.push(m);
            }
            for v in misses {
                let value = if integer {
                    serde_norway::Value::Number((v as i64).into())
                } else {
                    serde_norway::Value::Number(v.into())
                };
                let result =
                    file::params_from_mapping::<P>(nested(&key, value), node).and_then(P::validate);
                let err = match result {
                    Ok(_) => panic!("{schema}: {key} = {v} passed validation"),
                    Err(e) => e,
                };
                assert_eq!(
                    err.key(),
                    Some(key.as_str()),
                    "{schema}: {key} = {v}: {err}"
                );
                checked += 1;
            }
        }
        checked
    }
    let n = check::<DiscoveryNodeParams>("rsu_discovery.params.schema.json", DISCOVERY_NODE)
        + check::<TrackerNodeParams>("rsu_tracker.params.schema.json", TRACKER_NODE)
        + check::<RecorderNodeParams>("rsu_recorder.params.schema.json", RECORDER_NODE);
    assert!(n > 100, "only {n} bounds checked");
}
