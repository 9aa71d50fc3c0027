//! A sphere's centre from the world points of its visible pixels.
//!
//! As for a box, the points a depth image gives lie on the cap towards the camera, so their
//! centroid sits up to a radius in front of the centre. The centre is fitted instead: the
//! point whose distance to every seen point is the known radius (Gauss–Newton on
//! `‖p − c‖ − r`, from the centroid pushed two thirds of a radius along the viewing ray, the
//! depth of a visible hemisphere's centroid behind its nearest point).

use mujoco::{Frame, GeomId};
use nalgebra::{Matrix3, Vector3};

use crate::camera::Camera;
use crate::error::{Result, VisionError};
use crate::localize::{MIN_DEPTH_PIXELS, mask_points, occluded_outline};

const MAX_ITERATIONS: usize = 30;

/// A localized sphere.
#[derive(Debug, Clone, PartialEq)]
pub struct SphereEstimate {
    /// Centre, world frame (m).
    pub centre: [f64; 3],
    /// Pixels that showed the sphere.
    pub pixels: usize,
    /// Of those, the ones with depth: the points fitted.
    pub points: usize,
    /// Root-mean-square distance (m) of the points to the fitted sphere.
    pub rms: f64,
    /// Pixels just outside the sphere's outline where something in front hides part of it (the
    /// gripper, a held cube), by [`crate::BoxEstimate::occluded_pixels`]' two tests.
    pub occluded_pixels: usize,
}

/// Localizes the sphere of `radius` made of `geoms` in `frame`, seen by `camera`. `what`
/// names it in errors, which are [`crate::localize_box`]'s.
///
/// A renderer draws a sphere as a polyhedron whose vertices lie on it
/// (`mujoco::Renderer::sensor` coarsely), so the faces seen lie up to a few percent of the
/// radius inside it; the fitted centre moves away from the camera by about the mean of that.
pub fn localize_sphere(
    frame: &Frame,
    camera: &Camera,
    geoms: &[GeomId],
    radius: f64,
    what: &str,
) -> Result<SphereEstimate> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(VisionError::InvalidArgument {
            name: format!("{what}: radius"),
            reason: format!("must be positive and finite, got {radius}"),
        });
    }
    let (mask, points) = mask_points(frame, camera, geoms, what)?;
    debug_assert!(points.len() >= MIN_DEPTH_PIXELS);
    let eye = Vector3::from(camera.position());
    let (centre, rms) = fit_sphere(&points, eye, radius);
    let occluded_pixels = occluded_outline(frame, camera, &mask, |eye, ray| {
        ray_sphere_distance(eye, ray, &centre, radius)
    });
    Ok(SphereEstimate {
        centre: [centre.x, centre.y, centre.z],
        pixels: mask.len(),
        points: points.len(),
        rms,
        occluded_pixels,
    })
}

/// Distance along the unit ray `eye + t·ray` to where it enters the sphere, if it meets it in
/// front of the eye.
fn ray_sphere_distance(
    eye: &Vector3<f64>,
    ray: &Vector3<f64>,
    centre: &Vector3<f64>,
    radius: f64,
) -> Option<f64> {
    let to_centre = centre - eye;
    let along = to_centre.dot(ray);
    let miss2 = to_centre.norm_squared() - along * along;
    let r2 = radius * radius;
    if miss2 > r2 {
        return None;
    }
    let t = along - (r2 - miss2).sqrt();
    (t > 0.0).then_some(t)
}

fn fit_sphere(points: &[Vector3<f64>], eye: Vector3<f64>, radius: f64) -> (Vector3<f64>, f64) {
    let n = points.len() as f64;
    let centroid = points.iter().sum::<Vector3<f64>>() / n;
    let mut c = centroid + (centroid - eye).normalize() * (2.0 * radius / 3.0);
    let cost = |c: &Vector3<f64>| -> f64 {
        points
            .iter()
            .map(|p| ((p - c).norm() - radius).powi(2))
            .sum()
    };
    let mut fc = cost(&c);
    for _ in 0..MAX_ITERATIONS {
        let mut jtj = Matrix3::<f64>::zeros();
        let mut jtr = Vector3::<f64>::zeros();
        for p in points {
            let d = p - c;
            let dist = d.norm().max(1e-12);
            let j = -d / dist;
            jtj += j * j.transpose();
            jtr += j * (dist - radius);
        }
        // A small ridge: a cap seen edge-on leaves the depth weakly determined.
        jtj += Matrix3::identity() * 1e-9 * jtj.trace().max(1e-12);
        let Some(step) = jtj.lu().solve(&(-jtr)) else {
            break;
        };
        let candidate = c + step;
        let f = cost(&candidate);
        if f >= fc {
            break;
        }
        let small = step.norm() < 1e-9;
        (c, fc) = (candidate, f);
        if small {
            break;
        }
    }
    (c, (fc / n).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the cap a camera sees: the fit puts the centre back, where the centroid is
    /// off by more than half a radius.
    #[test]
    fn the_fit_recovers_a_sphere_from_its_visible_cap() {
        let (centre, r) = (Vector3::new(0.05, -0.1, 0.2), 0.025);
        let eye = Vector3::new(0.3, 0.0, 0.6);
        let view = (centre - eye).normalize();
        let mut points = Vec::new();
        for i in 0..12 {
            for j in 0..12 {
                let (theta, phi) = (
                    std::f64::consts::PI * i as f64 / 11.0,
                    std::f64::consts::PI * j as f64 / 11.0,
                );
                let d = Vector3::new(theta.cos() * phi.sin(), theta.sin() * phi.sin(), phi.cos());
                if d.dot(&view) < 0.0 {
                    points.push(centre + d * r);
                }
                let d = -d;
                if d.dot(&view) < 0.0 {
                    points.push(centre + d * r);
                }
            }
        }
        let (fit, rms) = fit_sphere(&points, eye, r);
        assert!((fit - centre).norm() < 1e-7, "{fit:?}");
        assert!(rms < 1e-7);
        let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        assert!((centroid - centre).norm() > 0.4 * r);
    }

    #[test]
    fn a_ray_meets_a_sphere_at_its_near_side() {
        let eye = Vector3::zeros();
        let ray = Vector3::new(1.0, 0.0, 0.0);
        let hit = ray_sphere_distance(&eye, &ray, &Vector3::new(2.0, 0.0, 0.0), 0.5);
        assert_eq!(hit, Some(1.5));
        assert_eq!(
            ray_sphere_distance(&eye, &ray, &Vector3::new(2.0, 1.0, 0.0), 0.5),
            None
        );
        assert_eq!(
            ray_sphere_distance(&eye, &ray, &Vector3::new(-2.0, 0.0, 0.0), 0.5),
            None
        );
    }
}
