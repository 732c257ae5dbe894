//! ROS 2 params files (`--params-file`) into typed, validated params.
//!
//! The file shape is the one `ros2 run ... --ros-args --params-file` reads:
//!
//! ```yaml
//! /**:                      # every node
//!   ros__parameters:
//!     rate_hz: 10.0
//! /rsu_discovery:           # one node (with or without the leading slash, or /namespace/name)
//!   ros__parameters:
//!     cluster_eps_m: 0.5
//! ```
//!
//! Which sections apply to a node follows rclcpp (`parameter_map_from`,
//! `resolve_parameter_overrides`): a key without a leading `/` gets one, then it is matched against
//! the node's fully qualified name (after `__node` / `__ns` remapping) token by token, `*` standing
//! for exactly one token and `**` for any number (also none): `/**`, `/**/rsu_tracker`, `/rsu/*`,
//! `/rsu/rsu_tracker` all match `/rsu/rsu_tracker`. One extension over rcl, kept for the project's
//! own files: `/<base name>` (or the bare base name) matches the node in any namespace (rcl would
//! match it only in the root namespace). Sections for other nodes are ignored.
//!
//! Within one file, the wildcard sections apply first, then the exact ones (in file order within each
//! group), key by key (nested mappings merge). Several files merge in order, later files winning key
//! by key ([`load_params_files`]); `-p name:=value` overrides apply after all files. Nested mappings
//! are ROS's dotted names (`sync: {max_gap_ms: 50}` is the parameter `sync.max_gap_ms`).
//!
//! Params structs are meant to be `#[serde(default, deny_unknown_fields)]`: a key missing from the file
//! takes its default, a key the struct does not know is an error naming it (a typo never silently
//! becomes the default). `use_sim_time` is ROS's built-in parameter (ros2-client declares it itself), so
//! it is accepted in any section and not passed to the struct.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde_norway::{Mapping, Value};

/// ROS's built-in parameter, declared by ros2-client on every node.
pub const USE_SIM_TIME: &str = "use_sim_time";

/// Why params could not be loaded or are invalid. Every variant about one parameter names its key.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// The params file could not be read.
    #[error("cannot read params file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The params file is not YAML.
    #[error("params file {path} is not valid YAML: {source}")]
    Yaml {
        /// The file.
        path: PathBuf,
        /// The parser error.
        source: serde_norway::Error,
    },
    /// The params file is YAML but not the `/<node>: ros__parameters:` shape.
    #[error("params file {path}: {reason}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// What is wrong with the shape.
        reason: String,
    },
    /// A key is unknown to the node, or its value has the wrong type.
    #[error("parameter `{key}` of node `{node}`: {message}")]
    Key {
        /// Dotted parameter name (`sync.max_gap_ms`); `<params>` when no single key is to blame.
        key: String,
        /// The node whose params were being loaded.
        node: String,
        /// What serde reported.
        message: String,
    },
    /// A ROS command-line argument (`-r`, `-p`, `--log-level`, ...) is malformed; rcl refuses to
    /// start a node with one, and so do the rsu nodes.
    #[error("invalid ROS argument `{arg}`: {reason}")]
    Argument {
        /// The argument as given, with its flag (`-r foo`).
        arg: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A value has the right type but is out of range or inconsistent with another.
    #[error("parameter `{key}`: {reason}")]
    Invalid {
        /// Dotted parameter name.
        key: String,
        /// Why the value is rejected, with the value.
        reason: String,
    },
}

impl From<rsu_perception::params::ParamError> for ParamError {
    /// A stage's range error (its key already the full dotted name) as a params-file error.
    fn from(e: rsu_perception::params::ParamError) -> Self {
        Self::Invalid {
            key: e.key,
            reason: format!("{} is out of range: must be {}", e.value, e.allowed),
        }
    }
}

