//! Identification kernels: fits from paired source/shifted data.
//!
//! These work on plain data (images, command pairs, transition pairs) and know nothing about
//! masks; the protocol-level entry points that draw probes and enforce the holdout are in
//! [`crate::identify`].

pub mod appearance;
pub mod delay;
pub mod dynamics;
pub mod pixel;
pub mod policy;

use faer::Mat;
use nalgebra::DMatrix;

/// Copies a nalgebra matrix into faer, where the larger factorizations run.
pub(crate) fn to_faer(m: &DMatrix<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// Copies a faer matrix back into nalgebra, the type of the public API.
pub(crate) fn from_faer(m: &Mat<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}
