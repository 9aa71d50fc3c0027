//! A box's centre and yaw from the world points of its visible pixels.
//!
//! The points a depth image gives lie on the faces towards the camera, so their centroid is
//! biased towards the camera by up to a half side. Instead the box's pose is fitted to them:
//! the centre and the yaw that put every point on the box's surface (least squares on the
//! signed distance to the surface, Levenberg–Marquardt from several yaws, because a box's
//! surface distance has a local minimum per quarter turn). The box is upright (its z axis
//! vertical), as a cube resting on the table, on another cube, or held in a top-down grasp is.
//! Where the faces seen leave the centre free along a direction (a face seen straight on fixes
//! nothing within its plane but that the points lie inside it), a weak pull towards the
//! centroid pushed half a side along the viewing ray breaks the tie.

use mujoco::{Frame, GeomId};
use nalgebra::{Matrix4, Vector3, Vector4};

use crate::camera::Camera;
use crate::error::{Result, VisionError};
use crate::mask::ObjectMask;

/// The fewest pixels with depth a fit accepts: below it the pose is not determined.
pub const MIN_DEPTH_PIXELS: usize = 3;

/// Weight (per metre of offset, against point distances in metres) of the pull towards the
/// pushed centroid. Small enough that wherever the points determine the centre they decide
/// it (a point off the surface by 1 mm costs as much as the centre 2 cm off the pull).
const PRIOR_WEIGHT: f64 = 0.05;

/// How much nearer (m) than the fitted box a pixel next to the box's outline must be to count
/// as hiding part of it.
pub const OCCLUSION_MARGIN: f32 = 0.005;

/// Yaws the fit starts from, per period of the box's plan-view symmetry.
const YAW_STARTS: usize = 6;

const MAX_ITERATIONS: usize = 40;

/// A localized box.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxEstimate {
    /// Centre, world frame (m).
    pub centre: [f64; 3],
    /// Rotation about world z of the box's x axis (rad), in `(−π/4, π/4]` for a box square in
    /// plan view (any quarter turn is the same box), else `(−π/2, π/2]`.
    pub yaw: f64,
    /// Pixels that showed the box.
    pub pixels: usize,
    /// Of those, the ones with depth: the points fitted.
    pub points: usize,
    /// Root-mean-square distance (m) of the points to the fitted box's surface.
    pub rms: f64,
    /// Pixels just outside the box's outline where something in front hides part of the box
    /// (a finger over a held cube, the gripper over a cube it approaches): they see something
    /// nearer than the box pixel beside them by [`FRONT_MARGIN`], or their ray meets the
    /// fitted box and they see something nearer than it by [`OCCLUSION_MARGIN`]. The fit then
    /// saw only what is left, and a tracker may prefer an earlier unoccluded estimate. The
    /// table beside a cube does not count: its rays miss the box, and where it meets the
    /// cube's lower edge it is not centimetres nearer.
    pub occluded_pixels: usize,
}

/// Localizes the upright box with half sizes `half_size` made of `geoms` in `frame`, seen by
/// `camera`. `what` names it in errors.
///
/// Errors: no pixel shows it ([`VisionError::NotVisible`]); a pixel of it touches the image
/// border or the uncovered border of a shifted image ([`VisionError::CutByBorder`]); fewer
/// than [`MIN_DEPTH_PIXELS`] of its pixels have depth ([`VisionError::NoDepth`]).
pub fn localize_box(
    frame: &Frame,
    camera: &Camera,
    geoms: &[GeomId],
    half_size: [f64; 3],
    what: &str,
) -> Result<BoxEstimate> {
    camera.check(frame)?;
    if half_size.iter().any(|h| !(h.is_finite() && *h > 0.0)) {
        return Err(VisionError::InvalidArgument {
            name: format!("{what}: half size"),
            reason: format!("must be positive and finite, got {half_size:?}"),
        });
    }
    let (mask, points) = mask_points(frame, camera, geoms, what)?;
    let fit = fit_box(&points, Vector3::from(camera.position()), half_size);
    Ok(BoxEstimate {
        centre: [fit.centre.x, fit.centre.y, fit.centre.z],
        yaw: fit.yaw,
        pixels: mask.len(),
        points: points.len(),
        rms: fit.rms,
        occluded_pixels: occluded_outline(frame, camera, &mask, |eye, ray| {
            ray_box_distance(eye, ray, &fit.centre, fit.yaw, &Vector3::from(half_size))
        }),
    })
}

