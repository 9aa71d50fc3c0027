//! Errors of this crate.

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A feature that this crate will own but does not implement yet.
    #[error("{what} is not implemented yet")]
    NotImplemented { what: &'static str },
    /// Training data that cannot fit the model, and why.
    #[error("cannot train {model}: {reason}")]
    BadTrainingData { model: &'static str, reason: String },
    /// A training or architecture setting out of range.
    #[error("bad setting `{field}`: {reason}")]
    BadSetting { field: &'static str, reason: String },
    /// An input the policy cannot take (its width, or nothing to average).
    #[error("policy input: {reason}")]
    BadInput { reason: String },
    /// The tensor library failed.
    #[error("{context}: {reason}")]
    Backend {
        context: &'static str,
        reason: String,
    },
    /// A policy file that cannot be read or written.
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
}
