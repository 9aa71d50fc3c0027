//! Identification kernels: fits from paired source/shifted data.
//!
//! These work on plain data (images, command pairs, transition pairs) and know nothing about
//! masks; the protocol-level entry points that draw probes and enforce the holdout are in
//! [`crate::identify`].

pub mod actuator;
pub mod appearance;
pub mod delay;
pub mod dynamics;
pub mod frame;
pub mod horizon;
pub mod pixel;
pub mod policy;
pub mod view;