impl ParamError {
    /// The offending parameter's dotted name, when the error is about one parameter.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Key { key, .. } | Self::Invalid { key, .. } => Some(key),
            Self::Read { .. } | Self::Yaml { .. } | Self::Shape { .. } | Self::Argument { .. } => {
                None
            }
        }
    }

    /// An [`ParamError::Invalid`] for `key`.
    pub fn invalid(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Invalid {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// Parse, don't validate: turns raw params (as loaded) into the node's checked form, once.
///
/// The same check guards runtime `ros2 param set` (`rsu_node::RosNode`).
pub trait Validate {
    /// The checked params the node runs with.
    type Valid;
    /// Range and cross-field checks; the error names the offending key.
    fn validate(self) -> Result<Self::Valid, ParamError>;
}

/// Checks `min <= value <= max` (inclusive), naming `key` in the error.
pub fn check_range<T: PartialOrd + std::fmt::Display>(
    key: &str,
    value: T,
    min: T,
    max: T,
) -> Result<T, ParamError> {
    if value >= min && value <= max {
        Ok(value)
    } else {
        Err(ParamError::invalid(
            key,
            format!("{value} is outside [{min}, {max}]"),
        ))
    }
}

/// Checks `value > 0` and finite, naming `key` in the error.
pub fn check_positive(key: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError::invalid(
            key,
            format!("{value} must be a finite number > 0"),
        ))
    }
}

/// Checks that a topic name is absolute (`/rsu/...`): relative names in the root namespace become
/// `rt//x` in ros2-client.
pub fn check_absolute_topic(key: &str, topic: &str) -> Result<(), ParamError> {
    let ok = topic.starts_with('/')
        && topic.len() > 1
        && !topic.ends_with('/')
        && !topic.contains("//")
        && topic[1..].split('/').all(|part| {
            part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                && !part.starts_with(|c: char| c.is_ascii_digit())
        });
    if ok {
        Ok(())
    } else {
        Err(ParamError::invalid(
            key,
            format!("`{topic}` is not an absolute ROS topic name like /rsu/points"),
        ))
    }
}

/// Loads `node_name`'s params from a params file. See the module docs for the accepted shape.
///
/// `node_name` is the node's base name or fully qualified name (`discovery` or `/rsu/discovery`);
/// a base name alone stands for the node in the root namespace (plus the `/<base>` extension).
pub fn load_params<P: DeserializeOwned>(path: &Path, node_name: &str) -> Result<P, ParamError> {
    let text = read(path)?;
    load_params_from(&text, path, node_name)
}

/// [`load_params`] from YAML text (errors name the origin `<inline>`); useful in tests.
pub fn load_params_str<P: DeserializeOwned>(yaml: &str, node_name: &str) -> Result<P, ParamError> {
    load_params_from(yaml, Path::new("<inline>"), node_name)
}

/// Params from no file at all: every field takes its default (or the struct reports what is required).
pub fn default_params<P: DeserializeOwned>(node_name: &str) -> Result<P, ParamError> {
    params_from_mapping(Mapping::new(), node_name)
}

/// Loads `node_name`'s params from an optional params file, then applies ROS `-p name:=value`
/// overrides on top. [`load_params_files`] with zero or one file.
pub fn load_params_with_overrides<P: DeserializeOwned>(
    path: Option<&Path>,
    node_name: &str,
    overrides: &[(String, String)],
) -> Result<P, ParamError> {
    load_params_files(path.as_slice(), node_name, overrides)
}

/// Loads `node_name`'s params from several params files merged in order (a later file wins key by
/// key, as rcl merges repeated `--params-file`s), then applies the `-p name:=value` overrides after
/// all files (values parse as YAML, as rcl's `rcl_parse_yaml_value` does: `3`, `[1, 2]`, `text`;
/// dotted names address nested keys). An override written `node:name:=value` applies only when
/// `node` is the node's base name (rcl's node-name prefix). No files: defaults plus overrides.
pub fn load_params_files<P: DeserializeOwned>(
    paths: &[impl AsRef<Path>],
    node_name: &str,
    overrides: &[(String, String)],
) -> Result<P, ParamError> {
    let mut merged = merged_node_sections(paths, node_name)?;
    apply_overrides(&mut merged, &overrides_for(node_name, overrides))?;
    params_from_mapping(merged, node_name)
}

/// The `ros__parameters` that apply to `node_name` in each of `paths`, merged in file order (later
/// files win key by key). See the module docs for which sections apply.
pub fn merged_node_sections(
    paths: &[impl AsRef<Path>],
    node_name: &str,
) -> Result<Mapping, ParamError> {
    let mut merged = Mapping::new();
    for path in paths {
        let path = path.as_ref();
        let text = read(path)?;
        merge_into(&mut merged, node_section(&text, path, node_name)?);
    }
    Ok(merged)
}

