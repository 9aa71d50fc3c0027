//! Camera geometry and geometric perception: object localization from a rendered RGB-D +
//! segmentation frame.
//!
//! It consumes frames from `mujoco::Renderer`; it neither renders nor controls, and it knows no
//! task: the caller names the geoms that make up an object and the object's size.
//!
//! - [`Camera`]: a sensor camera's pinhole model at its pose (intrinsics from its fovy and the
//!   image size, extrinsics from the live `Data`), pixel ↔ ray, depth pixels → world points;
//! - [`ObjectMask`]: the pixels whose segmentation names one of an object's geoms;
//! - [`localize_box`]: a box's centre and yaw from the world points of its visible pixels,
//!   fitted to the box's surface (the points lie on the faces towards the camera, so their
//!   centroid is not the centre);
//! - [`localize_sphere`]: a sphere's centre (a goal marker), fitted the same way to its cap.

mod camera;
mod error;
mod localize;
mod mask;
mod sphere;

pub use camera::Camera;
pub use error::{Result, VisionError};
pub use localize::{BoxEstimate, FRONT_MARGIN, MIN_DEPTH_PIXELS, OCCLUSION_MARGIN, localize_box};
pub use mask::ObjectMask;
pub use sphere::{SphereEstimate, localize_sphere};
