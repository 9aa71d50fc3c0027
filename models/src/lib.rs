//! Learned parts: behaviour-cloning policies (thin and deep MLPs) and the IGA gate.
//!
//! It trains on plain arrays handed to it; it does not collect data or touch the simulator.

mod error;

pub use error::ModelError;