/// The mask of `geoms` in `frame` and the world points of its pixels with depth, or the
/// named error: not visible, cut by the border, too few points with depth.
pub(crate) fn mask_points(
    frame: &Frame,
    camera: &Camera,
    geoms: &[GeomId],
    what: &str,
) -> Result<(ObjectMask, Vec<Vector3<f64>>)> {
    camera.check(frame)?;
    let mask = ObjectMask::of(frame, geoms);
    if mask.is_empty() {
        return Err(VisionError::NotVisible {
            what: what.to_string(),
            width: frame.width,
            height: frame.height,
        });
    }
    let cut = mask.cut_pixels(frame);
    if cut > 0 {
        return Err(VisionError::CutByBorder {
            what: what.to_string(),
            cut,
            pixels: mask.len(),
        });
    }
    let points: Vec<Vector3<f64>> = mask
        .coords()
        .filter_map(|(x, y)| camera.point(frame, x, y))
        .map(Vector3::from)
        .collect();
    if points.len() < MIN_DEPTH_PIXELS {
        return Err(VisionError::NoDepth {
            what: what.to_string(),
            with_depth: points.len(),
            pixels: mask.len(),
            far: camera.far,
            needed: MIN_DEPTH_PIXELS,
        });
    }
    Ok((mask, points))
}

/// How much nearer (m) than the object pixel beside it an outline pixel must see something to
/// count as hiding the object whatever the fit: a finger or the arm in front is centimetres
/// nearer, while the table meeting a cube's lower edge is at most a pixel's footprint nearer.
pub const FRONT_MARGIN: f32 = 0.02;

/// The outline pixels of `mask` where something in front hides part of the object: the pixel
/// sees something nearer than the object pixel next to it by [`FRONT_MARGIN`], or its ray
/// enters the fitted object (`hit`: the distance along a unit ray from the eye where it does)
/// and it sees something nearer than that by [`OCCLUSION_MARGIN`]. The first test does not
/// depend on the fit, so a fit pulled off by what it cannot see still counts as hidden.
pub(crate) fn occluded_outline(
    frame: &Frame,
    camera: &Camera,
    mask: &ObjectMask,
    hit: impl Fn(&Vector3<f64>, &Vector3<f64>) -> Option<f64>,
) -> usize {
    let eye = Vector3::from(camera.position());
    let w = frame.width;
    let inside = |i: usize| mask.pixels.binary_search(&i).is_ok();
    mask.outline()
        .into_iter()
        .filter(|&j| {
            let (x, y) = (j % w, j / w);
            let Some(point) = camera.point(frame, x, y) else {
                return false;
            };
            let depth = frame.depth[j];
            let neighbours = [
                (x > 0).then(|| j - 1),
                (x + 1 < w).then(|| j + 1),
                (y > 0).then(|| j - w),
                (y + 1 < frame.height).then(|| j + w),
            ];
            let in_front = neighbours
                .into_iter()
                .flatten()
                .filter(|&i| inside(i) && camera.has_depth(frame.depth[i]))
                .any(|i| depth < frame.depth[i] - FRONT_MARGIN);
            if in_front {
                return true;
            }
            let ray = Vector3::from(camera.ray(x, y));
            let seen = (Vector3::from(point) - eye).norm();
            hit(&eye, &ray).is_some_and(|at| seen < at - f64::from(OCCLUSION_MARGIN))
        })
        .count()
}

