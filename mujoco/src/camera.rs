//! Pinhole geometry of a camera at its pose in a live [`Data`]: world points to pixels and
//! optical depth, and back. `tasks` projects object centres with it (the projected-pixel
//! perception of the state protocols) and `vision` will lift depth images to world points
//! with it, so both see the same camera.

use nalgebra::{Matrix3, Point3, Vector3};

use crate::{CameraId, Data};

/// Pinhole projection of a camera: its pose (from `cam_xpos`, `cam_xmat`) and intrinsics
/// (from its fovy, at a given image size).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraProjection {
    /// World position of the optical centre.
    pub pos: Vector3<f64>,
    /// Camera axes in world coordinates (columns x right, y up, z backwards).
    pub axes: Matrix3<f64>,
    pub focal_px: f64,
    pub cx: f64,
    pub cy: f64,
}

impl CameraProjection {
    /// The camera `camera` of `data`'s model at its current pose, rendered at
    /// `width × height` (the pose is the last `forward` or `step`'s).
    pub fn of(data: &Data, camera: CameraId, width: usize, height: usize) -> CameraProjection {
        let k = data.model().camera_intrinsics(camera, width, height);
        let m = data.cam_xmat()[camera.index()];
        CameraProjection {
            pos: Vector3::from(data.cam_xpos()[camera.index()]),
            axes: Matrix3::from_row_slice(&m),
            focal_px: k.focal_px,
            cx: k.cx,
            cy: k.cy,
        }
    }

    /// The same camera moved by `translation` (world frame) and turned by `local` (row-major,
    /// in the camera's own frame: the moved axes are `axes · local`).
    pub fn moved(&self, translation: [f64; 3], local: [[f64; 3]; 3]) -> CameraProjection {
        let turn = Matrix3::from_fn(|i, j| local[i][j]);
        CameraProjection {
            pos: self.pos + Vector3::from(translation),
            axes: self.axes * turn,
            ..self.clone()
        }
    }

    /// Pixel (column, row from the top) and depth along the optical axis of a world point.
    pub fn project(&self, world: [f64; 3]) -> ([f64; 2], f64) {
        let local = self.axes.transpose() * (Vector3::from(world) - self.pos);
        let depth = -local.z;
        (
            [
                self.cx + self.focal_px * local.x / depth,
                self.cy - self.focal_px * local.y / depth,
            ],
            depth,
        )
    }

    /// The world point seen at `pixel` at optical depth `depth`.
    pub fn back_project(&self, pixel: [f64; 2], depth: f64) -> [f64; 3] {
        let local = Vector3::new(
            (pixel[0] - self.cx) * depth / self.focal_px,
            -(pixel[1] - self.cy) * depth / self.focal_px,
            -depth,
        );
        let p: Point3<f64> = Point3::from(self.pos + self.axes * local);
        [p.x, p.y, p.z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Model;
    use std::sync::Arc;

    /// A camera 1 m above the origin looking straight down sees the origin at the image
    /// centre at depth 1, and back-projecting a pixel at its depth returns the point.
    #[test]
    fn projection_and_back_projection_invert_each_other() {
        let model = Arc::new(
            Model::from_xml_str(
                r#"<mujoco><worldbody>
                     <camera name="down" pos="0 0 1" fovy="60"/>
                     <geom type="plane" size="1 1 0.1"/>
                   </worldbody></mujoco>"#,
            )
            .unwrap(),
        );
        let mut data = Data::new(model.clone()).unwrap();
        data.forward().unwrap();
        let cam = CameraProjection::of(&data, model.camera_id("down").unwrap(), 64, 48);
        let (px, depth) = cam.project([0.0, 0.0, 0.0]);
        assert!(
            (px[0] - 32.0).abs() < 1e-12 && (px[1] - 24.0).abs() < 1e-12,
            "{px:?}"
        );
        assert!((depth - 1.0).abs() < 1e-12);
        let point = [0.1, -0.05, 0.02];
        let (px, depth) = cam.project(point);
        let back = cam.back_project(px, depth);
        for i in 0..3 {
            assert!((back[i] - point[i]).abs() < 1e-12, "{back:?}");
        }
        // World +x is image right, world +y image up for this camera.
        assert!(px[0] > 32.0 && px[1] > 24.0, "{px:?}");
    }
}
