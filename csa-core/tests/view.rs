//! The view class on a pinhole camera: a pixel shift and a moved camera, each fitted on its
//! own single, compose to a correction that puts every object of the mix back where it is;
//! the paper's translation fitted on the moved camera's single does not.

use csa_core::algebra::{Coords, Generators, ObsParams, Params, SingleBlock};
use csa_core::arms::{CommandOrder, Correction};
use csa_core::ident::appearance::Appearance;
use csa_core::ident::dynamics::RidgeMixChoice;
use csa_core::ident::policy::DEFAULT_CONDITION_LIMIT;
use csa_core::ident::view::{Rigid, ViewParams, ViewPoint, fit_view};
use csa_core::spec::ResolvedExtrinsic;
use csa_core::synthetic::LinearSystem;
use csa_core::{DynamicsCoords, Factor};
use nalgebra::{Matrix3, Vector3};

/// A camera at `pos` with `axes` (columns x right, y up, z backwards), focal 64 px, centre
/// (64, 64): the base camera's intrinsics.
struct Pinhole {
    pos: Vector3<f64>,
    axes: Matrix3<f64>,
}

impl Pinhole {
    fn project(&self, p: [f64; 3]) -> ([f64; 2], f64) {
        let l = self.axes.transpose() * (Vector3::from(p) - self.pos);
        let d = -l.z;
        ([64.0 + 64.0 * l.x / d, 64.0 - 64.0 * l.y / d], d)
    }

    fn back_project(&self, px: [f64; 2], d: f64) -> [f64; 3] {
        let l = Vector3::new((px[0] - 64.0) * d / 64.0, -(px[1] - 64.0) * d / 64.0, -d);
        let w = self.pos + self.axes * l;
        [w.x, w.y, w.z]
    }
}

/// The base camera's pose (`tasks/assets/table_scene.xml`): at (0.3, 0, 0.6), looking down
/// at the table.
fn nominal() -> Pinhole {
    let x = Vector3::new(0.0, 1.0, 0.0);
    let y = Vector3::new(-0.780869, 0.0, 0.624695).normalize();
    Pinhole {
        pos: Vector3::new(0.3, 0.0, 0.6),
        axes: Matrix3::from_columns(&[x, y, x.cross(&y)]),
    }
}

/// Objects on and above the table in front of the camera.
fn objects() -> Vec<[f64; 3]> {
    (0..12)
        .map(|i| {
            let f = i as f64;
            [
                -0.1 + 0.03 * (f % 4.0),
                -0.12 + 0.02 * f,
                0.02 + 0.02 * (f % 3.0),
            ]
        })
        .collect()
}

/// What a probe of the deployment with `pixel` and `extrinsic` sees of each object.
fn view(pixel: [f64; 2], extrinsic: Option<ResolvedExtrinsic>) -> Vec<ViewPoint> {
    let camera = nominal();
    let sensor = match extrinsic {
        Some(e) => {
            let r = e.local_rotation();
            Pinhole {
                pos: camera.pos + Vector3::from(e.translation),
                axes: camera.axes * Matrix3::from_fn(|i, j| r[i][j]),
            }
        }
        None => Pinhole {
            pos: camera.pos,
            axes: camera.axes,
        },
    };
    objects()
        .into_iter()
        .map(|p| {
            let (px, d) = sensor.project(p);
            let at = |du: f64, dv: f64| {
                camera.back_project([px[0] + pixel[0] + du, px[1] + pixel[1] + dv], d)
            };
            let (q, qu, qv) = (at(0.0, 0.0), at(1.0, 0.0), at(0.0, 1.0));
            ViewPoint {
                truth: p,
                perceived: q,
                pixel_jacobian: std::array::from_fn(|k| [qu[k] - q[k], qv[k] - q[k]]),
            }
        })
        .collect()
}

fn obs(translation: [f64; 2], rigid: Rigid) -> ObsParams {
    ObsParams {
        translation,
        appearance: Appearance::identity(0),
        rigid: Some(rigid),
    }
}

/// The largest distance between a corrected mix point and the truth.
fn worst_error(correction: &Correction, points: &[ViewPoint]) -> f64 {
    let o = correction.obs.pixel_offset;
    points
        .iter()
        .map(|p| {
            let q: [f64; 3] = std::array::from_fn(|k| {
                p.perceived[k] + p.pixel_jacobian[k][0] * o[0] + p.pixel_jacobian[k][1] * o[1]
            });
            let c = correction.obs.correct_point(q);
            (0..3)
                .map(|k| (c[k] - p.truth[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_pixel_shift_and_a_moved_camera_compose_exactly_in_the_view_class() {
    let pixel = [6.0, -4.0];
    let extrinsic = ResolvedExtrinsic {
        translation: [0.03, 0.03, 0.0],
        rotation_deg: [3.0, 3.0, 8.0],
    };
    let motion_only = ViewParams {
        translation: false,
        rigid: true,
    };
    let translation_only = ViewParams {
        translation: true,
        rigid: false,
    };
    let (pixel_fit, _) = fit_view(&view(pixel, None), translation_only).unwrap();
    let (_, camera_fit) = fit_view(&view([0.0; 2], Some(extrinsic)), motion_only).unwrap();
    let system = LinearSystem::example();
    let mut source = Params::source(0, 2, 0, system.source.clone());
    source.obs.rigid = Some(Rigid::IDENTITY);
    let dynamics = SingleBlock::Dynamics {
        shifted: system.shifted.clone(),
        source: system.source.clone(),
    };
    let generators = Generators::of_singles(
        source.clone(),
        vec![
            (
                Factor::Pixel,
                SingleBlock::Obs(obs(pixel_fit, Rigid::IDENTITY)),
            ),
            (
                Factor::Extrinsic,
                SingleBlock::Obs(obs([0.0; 2], camera_fit)),
            ),
            (Factor::Gain, dynamics),
        ],
    )
    .unwrap();
    let correction_of = |params: &Params| {
        Correction::from_params(
            params,
            &source.dynamics,
            &RidgeMixChoice::at(1e-6, 1.0),
            2,
            DEFAULT_CONDITION_LIMIT,
            CommandOrder::DynThenPol,
            DynamicsCoords::Command,
        )
        .unwrap()
    };
    let mut theta = Coords::ZERO;
    theta.set(Factor::Pixel, 1.0);
    theta.set(Factor::Extrinsic, 1.0);
    let mix = view(pixel, Some(extrinsic));
    let composed = worst_error(&correction_of(&generators.phi(theta)), &mix);
    // Measured 3e-16 m: exact up to rounding.
    assert!(composed < 1e-9, "composed error {composed} m");

    // The paper's class: the moved camera's single fitted as a pixel translation, which
    // composes with the pixel's by adding, leaves centimetres (the roll turns the image about
    // its centre, which no translation undoes). Measured: 28.6 mm on the worst of these 12
    // objects (`cargo test -p csa-core --test view`); the bound, a third of it, is what the
    // test claims: an error of centimetres, not of rounding.
    let (camera_as_pixels, _) =
        fit_view(&view([0.0; 2], Some(extrinsic)), translation_only).unwrap();
    let paper = Params {
        obs: obs(
            [
                pixel_fit[0] + camera_as_pixels[0],
                pixel_fit[1] + camera_as_pixels[1],
            ],
            Rigid::IDENTITY,
        ),
        ..source.clone()
    };
    let paper_error = worst_error(&correction_of(&paper), &mix);
    assert!(
        paper_error > 0.01,
        "the translation class's error {paper_error} m"
    );
}
