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
}
