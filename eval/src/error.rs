//! Errors of the evaluation layer. Each variant keeps the error it wraps as its
//! `#[source]`, so a binary prints the whole chain.

use std::path::PathBuf;

/// Everything that can go wrong while running a protocol.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A results or config file could not be read or written.
    #[error("{path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// A file could not be encoded or decoded (JSON, PNG, GIF).
    #[error("{path}: {what}")]
    Encode {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },

    /// A config file is not valid TOML or does not match the config's fields.
    #[error("{file}: {field}")]
    ConfigSyntax {
        file: PathBuf,
        /// The table it was read from (`(file)` for the top level).
        field: String,
        #[source]
        source: Box<toml::de::Error>,
    },

    /// A config file's ShiftSpec is invalid.
    #[error("{file}: field `shift.{field}`")]
    Spec {
        file: PathBuf,
        field: String,
        #[source]
        source: csa_core::CsaError,
    },

    /// A config file breaks a rule of its protocol kind.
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

    /// Units of a run failed; the others were computed and kept.
    #[error("{} unit(s) of {dir} failed:\n  {}", failed.len(), failed.join("\n  "))]
    UnitsFailed { dir: PathBuf, failed: Vec<String> },

    /// A seed file that does not parse (truncated, edited, from another version): the unit
    /// is recomputed alone once the file is gone.
    #[error(
        "{path}: unreadable seed file ({source}); delete it and rerun the same command: only \
         this unit is recomputed, the others resume from their seed files"
    )]
    UnreadableSeed {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },

    /// A merge found units without seed files.
    #[error("{dir}: {} unit(s) have no seed file yet: {}", units.len(), units.join(", "))]
    UnitsMissing { dir: PathBuf, units: Vec<String> },

    /// The Slurm backend could not submit, or jobs it submitted did not all complete.
    #[error("slurm: {0}")]
    Slurm(String),

    /// A fit or an arm in csa-core failed.
    #[error("fit failed")]
    Fit(#[from] csa_core::CsaError),

    /// The simulation failed outside an episode (loading, probing).
    #[error("simulation")]
    Simulation(#[from] tasks::TaskError),

    /// A learned model could not be trained.
    #[error("model")]
    Model(#[from] models::ModelError),

    /// A behaviour-cloning policy that does not fit its controller or data.
    #[error("behaviour cloning: {0}")]
    Bc(String),
    /// A figure could not be drawn.
    #[error("figure {path}: {reason}")]
    Figure { path: PathBuf, reason: String },
    /// A measured number a document's prose asks for (`{{PROTOCOL:PATH}}`) cannot be read.
    #[error("{doc}: measured number {{{{{placeholder}}}}}: {reason}")]
    MeasuredNumber {
        doc: PathBuf,
        placeholder: String,
        reason: String,
    },
    /// A document template names a part (`{{@NAME}}`) that nothing supplies.
    #[error("{doc}: template part {{{{@{part}}}}}: {reason}")]
    DocPart {
        doc: PathBuf,
        part: String,
        reason: String,
    },
}

impl EvalError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> EvalError {
        let path = path.into();
        move |source| EvalError::Io { path, source }
    }

    pub(crate) fn encode<E: std::error::Error + Send + Sync + 'static>(
        path: impl Into<PathBuf>,
        what: &'static str,
    ) -> impl FnOnce(E) -> EvalError {
        let path = path.into();
        move |source| EvalError::Encode {
            path,
            what,
            source: Box::new(source),
        }
    }
}

/// An error and its sources on one line, as the binaries print them.
pub fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(s) = source {
        text += &format!(": {s}");
        source = s.source();
    }
    text
}
