//! Errors of this crate.

/// Everything that can go wrong in this crate.
///
/// Spec variants name the offending field as a dotted path (`dynamics.object_mass`,
/// `policy.scale[1]`) so a user can find it in the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CsaError {
    /// The TOML text could not be parsed or a value has the wrong type.
    #[error("invalid shift spec toml: {reason}")]
    Toml { reason: String },

    /// A top-level key that is not one of the factors (`observation`, `policy`, `dynamics`).
    #[error("unknown factor `{field}`: expected observation, policy or dynamics")]
    UnknownFactor { field: String },

    /// A key inside a factor that this crate does not know.
    #[error("unknown field `{field}`: expected one of {expected}")]
    UnknownField { field: String, expected: String },

    /// A factor table that names no kind, which almost always means a typo.
    #[error("factor `{field}` is present but names no kind")]
    EmptyFactor { field: String },

    /// A value that must be a finite number is NaN or infinite.
    #[error("`{field}` must be finite, got {value}")]
    NonFinite { field: String, value: f64 },

    /// A multiplier or gain that must be strictly positive.
    #[error("`{field}` must be positive, got {value}")]
    NonPositive { field: String, value: f64 },

    /// A sampled range with `min > max`.
    #[error("`{field}` has min {min} greater than max {max}")]
    InvalidRange { field: String, min: f64, max: f64 },

    /// An action delay below zero.
    #[error("`{field}` must be a non-negative number of control steps, got {value}")]
    NegativeDelay { field: String, value: i64 },

    /// Vectors or matrices whose lengths disagree.
    #[error("`{field}` has length {found}, expected {expected}")]
    DimensionMismatch {
        field: String,
        expected: usize,
        found: usize,
    },

    /// Two fields that cannot both be given.
    #[error("`{field}` cannot be combined with `{other}`")]
    ConflictingFields { field: String, other: String },

    /// A policy remap that cannot be inverted (singular, or worse conditioned than the limit).
    #[error("`{field}` is not invertible: {reason}")]
    NotInvertible { field: String, reason: String },

    /// Any other field-level problem.
    #[error("invalid field `{field}`: {reason}")]
    InvalidField { field: String, reason: String },

    /// A mask name that is not one of `source`, `obs`, `pol`, `dyn`, `obs+pol`, ...
    #[error("unknown mask `{name}`: expected factors joined by `+` (obs, pol, dyn) or `source`")]
    UnknownMask { name: String },

    /// An attempt to fit or tune on a held-out mix of the factor-family holdout.
    #[error("mask `{mask}` is held out: it may not be used to fit or tune operators")]
    HeldOutMask { mask: String },

    /// Data whose shape does not match what the operation needs.
    #[error("{what}: expected {expected}, found {found}")]
    ShapeMismatch {
        what: String,
        expected: usize,
        found: usize,
    },

    /// Too few samples for a fit.
    #[error("{what}: need at least {needed} samples, got {found}")]
    NotEnoughData {
        what: String,
        needed: usize,
        found: usize,
    },

    /// A linear system that could not be solved (not positive definite, no convergence).
    #[error("{what}: linear system is singular or could not be factorized")]
    SingularSystem { what: String },

    /// A function argument outside its domain.
    #[error("invalid argument `{name}`: {reason}")]
    InvalidArgument { name: String, reason: String },

    /// The simulator side failed while producing probes or stepping a plant.
    #[error("{stage} failed")]
    Probe {
        stage: &'static str,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

impl CsaError {
    /// Wraps a simulator-side error raised during `stage`.
    pub fn probe(
        stage: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self::Probe {
            stage,
            source: Box::new(source),
        }
    }

    /// The spec field this error names, when it is about one.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::UnknownFactor { field }
            | Self::UnknownField { field, .. }
            | Self::EmptyFactor { field }
            | Self::NonFinite { field, .. }
            | Self::NonPositive { field, .. }
            | Self::InvalidRange { field, .. }
            | Self::NegativeDelay { field, .. }
            | Self::DimensionMismatch { field, .. }
            | Self::ConflictingFields { field, .. }
            | Self::NotInvertible { field, .. }
            | Self::InvalidField { field, .. } => Some(field),
            _ => None,
        }
    }
}

/// Shorthand used throughout the crate.
pub type Result<T, E = CsaError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_lowercase_without_trailing_period() {
        let samples = [
            CsaError::Toml { reason: "x".into() },
            CsaError::UnknownFactor {
                field: "camera".into(),
            },
            CsaError::NonPositive {
                field: "dynamics.object_mass".into(),
                value: 0.0,
            },
            CsaError::HeldOutMask {
                mask: "obs+dyn".into(),
            },
            CsaError::SingularSystem {
                what: "policy fit".into(),
            },
            CsaError::probe("plant step", std::fmt::Error),
        ];
        for err in samples {
            let msg = err.to_string();
            let first = msg.chars().next().unwrap();
            assert!(!first.is_uppercase(), "{msg}");
            assert!(!msg.ends_with('.'), "{msg}");
        }
    }

    #[test]
    fn probe_errors_keep_their_source() {
        let err = CsaError::probe("transition probe", std::fmt::Error);
        assert!(matches!(
            err,
            CsaError::Probe {
                stage: "transition probe",
                ..
            }
        ));
        assert!(std::error::Error::source(&err).is_some());
        assert_eq!(err.field(), None);
    }
}