/// Distance along the unit ray `eye + t·ray` to where it enters the upright box at `centre`
/// turned by `yaw`, if it meets it in front of the eye (slab test in the box's frame).
fn ray_box_distance(
    eye: &Vector3<f64>,
    ray: &Vector3<f64>,
    centre: &Vector3<f64>,
    yaw: f64,
    h: &Vector3<f64>,
) -> Option<f64> {
    let origin = to_local(eye, centre, yaw);
    let (s, c) = yaw.sin_cos();
    let dir = Vector3::new(c * ray.x + s * ray.y, -s * ray.x + c * ray.y, ray.z);
    let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..3 {
        if dir[i].abs() < 1e-12 {
            if origin[i].abs() > h[i] {
                return None;
            }
            continue;
        }
        let (a, b) = ((-h[i] - origin[i]) / dir[i], (h[i] - origin[i]) / dir[i]);
        near = near.max(a.min(b));
        far = far.min(a.max(b));
    }
    (near <= far && near > 0.0).then_some(near)
}

struct Fit {
    centre: Vector3<f64>,
    yaw: f64,
    rms: f64,
}

/// Signed distance from a point in the box's frame to the surface of a box of half sizes `h`:
/// positive outside, negative inside.
fn surface_distance(local: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    let q = local.abs() - h;
    let outside = q.map(|v| v.max(0.0)).norm();
    let inside = q.x.max(q.y).max(q.z).min(0.0);
    outside + inside
}

/// The point `p` in the frame of a box at `centre` turned by `yaw` about z.
fn to_local(p: &Vector3<f64>, centre: &Vector3<f64>, yaw: f64) -> Vector3<f64> {
    let (s, c) = yaw.sin_cos();
    let d = p - centre;
    Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
}

