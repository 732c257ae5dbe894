//! The `rsu` binary on bad input: a clear error and a non-zero exit, never a panic (issue 17).

use std::path::Path;
use std::process::{Command, Output};

fn rsu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rsu"))
        .args(args)
        .output()
        .expect("run rsu")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

#[test]
fn inspect_huge_or_zero_columns_fails_cleanly_naming_the_value() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bin = dir.path().join("000.bin");
    std::fs::write(&bin, [0_u8; 32]).expect("write");
    let huge = (usize::MAX / 4 + 2).to_string();
    for (columns, says) in [
        ("0", "at least 3 columns"),
        (huge.as_str(), "overflows"),
        ("1000000", "larger than the 32-byte data"),
    ] {
        let o = rsu(&["inspect", "--columns", columns, path(&bin)]);
        let err = stderr(&o);
        assert!(!o.status.success(), "{columns}: {err}");
        assert!(!err.contains("panicked"), "{columns}: {err}");
        assert!(
            err.contains(says) && err.contains(columns),
            "{columns}: {err}"
        );
    }
}

#[test]
fn inspect_reports_an_all_non_finite_cloud() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bin = dir.path().join("nan.bin");
    let vals: Vec<u8> = [f32::NAN; 12]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(&bin, vals).expect("write");
    let o = rsu(&["inspect", path(&bin)]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("points:  0 of 3 (3 non-finite dropped)")
            && out.contains("all 3 points are non-finite"),
        "{out}"
    );
}

#[test]
fn eval_strict_fails_on_a_box_under_another_key_and_default_counts_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gt = dir.path().join("gt.json");
    let pred = dir.path().join("pred.json");
    let b = |token: &str| {
        format!(
            r#"{{"sample_token": "{token}", "translation": [5, 2, 0.8], "size": [1.9, 4.6, 1.6],
            "rotation": [1, 0, 0, 0], "velocity": [0, 0], "detection_name": "car",
            "detection_score": 0.9, "attribute_name": ""}}"#
        )
    };
    std::fs::write(&gt, format!(r#"{{"results": {{"100": [{}]}}}}"#, b("100"))).expect("write");
    std::fs::write(
        &pred,
        format!(r#"{{"results": {{"100": [{}, {}]}}}}"#, b("100"), b("200")),
    )
    .expect("write");
    let o = rsu(&["eval", "--gt", path(&gt), "--pred", path(&pred), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(json["n_pred_token_mismatch"], 1);
    assert_eq!(json["n_pred_boxes_not_in_gt"], 1);
    assert!(
        stderr(&o).contains("sample tokens do not line up"),
        "{}",
        stderr(&o)
    );
    let o = rsu(&["eval", "--gt", path(&gt), "--pred", path(&pred), "--strict"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("sample_token 200"), "{}", stderr(&o));
}

#[test]
fn eval_names_nan_in_the_json() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gt = dir.path().join("gt.json");
    std::fs::write(&gt, "{\"results\": {\"1\": [\n {\"translation\": [NaN]}]}}").expect("write");
    let o = rsu(&["eval", "--gt", path(&gt), "--pred", path(&gt)]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("NaN is not valid JSON at line 2 column 19 of"),
        "{}",
        stderr(&o)
    );
}
