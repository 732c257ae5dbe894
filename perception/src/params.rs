//! The one validation convention of every params struct: `fn validate(&self) -> Result<(),
//! ParamError>`, where the error names the offending key, its value and the allowed range.
//!
//! A struct names its own fields (`eps_m`); a struct that holds another prefixes the inner error's
//! key with the field name ([`ParamError::under`]), so the error of a node's params names the full
//! dotted key as it is written in the params file (`discovery.multi_scale.eps_m`). Values outside
//! the range are errors, never clamped.

use std::fmt::Display;

/// A parameter out of its range (or inconsistent with another one).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("parameter `{key}` = {value}: must be {allowed}")]
pub struct ParamError {
    /// Dotted key, relative to the struct that reported it until prefixed by its holders.
    pub key: String,
    /// The rejected value, as written.
    pub value: String,
    /// The allowed range or relation (`in (0, 1]`, `at least 1`, `at most max_length_m`).
    pub allowed: String,
}

impl ParamError {
    /// An error for `key` holding `value`, which must be `allowed`.
    pub fn new(key: impl Into<String>, value: impl Display, allowed: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// The same error seen from the struct that holds the reporting one in field `prefix`.
    #[must_use]
    pub fn under(mut self, prefix: &str) -> Self {
        self.key = format!("{prefix}.{}", self.key);
        self
    }
}

/// `Result` of a validation.
pub type ParamResult = Result<(), ParamError>;

/// `value` must be finite and > 0.
pub fn positive(key: &str, value: f64) -> ParamResult {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(key, value, "finite and > 0"))
    }
}

/// `value` must be finite and >= 0.
pub fn non_negative(key: &str, value: f64) -> ParamResult {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(key, value, "finite and >= 0"))
    }
}

/// `min <= value <= max`.
pub fn in_range(key: &str, value: f64, min: f64, max: f64) -> ParamResult {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(ParamError::new(key, value, format!("in [{min}, {max}]")))
    }
}

/// `min < value <= max`.
pub fn in_range_open_min(key: &str, value: f64, min: f64, max: f64) -> ParamResult {
    if value > min && value <= max {
        Ok(())
    } else {
        Err(ParamError::new(key, value, format!("in ({min}, {max}]")))
    }
}

/// A count of at least `min`.
pub fn at_least(key: &str, value: u64, min: u64) -> ParamResult {
    if value >= min {
        Ok(())
    } else {
        Err(ParamError::new(key, value, format!("at least {min}")))
    }
}

/// `low <= high` for two keys of one struct (`low_key` is blamed).
pub fn ordered(low_key: &str, low: f64, high_key: &str, high: f64) -> ParamResult {
    if low <= high {
        Ok(())
    } else {
        Err(ParamError::new(
            low_key,
            low,
            format!("at most `{high_key}` ({high})"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_error_names_the_full_dotted_key() {
        let e = positive("eps_m", 0.0)
            .unwrap_err()
            .under("multi_scale")
            .under("discovery");
        assert_eq!(e.key, "discovery.multi_scale.eps_m");
        assert_eq!(
            e.to_string(),
            "parameter `discovery.multi_scale.eps_m` = 0: must be finite and > 0"
        );
    }

    #[test]
    fn bounds_are_inclusive_where_documented() {
        assert!(in_range("q", 1.0, 0.0, 1.0).is_ok());
        assert!(in_range("q", 1.01, 0.0, 1.0).is_err());
        assert!(in_range_open_min("q", 0.0, 0.0, 1.0).is_err());
        assert!(in_range("q", f64::NAN, 0.0, 1.0).is_err());
        assert!(at_least("n", 0, 1).is_err());
        assert!(ordered("lo", 2.0, "hi", 1.0).is_err());
    }
}