/// The `-p` overrides that apply to `node_name`: those without a node-name prefix, and those whose
/// `prefix:` equals the node's base name (prefix removed).
pub fn overrides_for(node_name: &str, overrides: &[(String, String)]) -> Vec<(String, String)> {
    let base = base_name(node_name);
    overrides
        .iter()
        .filter_map(|(name, value)| match name.split_once(':') {
            Some((node, param)) if node == base => Some((param.to_owned(), value.clone())),
            Some(_) => None,
            None => Some((name.clone(), value.clone())),
        })
        .collect()
}

fn read(path: &Path) -> Result<String, ParamError> {
    std::fs::read_to_string(path).map_err(|source| ParamError::Read {
        path: path.to_owned(),
        source,
    })
}

fn base_name(node_name: &str) -> &str {
    node_name.rsplit('/').next().unwrap_or(node_name)
}

/// Sets each `(dotted name, YAML value)` in a `ros__parameters` mapping, creating nested mappings.
pub fn apply_overrides(
    mapping: &mut Mapping,
    overrides: &[(String, String)],
) -> Result<(), ParamError> {
    for (name, text) in overrides {
        let value: Value = serde_norway::from_str(text).map_err(|e| ParamError::Invalid {
            key: name.clone(),
            reason: format!("-p value {text:?} is not a YAML value: {e}"),
        })?;
        let parts: Vec<&str> = name.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(ParamError::invalid(
                name.clone(),
                "-p name has an empty component",
            ));
        }
        let mut cursor = &mut *mapping;
        for part in &parts[..parts.len() - 1] {
            let entry = cursor
                .entry(Value::String((*part).to_owned()))
                .or_insert_with(|| Value::Mapping(Mapping::new()));
            if !entry.is_mapping() {
                *entry = Value::Mapping(Mapping::new());
            }
            match entry {
                Value::Mapping(next) => cursor = next,
                _ => {
                    return Err(ParamError::invalid(
                        name.clone(),
                        "cannot nest under a scalar",
                    ));
                }
            }
        }
        if name != USE_SIM_TIME {
            cursor.insert(Value::String(parts[parts.len() - 1].to_owned()), value);
        }
    }
    Ok(())
}

fn load_params_from<P: DeserializeOwned>(
    yaml: &str,
    path: &Path,
    node_name: &str,
) -> Result<P, ParamError> {
    let merged = node_section(yaml, path, node_name)?;
    params_from_mapping(merged, node_name)
}

/// The merged `ros__parameters` mapping that applies to `node_name` (wildcard first, then the node).
pub fn node_section(yaml: &str, path: &Path, node_name: &str) -> Result<Mapping, ParamError> {
    let shape = |reason: String| ParamError::Shape {
        path: path.to_owned(),
        reason,
    };
    let doc: Value = serde_norway::from_str(yaml).map_err(|source| ParamError::Yaml {
        path: path.to_owned(),
        source,
    })?;
    let top = match doc {
        Value::Mapping(m) => m,
        Value::Null => Mapping::new(),
        other => {
            return Err(shape(format!(
                "top level must be a mapping of node names, found {}",
                kind(&other)
            )));
        }
    };
    let base = base_name(node_name);
    let fq = if node_name.starts_with('/') {
        node_name.to_owned()
    } else {
        format!("/{node_name}")
    };
    let mut wildcard = Vec::new();
    let mut own = Vec::new();
    for (key, section) in top {
        let Value::String(key) = key else {
            return Err(shape(format!("node key {key:?} is not a string")));
        };
        let Some(rank) = section_applies(&key, &fq, base) else {
            continue;
        };
        let Value::Mapping(mut section) = section else {
            return Err(shape(format!(
                "section `{key}` must be a mapping with `ros__parameters`"
            )));
        };
        let params = section
            .remove("ros__parameters")
            .unwrap_or(Value::Mapping(Mapping::new()));
        if let Some((extra, _)) = section.iter().next() {
            return Err(shape(format!(
                "section `{key}` has `{}` besides `ros__parameters`",
                display_key(extra)
            )));
        }
        let params = match params {
            Value::Mapping(m) => m,
            Value::Null => Mapping::new(),
            other => {
                return Err(shape(format!(
                    "`{key}.ros__parameters` must be a mapping, found {}",
                    kind(&other)
                )));
            }
        };
        match rank {
            SectionRank::Wildcard => wildcard.push(params),
            SectionRank::Exact => own.push(params),
        }
    }
    let mut merged = Mapping::new();
    for section in wildcard.into_iter().chain(own) {
        merge_into(&mut merged, section);
    }
    merged.remove(USE_SIM_TIME);
    Ok(merged)
}

