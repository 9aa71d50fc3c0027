//! Errors of the evaluation layer.

use std::path::PathBuf;

/// Everything that can go wrong while running a protocol.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A results or config file could not be read or written.
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },

    /// A config file is invalid.
    #[error("{file}: field `{field}`: {reason}")]
    Config {
        file: PathBuf,
        field: String,
        reason: String,
    },

    /// The results folder holds seeds of a different configuration.
    #[error(
        "{path} was written by a different configuration; rerun with --fresh to discard those results"
    )]
    StaleResults { path: PathBuf },

    /// A fit in csa-core failed.
    #[error("fit failed: {reason}")]
    Fit { reason: String },

    /// The simulation failed outside an episode (loading, probing).
    #[error("simulation: {reason}")]
    Simulation { reason: String },

    /// A figure could not be drawn.
    #[error("figure {path}: {reason}")]
    Figure { path: PathBuf, reason: String },
}
