//! Typed params <-> ROS parameters (dotted names, `ParameterValue`), so the same values a node loaded
//! from its params file are declared on the ros2-client `Node` and `ros2 param list` / `get` see them.

use std::collections::BTreeMap;

use ros2_client::ParameterValue;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_norway::{Mapping, Number, Value};

use crate::params::{ParamError, params_from_mapping};

/// A params struct could not be expressed as ROS parameters.
#[derive(Debug, thiserror::Error)]
pub enum ParamsToRosError {
    /// serde could not serialize the struct.
    #[error("cannot serialize params: {0}")]
    Serialize(#[from] serde_norway::Error),
    /// The struct is not a mapping at the top level.
    #[error("params must serialize to a mapping of names")]
    NotAMapping,
    /// A value has no ROS parameter type (e.g. a list of mappings, a mixed list, an integer above i64).
    #[error("parameter `{key}` has no ROS parameter type: {reason}")]
    Unsupported {
        /// Dotted parameter name.
        key: String,
        /// What kind of value it is.
        reason: String,
    },
}

/// Flattens a params struct into ROS parameters, sorted by dotted name.
///
/// Nested structs become dotted names (`sync.max_gap_ms`); `None` becomes `NotSet`; lists become typed
/// arrays (an empty list is declared `NotSet`, since ROS cannot type it).
pub fn to_ros_parameters<P: Serialize>(
    params: &P,
) -> Result<BTreeMap<String, ParameterValue>, ParamsToRosError> {
    let Value::Mapping(top) = serde_norway::to_value(params)? else {
        return Err(ParamsToRosError::NotAMapping);
    };
    let mut out = BTreeMap::new();
    flatten(&top, "", &mut out)?;
    Ok(out)
}

fn flatten(
    m: &Mapping,
    prefix: &str,
    out: &mut BTreeMap<String, ParameterValue>,
) -> Result<(), ParamsToRosError> {
    for (key, value) in m {
        let key = match key {
            Value::String(s) => s.clone(),
            Value::Number(n) => n.to_string(),
            Value::Bool(b) => b.to_string(),
            _ => {
                return Err(ParamsToRosError::Unsupported {
                    key: format!("{prefix}?"),
                    reason: "non-scalar key".into(),
                });
            }
        };
        let name = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        if let Value::Mapping(inner) = value {
            flatten(inner, &name, out)?;
        } else {
            let pv = to_value(&name, value)?;
            out.insert(name, pv);
        }
    }
    Ok(())
}

fn to_value(key: &str, v: &Value) -> Result<ParameterValue, ParamsToRosError> {
    let unsupported = |reason: &str| ParamsToRosError::Unsupported {
        key: key.to_owned(),
        reason: reason.to_owned(),
    };
    Ok(match v {
        Value::Null => ParameterValue::NotSet,
        Value::Bool(b) => ParameterValue::Boolean(*b),
        Value::Number(n) => number(n).ok_or_else(|| unsupported("integer does not fit i64"))?,
        Value::String(s) => ParameterValue::String(s.clone()),
        Value::Tagged(t) => to_value(key, &t.value)?,
        Value::Mapping(_) => return Err(unsupported("nested mapping")),
        Value::Sequence(items) if items.is_empty() => ParameterValue::NotSet,
        Value::Sequence(items) => {
            if let Some(v) = items.iter().map(Value::as_bool).collect::<Option<Vec<_>>>() {
                ParameterValue::BooleanArray(v)
            } else if let Some(v) = items.iter().map(Value::as_i64).collect::<Option<Vec<_>>>() {
                ParameterValue::IntegerArray(v)
            } else if let Some(v) = items.iter().map(Value::as_f64).collect::<Option<Vec<_>>>() {
                ParameterValue::DoubleArray(v)
            } else if let Some(v) = items
                .iter()
                .map(|i| i.as_str().map(str::to_owned))
                .collect::<Option<Vec<_>>>()
            {
                ParameterValue::StringArray(v)
            } else {
                return Err(unsupported("list of mixed or non-scalar items"));
            }
        }
    })
}

fn number(n: &Number) -> Option<ParameterValue> {
    if let Some(i) = n.as_i64() {
        Some(ParameterValue::Integer(i))
    } else if n.is_f64() {
        n.as_f64().map(ParameterValue::Double)
    } else {
        None
    }
}

/// The inverse of [`to_ros_parameters`]: rebuilds the nested mapping from dotted names (`NotSet` is
/// omitted, so the field takes its default) and deserializes the params struct, naming a bad key.
pub fn from_ros_parameters<P: DeserializeOwned>(
    params: &BTreeMap<String, ParameterValue>,
    node_name: &str,
) -> Result<P, ParamError> {
    let mut top = Mapping::new();
    for (name, value) in params {
        let Some(value) = from_value(value) else {
            continue;
        };
        let mut parts: Vec<&str> = name.split('.').collect();
        let Some(leaf) = parts.pop() else { continue };
        let mut cursor = &mut top;
        for part in parts {
            let entry = cursor
                .entry(Value::String(part.to_owned()))
                .or_insert_with(|| Value::Mapping(Mapping::new()));
            if !entry.is_mapping() {
                *entry = Value::Mapping(Mapping::new());
            }
            let Value::Mapping(next) = entry else {
                unreachable!("just made it a mapping")
            };
            cursor = next;
        }
        cursor.insert(Value::String(leaf.to_owned()), value);
    }
    params_from_mapping(top, node_name)
}

fn from_value(v: &ParameterValue) -> Option<Value> {
    let seq = |it: Vec<Value>| Some(Value::Sequence(it));
    match v {
        ParameterValue::NotSet => None,
        ParameterValue::Boolean(b) => Some(Value::Bool(*b)),
        ParameterValue::Integer(i) => Some(Value::Number((*i).into())),
        ParameterValue::Double(d) => Some(Value::Number((*d).into())),
        ParameterValue::String(s) => Some(Value::String(s.clone())),
        ParameterValue::ByteArray(b) => seq(b.iter().map(|x| Value::Number((*x).into())).collect()),
        ParameterValue::BooleanArray(b) => seq(b.iter().map(|x| Value::Bool(*x)).collect()),
        ParameterValue::IntegerArray(b) => {
            seq(b.iter().map(|x| Value::Number((*x).into())).collect())
        }
        ParameterValue::DoubleArray(b) => {
            seq(b.iter().map(|x| Value::Number((*x).into())).collect())
        }
        ParameterValue::StringArray(b) => seq(b.iter().map(|x| Value::String(x.clone())).collect()),
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        max_gap_ms: u32,
        weights: Vec<f64>,
    }
    impl Default for Inner {
        fn default() -> Self {
            Self {
                max_gap_ms: 50,
                weights: vec![0.5, 1.0],
            }
        }
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Outer {
        topics: Vec<String>,
        enabled: bool,
        eps_m: f64,
        label: Option<String>,
        sync: Inner,
    }
    impl Default for Outer {
        fn default() -> Self {
            Self {
                topics: vec!["/a".into(), "/b".into()],
                enabled: true,
                eps_m: 0.25,
                label: None,
                sync: Inner::default(),
            }
        }
    }

    #[test]
    fn nested_struct_flattens_to_sorted_dotted_names_with_ros_types() {
        let ros = to_ros_parameters(&Outer::default()).unwrap();
        let names: Vec<&str> = ros.keys().map(String::as_str).collect();
        assert_eq!(
            names,
            [
                "enabled",
                "eps_m",
                "label",
                "sync.max_gap_ms",
                "sync.weights",
                "topics"
            ]
        );
        assert_eq!(ros["enabled"], ParameterValue::Boolean(true));
        assert_eq!(ros["eps_m"], ParameterValue::Double(0.25));
        assert_eq!(ros["label"], ParameterValue::NotSet);
        assert_eq!(ros["sync.max_gap_ms"], ParameterValue::Integer(50));
        assert_eq!(
            ros["sync.weights"],
            ParameterValue::DoubleArray(vec![0.5, 1.0])
        );
        assert_eq!(
            ros["topics"],
            ParameterValue::StringArray(vec!["/a".into(), "/b".into()])
        );
    }

    #[test]
    fn ros_parameters_round_trip_to_the_struct() {
        let p = Outer {
            label: Some("x".into()),
            sync: Inner {
                max_gap_ms: 7,
                ..Inner::default()
            },
            ..Outer::default()
        };
        let ros = to_ros_parameters(&p).unwrap();
        let back: Outer = from_ros_parameters(&ros, "n").unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn wrongly_typed_ros_parameter_names_its_key() {
        let mut ros = to_ros_parameters(&Outer::default()).unwrap();
        ros.insert(
            "sync.max_gap_ms".into(),
            ParameterValue::String("soon".into()),
        );
        let err = from_ros_parameters::<Outer>(&ros, "n").unwrap_err();
        assert_eq!(err.key(), Some("sync.max_gap_ms"), "{err}");
    }

    #[test]
    fn mixed_list_is_unsupported_naming_the_key() {
        #[derive(Serialize)]
        struct Bad {
            mixed: Vec<Value>,
        }
        let bad = Bad {
            mixed: vec![Value::Bool(true), Value::String("x".into())],
        };
        let err = to_ros_parameters(&bad).unwrap_err();
        assert!(
            matches!(&err, ParamsToRosError::Unsupported { key, .. } if key == "mixed"),
            "{err}"
        );
    }
}