/// How a params-file section key matched the node: wildcard sections apply before exact ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SectionRank {
    Wildcard,
    Exact,
}

/// Whether the section `key` applies to the node with fully qualified name `fq` (base name `base`),
/// as rclcpp matches it (leading `/` added, `*` one token, `**` any number of tokens), plus the
/// project's `/<base>`-in-any-namespace extension.
fn section_applies(key: &str, fq: &str, base: &str) -> Option<SectionRank> {
    let key = key.strip_prefix('/').unwrap_or(key);
    let pattern: Vec<&str> = key.split('/').collect();
    if pattern.iter().any(|t| t.contains('*')) {
        let name: Vec<&str> = fq.trim_start_matches('/').split('/').collect();
        return glob_tokens(&pattern, &name).then_some(SectionRank::Wildcard);
    }
    (key == fq.trim_start_matches('/') || key == base).then_some(SectionRank::Exact)
}

/// Token-wise match: `*` is exactly one token, `**` zero or more, anything else literal. A token that
/// mixes `*` with other characters (`ns*`) matches nothing, as no ROS name token contains `*`.
fn glob_tokens(pattern: &[&str], name: &[&str]) -> bool {
    match pattern.split_first() {
        None => name.is_empty(),
        Some((&"**", rest)) => (0..=name.len()).any(|skip| glob_tokens(rest, &name[skip..])),
        Some((&"*", rest)) => !name.is_empty() && glob_tokens(rest, &name[1..]),
        Some((literal, rest)) => {
            name.first() == Some(literal) && !literal.contains('*') && glob_tokens(rest, &name[1..])
        }
    }
}

/// Deserializes a params struct from a `ros__parameters` mapping, naming the offending key on error.
pub fn params_from_mapping<P: DeserializeOwned>(
    mapping: Mapping,
    node_name: &str,
) -> Result<P, ParamError> {
    match serde_norway::from_value::<P>(Value::Mapping(mapping.clone())) {
        Ok(p) => Ok(p),
        Err(err) => {
            let key = blame_key::<P>(&mapping, &[]).unwrap_or_else(|| "<params>".to_owned());
            Err(ParamError::Key {
                key,
                node: node_name.to_owned(),
                message: err.to_string(),
            })
        }
    }
}

/// Finds the dotted key to blame for a deserialization error: the first key (in file order) that fails
/// on its own, descending into nested mappings. Relies on `#[serde(default)]` so that one key alone is a
/// complete struct; returns `None` when no single key fails by itself (e.g. a missing required key).
fn blame_key<P: DeserializeOwned>(mapping: &Mapping, prefix: &[Value]) -> Option<String> {
    for (key, value) in mapping {
        let mut path = prefix.to_vec();
        path.push(key.clone());
        if serde_norway::from_value::<P>(nest(&path, value.clone())).is_ok() {
            continue;
        }
        if let Value::Mapping(inner) = value
            && let Some(deeper) = blame_key::<P>(inner, &path)
        {
            return Some(deeper);
        }
        return Some(path.iter().map(display_key).collect::<Vec<_>>().join("."));
    }
    None
}

/// `{p0: {p1: ... {pn: leaf}}}`.
fn nest(path: &[Value], leaf: Value) -> Value {
    path.iter().rev().fold(leaf, |acc, key| {
        let mut m = Mapping::new();
        m.insert(key.clone(), acc);
        Value::Mapping(m)
    })
}

