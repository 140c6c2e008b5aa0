//! The error of a mock-robot setting out of its range.

/// A mock-robot setting (`[mock_fri]` of `hil.toml`) out of its range; the message names the key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidConfig(pub String);

/// Why `hil.toml` did not load.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HilConfigError {
    /// Not TOML, or a key unknown to the schema (the message names it).
    #[error(transparent)]
    Parse(#[from] toml::de::Error),
    /// A value out of its range.
    #[error(transparent)]
    Invalid(#[from] InvalidConfig),
}
