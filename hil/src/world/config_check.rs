//! Range checks shared by the scene, gripper and vision configurations, and the error that names
//! the offending key of `config/scene.toml`.

/// Errors from loading or validating `config/scene.toml`.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The path that was read.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema (unknown keys are rejected here; the
    /// message names the key).
    #[error("scene config: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value parsed but is out of its physical range.
    #[error("scene config: `{key}` {reason}")]
    Invalid {
        /// Dotted key, e.g. `gripper.close_time_s`.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

pub(crate) fn invalid(key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// Checks that a value is finite and strictly positive.
pub(crate) fn check_positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be finite and > 0, got {v}")))
    }
}

/// Checks that a value is finite and `≥ 0`.
pub(crate) fn check_non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be finite and >= 0, got {v}")))
    }
}

/// Checks that a probability lies in `[0, 1]`.
pub(crate) fn check_probability(key: &str, v: f64) -> Result<(), ConfigError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("must be a probability in [0, 1], got {v}"),
        ))
    }
}

/// Checks that `[lo, hi]` is a finite, non-empty interval.
pub(crate) fn check_range(key: &str, r: [f64; 2]) -> Result<(), ConfigError> {
    let [lo, hi] = r;
    if lo.is_finite() && hi.is_finite() && lo <= hi {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("must be [min, max] with min <= max, got {r:?}"),
        ))
    }
}