/// Overlays `over` on `base`, merging nested mappings key by key.
pub fn merge_into(base: &mut Mapping, over: Mapping) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(Value::Mapping(b)), Value::Mapping(o)) => merge_into(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn display_key(key: &Value) -> String {
    match key {
        Value::String(s) => s.clone(),
        other => serde_norway::to_string(other)
            .map(|s| s.trim().to_owned())
            .unwrap_or_else(|_| format!("{other:?}")),
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a bool",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Sequence(_) => "a list",
        Value::Mapping(_) => "a mapping",
        Value::Tagged(_) => "a tagged value",
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Sync {
        max_gap_ms: u32,
        topics: Vec<String>,
    }
    impl Default for Sync {
        fn default() -> Self {
            Self {
                max_gap_ms: 50,
                topics: vec!["/a".into()],
            }
        }
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Demo {
        rate_hz: f64,
        window_frames: u32,
        output_topic: String,
        sync: Sync,
    }
    impl Default for Demo {
        fn default() -> Self {
            Self {
                rate_hz: 10.0,
                window_frames: 3,
                output_topic: "/rsu/out".into(),
                sync: Sync::default(),
            }
        }
    }
    impl Validate for Demo {
        type Valid = Demo;
        fn validate(self) -> Result<Demo, ParamError> {
            check_positive("rate_hz", self.rate_hz)?;
            check_range("window_frames", self.window_frames, 1, 10)?;
            check_absolute_topic("output_topic", &self.output_topic)?;
            Ok(self)
        }
    }

    #[test]
    fn wildcard_section_applies_to_any_node() {
        let p: Demo =
            load_params_str("/**:\n  ros__parameters:\n    rate_hz: 5.0\n", "discovery").unwrap();
        assert_eq!(p.rate_hz, 5.0);
        assert_eq!(p.window_frames, 3, "absent key keeps its default");
    }

    #[test]
    fn other_nodes_sections_are_ignored() {
        let yaml = "/tracker:\n  ros__parameters:\n    rate_hz: 1.0\n    not_a_demo_key: 3\n\
                    /discovery:\n  ros__parameters:\n    window_frames: 7\n";
        let p: Demo = load_params_str(yaml, "discovery").unwrap();
        assert_eq!(p.rate_hz, 10.0);
        assert_eq!(p.window_frames, 7);
    }

    #[test]
    fn node_section_overrides_wildcard_and_merges_nested_keys() {
        let yaml = "/**:\n  ros__parameters:\n    rate_hz: 2.0\n    sync: {max_gap_ms: 10, topics: [/x, /y]}\n\
                    /rsu/discovery:\n  ros__parameters:\n    rate_hz: 4.0\n    sync: {max_gap_ms: 20}\n";
        let p: Demo = load_params_str(yaml, "/rsu/discovery").unwrap();
        assert_eq!(p.rate_hz, 4.0);
        assert_eq!(
            p.sync,
            Sync {
                max_gap_ms: 20,
                topics: vec!["/x".into(), "/y".into()]
            }
        );
    }

    #[test]
    fn bare_and_slashed_base_names_both_match() {
        for key in ["discovery", "/discovery"] {
            let yaml = format!("{key}:\n  ros__parameters:\n    window_frames: 2\n");
            let p: Demo = load_params_str(&yaml, "/rsu/discovery").unwrap();
            assert_eq!(p.window_frames, 2, "key {key}");
        }
    }

    #[test]
    fn unknown_key_is_rejected_naming_it() {
        let err = load_params_str::<Demo>(
            "/**:\n  ros__parameters:\n    rate_hz: 1.0\n    windw_frames: 2\n",
            "d",
        )
        .unwrap_err();
        assert_eq!(err.key(), Some("windw_frames"), "{err}");
        assert!(err.to_string().contains("windw_frames"), "{err}");
    }

    #[test]
    fn unknown_nested_key_is_rejected_with_dotted_name() {
        let err = load_params_str::<Demo>(
            "/**:\n  ros__parameters:\n    sync: {max_gap_ms: 1, typo: 2}\n",
            "d",
        )
        .unwrap_err();
        assert_eq!(err.key(), Some("sync.typo"), "{err}");
    }

    #[test]
    fn wrong_type_is_rejected_naming_the_key() {
        let err =
            load_params_str::<Demo>("/**:\n  ros__parameters:\n    window_frames: many\n", "d")
                .unwrap_err();
        assert_eq!(err.key(), Some("window_frames"), "{err}");
    }

    #[test]
    fn out_of_range_value_is_named_by_validate() {
        let p: Demo =
            load_params_str("/**:\n  ros__parameters:\n    window_frames: 11\n", "d").unwrap();
        let err = p.validate().unwrap_err();
        assert_eq!(err.key(), Some("window_frames"));
        assert!(err.to_string().contains("11"), "{err}");
        let p: Demo =
            load_params_str("/**:\n  ros__parameters:\n    rate_hz: -1.0\n", "d").unwrap();
        assert_eq!(p.validate().unwrap_err().key(), Some("rate_hz"));
    }

    #[test]
    fn relative_topic_is_rejected() {
        for bad in [
            "rsu/out",
            "/",
            "/rsu//out",
            "/rsu/out/",
            "/rsu/1out",
            "/rsu/o-t",
        ] {
            assert!(check_absolute_topic("output_topic", bad).is_err(), "{bad}");
        }
        assert!(check_absolute_topic("output_topic", "/rsu/lidar_1/points").is_ok());
    }

    #[test]
    fn use_sim_time_is_accepted_and_not_passed_to_the_struct() {
        let p: Demo =
            load_params_str("/**:\n  ros__parameters:\n    use_sim_time: true\n", "d").unwrap();
        assert_eq!(p, Demo::default());
    }

    #[test]
    fn malformed_shapes_are_shape_errors() {
        for yaml in [
            "- a\n- b\n",
            "/**:\n  ros__parameters: 3\n",
            "/**:\n  params: {}\n",
            "/**: 5\n",
        ] {
            let err = load_params_str::<Demo>(yaml, "d").unwrap_err();
            assert!(matches!(err, ParamError::Shape { .. }), "{yaml:?}: {err}");
        }
        assert!(matches!(
            load_params_str::<Demo>("a: [", "d").unwrap_err(),
            ParamError::Yaml { .. }
        ));
    }

    #[test]
    fn empty_file_and_no_file_give_defaults() {
        assert_eq!(load_params_str::<Demo>("", "d").unwrap(), Demo::default());
        assert_eq!(default_params::<Demo>("d").unwrap(), Demo::default());
    }

    #[test]
    fn ros_p_overrides_win_over_the_file_and_unknown_ones_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.yaml");
        std::fs::write(
            &path,
            "/**:\n  ros__parameters:\n    rate_hz: 2.0\n    window_frames: 4\n",
        )
        .unwrap();
        let o = |k: &str, v: &str| (k.to_owned(), v.to_owned());
        let p: Demo = load_params_with_overrides(
            Some(&path),
            "d",
            &[
                o("rate_hz", "7.5"),
                o("sync.max_gap_ms", "9"),
                o("output_topic", "/rsu/x"),
            ],
        )
        .unwrap();
        assert_eq!((p.rate_hz, p.window_frames, p.sync.max_gap_ms), (7.5, 4, 9));
        assert_eq!(p.output_topic, "/rsu/x");
        let err = load_params_with_overrides::<Demo>(None, "d", &[o("rate_hzz", "1")]).unwrap_err();
        assert_eq!(err.key(), Some("rate_hzz"));
        let err = load_params_with_overrides::<Demo>(None, "d", &[o("sync..x", "1")]).unwrap_err();
        assert_eq!(err.key(), Some("sync..x"));
    }

    #[test]
    fn missing_file_is_a_read_error_naming_the_path() {
        let err = load_params::<Demo>(Path::new("/nonexistent/p.yaml"), "d").unwrap_err();
        assert!(matches!(err, ParamError::Read { .. }));
        assert!(err.to_string().contains("/nonexistent/p.yaml"));
    }

    #[test]
    fn loads_from_a_file_on_disk() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.yaml");
        std::fs::write(&path, "/d:\n  ros__parameters:\n    rate_hz: 20.0 # Hz\n").unwrap();
        let p: Demo = load_params(&path, "d").unwrap();
        assert_eq!(p.rate_hz, 20.0);
    }

    fn write(dir: &tempfile::TempDir, name: &str, yaml: &str) -> PathBuf {
        let path = dir.path().join(name);
        std::fs::write(&path, yaml).unwrap();
        path
    }

    fn o(k: &str, v: &str) -> (String, String) {
        (k.to_owned(), v.to_owned())
    }

    #[test]
    fn later_file_overrides_an_earlier_one_key_by_key() {
        let dir = tempfile::tempdir().unwrap();
        let a = write(
            &dir,
            "a.yaml",
            "/**:\n  ros__parameters:\n    rate_hz: 2.0\n    window_frames: 4\n    sync: {max_gap_ms: 10, topics: [/x]}\n",
        );
        let b = write(
            &dir,
            "b.yaml",
            "/rsu/d:\n  ros__parameters:\n    rate_hz: 8.0\n    sync: {max_gap_ms: 30}\n",
        );
        let p: Demo = load_params_files(&[&a, &b], "/rsu/d", &[]).unwrap();
        assert_eq!((p.rate_hz, p.window_frames), (8.0, 4));
        assert_eq!(p.sync.max_gap_ms, 30);
        assert_eq!(p.sync.topics, ["/x"], "nested keys merge across files too");
        // Reversed: the later file's wildcard beats the earlier file's own section.
        let p: Demo = load_params_files(&[&b, &a], "/rsu/d", &[]).unwrap();
        assert_eq!((p.rate_hz, p.sync.max_gap_ms), (2.0, 10));
    }

    #[test]
    fn ros_p_wins_over_every_file_whatever_its_section() {
        let dir = tempfile::tempdir().unwrap();
        let a = write(
            &dir,
            "a.yaml",
            "/rsu/d:\n  ros__parameters:\n    rate_hz: 2.0\n",
        );
        let p: Demo = load_params_files(
            &[&a],
            "/rsu/d",
            &[o("rate_hz", "9.0"), o("window_frames", "5")],
        )
        .unwrap();
        assert_eq!((p.rate_hz, p.window_frames), (9.0, 5));
    }

    #[test]
    fn ros_p_values_parse_as_yaml_like_rcl() {
        let p: Demo = load_params_files(
            &[] as &[&Path],
            "d",
            &[
                o("sync.max_gap_ms", "3"),
                o("sync.topics", "[/a, /b]"),
                o("output_topic", "/rsu/text"),
            ],
        )
        .unwrap();
        assert_eq!(p.sync.max_gap_ms, 3);
        assert_eq!(p.sync.topics, ["/a", "/b"]);
        assert_eq!(p.output_topic, "/rsu/text");
        let err = load_params_files::<Demo>(&[] as &[&Path], "d", &[o("window_frames", "[1, 2]")])
            .unwrap_err();
        assert_eq!(
            err.key(),
            Some("window_frames"),
            "a list where a number goes: {err}"
        );
    }

    #[test]
    fn node_prefixed_ros_p_applies_only_to_that_node() {
        let overrides = [o("rsu_tracker:rate_hz", "3.0"), o("window_frames", "2")];
        let t: Demo = load_params_files(&[] as &[&Path], "/rsu/rsu_tracker", &overrides).unwrap();
        assert_eq!((t.rate_hz, t.window_frames), (3.0, 2));
        let d: Demo = load_params_files(&[] as &[&Path], "/rsu/rsu_discovery", &overrides).unwrap();
        assert_eq!((d.rate_hz, d.window_frames), (10.0, 2));
    }

    #[test]
    fn wildcard_sections_match_the_fully_qualified_name_as_rclcpp_does() {
        let applies = |key: &str, fq: &str| {
            let yaml = format!("\"{key}\":\n  ros__parameters:\n    window_frames: 9\n");
            load_params_str::<Demo>(&yaml, fq).unwrap().window_frames == 9
        };
        for (key, fq) in [
            ("/**", "/rsu/d"),
            ("**", "/d"),
            ("/**/d", "/rsu/d"),
            ("/**/d", "/d"),
            ("/**/d", "/a/b/d"),
            ("/rsu/*", "/rsu/d"),
            ("/*", "/d"),
            ("/rsu/**", "/rsu/d"),
            ("/rsu/**", "/rsu/x/d"),
            ("/rsu/d/**", "/rsu/d"),
            ("/*/d", "/rsu/d"),
        ] {
            assert!(applies(key, fq), "{key} should apply to {fq}");
        }
        for (key, fq) in [
            ("/other/*", "/rsu/d"),
            ("/*", "/rsu/d"),
            ("/rsu/*", "/rsu/x/d"),
            ("/**/e", "/rsu/d"),
            ("/rsu/d*", "/rsu/d"),
            ("/other/d", "/rsu/d"),
            ("/*/d", "/d"),
        ] {
            assert!(!applies(key, fq), "{key} should not apply to {fq}");
        }
    }

    #[test]
    fn exact_section_beats_a_wildcard_written_after_it() {
        let yaml = "/rsu/d:\n  ros__parameters:\n    rate_hz: 4.0\n\
                    /rsu/*:\n  ros__parameters:\n    rate_hz: 1.0\n    window_frames: 6\n";
        let p: Demo = load_params_str(yaml, "/rsu/d").unwrap();
        assert_eq!((p.rate_hz, p.window_frames), (4.0, 6));
    }
}