fn fit_box(points: &[Vector3<f64>], eye: Vector3<f64>, half_size: [f64; 3]) -> Fit {
    let h = Vector3::from(half_size);
    let n = points.len() as f64;
    let centroid = points.iter().sum::<Vector3<f64>>() / n;
    let view = (centroid - eye).normalize();
    let prior = centroid + view * (h.x + h.y + h.z) / 3.0;
    let square = (half_size[0] - half_size[1]).abs() <= 1e-9 * half_size[0];
    let period = if square {
        std::f64::consts::FRAC_PI_2
    } else {
        std::f64::consts::PI
    };
    let cost = |x: &Vector4<f64>| -> f64 {
        let c = Vector3::new(x[0], x[1], x[2]);
        let surface: f64 = points
            .iter()
            .map(|p| surface_distance(&to_local(p, &c, x[3]), &h).powi(2))
            .sum();
        surface + (PRIOR_WEIGHT * (c - prior).norm()).powi(2)
    };
    let residuals = |x: &Vector4<f64>, out: &mut Vec<f64>| {
        out.clear();
        let c = Vector3::new(x[0], x[1], x[2]);
        out.extend(
            points
                .iter()
                .map(|p| surface_distance(&to_local(p, &c, x[3]), &h)),
        );
        out.extend((c - prior).iter().map(|d| PRIOR_WEIGHT * d));
    };
    let mut best: Option<(Vector4<f64>, f64)> = None;
    let (mut r, mut r_step) = (Vec::new(), Vec::new());
    for k in 0..YAW_STARTS {
        let yaw0 = period * k as f64 / YAW_STARTS as f64;
        let mut x = Vector4::new(prior.x, prior.y, prior.z, yaw0);
        let mut fx = cost(&x);
        let mut damping = 1e-6;
        for _ in 0..MAX_ITERATIONS {
            residuals(&x, &mut r);
            // Forward-difference Jacobian, column per parameter.
            let mut jtj = Matrix4::<f64>::zeros();
            let mut jtr = Vector4::<f64>::zeros();
            let steps = [1e-7, 1e-7, 1e-7, 1e-6];
            let mut columns = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
            for (j, column) in columns.iter_mut().enumerate() {
                let mut moved = x;
                moved[j] += steps[j];
                residuals(&moved, &mut r_step);
                *column = r_step
                    .iter()
                    .zip(&r)
                    .map(|(a, b)| (a - b) / steps[j])
                    .collect();
            }
            for a in 0..4 {
                jtr[a] = columns[a].iter().zip(&r).map(|(u, v)| u * v).sum();
                for b in 0..4 {
                    jtj[(a, b)] = columns[a].iter().zip(&columns[b]).map(|(u, v)| u * v).sum();
                }
            }
            let mut improved = false;
            while damping < 1e6 {
                let mut lhs = jtj;
                for d in 0..4 {
                    lhs[(d, d)] += damping * (1.0 + jtj[(d, d)]);
                }
                let Some(delta) = lhs.lu().solve(&(-jtr)) else {
                    damping *= 10.0;
                    continue;
                };
                let candidate = x + delta;
                let fc = cost(&candidate);
                if fc < fx {
                    let small = delta.norm() < 1e-10;
                    (x, fx) = (candidate, fc);
                    damping = (damping * 0.3).max(1e-9);
                    improved = !small;
                    break;
                }
                damping *= 10.0;
            }
            if !improved {
                break;
            }
        }
        if best.as_ref().is_none_or(|(_, f)| fx < *f) {
            best = Some((x, fx));
        }
    }
    let (x, _) = best.expect("at least one start");
    let centre = Vector3::new(x[0], x[1], x[2]);
    let surface: f64 = points
        .iter()
        .map(|p| surface_distance(&to_local(p, &centre, x[3]), &h).powi(2))
        .sum();
    let half = 0.5 * period;
    let yaw = x[3] - period * ((x[3] + half) / period).ceil() + period;
    Fit {
        centre,
        yaw: if yaw > half { yaw - period } else { yaw },
        rms: (surface / n).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points sampled on the three faces of an upright cube that a camera above and in front
    /// sees: the fit puts the centre back where it was, where the centroid is off by most of
    /// a half side.
    #[test]
    fn the_fit_recovers_a_cube_from_points_on_its_visible_faces() {
        let h = 0.02;
        let (centre, yaw) = (Vector3::new(0.05, -0.1, 0.02), 0.3_f64);
        let (s, c) = yaw.sin_cos();
        let to_world =
            |l: Vector3<f64>| centre + Vector3::new(c * l.x - s * l.y, s * l.x + c * l.y, l.z);
        let mut points = Vec::new();
        let grid = [-0.75, -0.25, 0.25, 0.75];
        for &u in &grid {
            for &v in &grid {
                points.push(to_world(Vector3::new(u * h, v * h, h))); // top
                points.push(to_world(Vector3::new(h, u * h, v * h))); // +x side
                points.push(to_world(Vector3::new(u * h, h, v * h))); // +y side
            }
        }
        let eye = Vector3::new(0.4, 0.3, 0.6);
        let fit = fit_box(&points, eye, [h; 3]);
        // The pull towards the pushed centroid moves a determined centre by about
        // PRIOR_WEIGHT² × its offset / the number of points: a micrometre here.
        assert!((fit.centre - centre).norm() < 1e-5, "{:?}", fit.centre);
        assert!((fit.yaw - yaw).abs() < 1e-4, "{}", fit.yaw);
        assert!(fit.rms < 1e-5);
        let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        assert!((centroid - centre).norm() > 0.5 * h);
        // A quarter turn is the same cube: the yaw comes back in (−π/4, π/4].
        let turned = fit_box(&points, eye, [h; 3]);
        assert!(turned.yaw.abs() <= std::f64::consts::FRAC_PI_4 + 1e-12);
    }

    #[test]
    fn the_surface_distance_is_signed() {
        let h = Vector3::new(1.0, 1.0, 1.0);
        assert_eq!(surface_distance(&Vector3::new(2.0, 0.0, 0.0), &h), 1.0);
        assert_eq!(surface_distance(&Vector3::new(0.5, 0.0, 0.0), &h), -0.5);
        assert!((surface_distance(&Vector3::new(2.0, 2.0, 0.0), &h) - 2f64.sqrt()).abs() < 1e-12);
    }
}
