//! Learned parts: behaviour-cloning policies (thin and deep MLPs) and the IGA gate.
//!
//! It trains on plain arrays handed to it; it does not collect data or touch the simulator.
//!
//! - [`logistic`]: L2-regularized logistic regression by Newton's method.
//! - [`gate`]: IGA's learned gate, one regression per module on log probe residuals.
//! - [`policy`]: behaviour-cloning MLP policies (candle): training, finetuning, safetensors.

mod error;
pub mod gate;
pub mod logistic;
pub mod policy;

pub use error::ModelError;
pub use policy::{Architecture, Dataset, EpochLoss, Policy, PolicyMeta, TrainConfig, TrainReport};
