//! A sensor camera's pinhole model at its pose.

use mujoco::{CameraId, CameraProjection, Data, Frame, MISSING_DEPTH};

use crate::error::{Result, VisionError};

/// A camera at its current pose, for images of a fixed size: MuJoCo's pinhole model
/// ([`CameraProjection`]: square pixels, the principal point at the image centre, focal length
/// from the vertical field of view) and the far clip plane, beyond which a depth pixel is
/// background.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub projection: CameraProjection,
    pub width: usize,
    pub height: usize,
    /// Depth (m) at or beyond which a pixel saw nothing (the far clip plane, less 0.1%).
    pub far: f64,
}

impl Camera {
    /// `camera` of `data`'s model at its pose after the last `forward` or `step`, for
    /// `width × height` images.
    pub fn of(data: &Data, camera: CameraId, width: usize, height: usize) -> Camera {
        let (_, far) = data.model().clip_planes();
        Camera {
            projection: CameraProjection::of(data, camera, width, height),
            width,
            height,
            far: 0.999 * far,
        }
    }

    /// Fails unless `frame` has this camera's image size.
    pub fn check(&self, frame: &Frame) -> Result<()> {
        if (frame.width, frame.height) != (self.width, self.height) {
            return Err(VisionError::FrameSize {
                width: self.width,
                height: self.height,
                found_w: frame.width,
                found_h: frame.height,
            });
        }
        Ok(())
    }

    /// Whether a depth value is a measurement: not missing ([`MISSING_DEPTH`], what an image
    /// shift leaves where nothing was rendered), finite and nearer than the far plane.
    pub fn has_depth(&self, depth: f32) -> bool {
        depth != MISSING_DEPTH && depth.is_finite() && depth > 0.0 && f64::from(depth) < self.far
    }

    /// The unit ray (world frame) through the centre of pixel `(x, y)` (column, row from the
    /// top): a pixel covers `[x, x + 1) × [y, y + 1)` and the renderer samples its centre.
    pub fn ray(&self, x: usize, y: usize) -> [f64; 3] {
        let p = self
            .projection
            .back_project([x as f64 + 0.5, y as f64 + 0.5], 1.0);
        let d = nalgebra::Vector3::from(p) - self.projection.pos;
        let d = d / d.norm();
        [d.x, d.y, d.z]
    }

    /// The world point seen at the centre of pixel `(x, y)`, if its depth is a measurement.
    pub fn point(&self, frame: &Frame, x: usize, y: usize) -> Option<[f64; 3]> {
        let depth = frame.depth_at(x, y);
        self.has_depth(depth).then(|| {
            self.projection
                .back_project([x as f64 + 0.5, y as f64 + 0.5], f64::from(depth))
        })
    }

    /// The pixel (continuous, column and row from the top-left corner) where a world point
    /// appears, and its depth along the optical axis.
    pub fn project(&self, world: [f64; 3]) -> ([f64; 2], f64) {
        self.projection.project(world)
    }

    /// The camera's optical centre, world frame.
    pub fn position(&self) -> [f64; 3] {
        let p = self.projection.pos;
        [p.x, p.y, p.z]
    }
}
