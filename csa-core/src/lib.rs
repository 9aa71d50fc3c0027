//! The Compositional Shift Algebra: ShiftSpecs, masks and holdouts, operators and generators,
//! Abelian and ordered composition, commutators, identification fits and the arms.
//!
//! Pure Rust on plain vectors and matrices: no FFI and no file IO, so the algebra is testable
//! without MuJoCo. The simulator side plugs in through small traits (a probe source, a
//! closed-loop plant) that `tasks` implements.

mod error;

pub use error::CsaError;
