//! Protocols: arms run in closed loop, seeds, bootstrap CIs, Go/No-Go, tables, figures and
//! results files, and the `csa` command line.

mod error;

pub use error::EvalError;
