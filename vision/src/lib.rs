//! Camera geometry and geometric perception: RGB-D + segmentation localization, pixel-shift
//! estimation, hand-to-base fusion and grasp heuristics.
//!
//! It consumes rendered frames from `mujoco::Renderer`; it does not render or control.

mod error;

pub use error::VisionError;
