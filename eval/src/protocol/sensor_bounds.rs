//! The observation shift against the sensor image, object by object: a pixel shift that
//! moves an object's projected centre out of the perception camera's image at the start of
//! an episode is refused by name, in every kind (the state kinds perceive that centre, the
//! vision kinds render and localize the object in that image; before this check a state
//! protocol took a shift that put every cube off the image and reported GO).

use std::sync::Arc;

use csa_core::spec::{Magnitude, ResolvedExtrinsic};
use csa_core::{ResolvedSpec, ShiftSpec};
use mujoco::Model;
use tasks::shift::{PERCEPTION_SIZE, TABLE_TOP_Z};
use tasks::{EnvOptions, ShiftedEnv};

use crate::EvalError;

/// Start states checked beside the protocol's own episodes: the task's first episodes, a
/// sample of its start distribution (the objects' spawn regions). A sample can miss a rare
/// start, which is why the protocol's own episodes are checked too: measured with this check
/// at 2,000 episodes (`csa list --configs` on copies of stack-residual), a 32-px shift first
/// leaves StackCube's image at episode 32 (cubeA at 98.4 px) and a −32-px one only at
/// episode 436, while −28 px never does.
pub(super) const SAMPLED_EPISODES: u64 = 200;

/// The field and the reason when any extreme of `spec`'s pixel shift and camera extrinsics
/// (each end of a drawn range, in every combination) moves an object's projected centre out
/// of the `PERCEPTION_SIZE`² image, or behind the camera, at the start of one of `episodes`
/// of `task`, naming the object, the episode and where its centre lands; or puts the camera
/// at or below the table top. `None` when every centre stays in.
pub(super) fn off_image(
    task: &str,
    scene: impl FnOnce() -> Result<Arc<Model>, EvalError>,
    options: EnvOptions,
    spec: &ShiftSpec,
    episodes: impl IntoIterator<Item = u64>,
) -> Result<Option<(String, String)>, EvalError> {
    let Some(obs) = spec.observation.as_ref() else {
        return Ok(None);
    };
    if obs.pixel.is_none() && obs.extrinsic.is_none() {
        return Ok(None);
    }
    let ends = |m: &Option<Magnitude>| m.as_ref().map_or((0.0, 0.0), |m| m.bounds());
    let pixel = obs.pixel.clone().unwrap_or_default();
    let extrinsic = obs.extrinsic.clone().unwrap_or_default();
    // Every field's ends: the pixel shift's two, then the extrinsics' six.
    let fields: Vec<(String, (f64, f64))> = [("dx", &pixel.dx), ("dy", &pixel.dy)]
        .into_iter()
        .map(|(name, m)| (format!("shift.observation.pixel.{name}"), ends(m)))
        .chain(
            extrinsic
                .fields()
                .into_iter()
                .map(|(name, m)| (format!("shift.observation.extrinsic.{name}"), ends(m))),
        )
        .collect();
    let live: Vec<usize> = (0..fields.len())
        .filter(|&i| fields[i].1 != (0.0, 0.0))
        .collect();
    let source = ResolvedSpec {
        observation: None,
        policy: None,
        actuator: None,
        frame: None,
        dynamics: None,
    };
    let mut env = ShiftedEnv::with_source(task, scene()?, options, &source)?;
    let size = PERCEPTION_SIZE as f64;
    // One corner of the ranges per combination of the live fields' ends.
    let corners: Vec<[f64; 8]> = (0u32..1 << live.len())
        .map(|bits| {
            let mut v = [0.0; 8];
            for (k, &i) in live.iter().enumerate() {
                let (lo, hi) = fields[i].1;
                v[i] = if bits >> k & 1 == 0 { lo } else { hi };
            }
            v
        })
        .collect();
    // The field a failure names: the pixel shift's axis when that shift alone, from the
    // unmoved camera, already leaves the image; else the camera's shift, whose fields act
    // together.
    let blame = |axis: Option<usize>, pixel_alone_leaves: bool| -> String {
        match axis {
            Some(a) if pixel_alone_leaves || obs.extrinsic.is_none() => fields[a].0.clone(),
            _ => "shift.observation.extrinsic".to_owned(),
        }
    };
    let sensors: Vec<_> = corners
        .iter()
        .map(|v| {
            let e = ResolvedExtrinsic {
                translation: [v[2], v[3], v[4]],
                rotation_deg: [v[5], v[6], v[7]],
            };
            env.camera().moved(e.translation, e.local_rotation())
        })
        .collect();
    for sensor in &sensors {
        if sensor.pos.z <= TABLE_TOP_Z {
            return Ok(Some((
                "shift.observation.extrinsic.z".to_owned(),
                format!(
                    "the camera moved to ({:.3}, {:.3}, {:.3}) m is at or below the table top \
                     (z = {TABLE_TOP_Z} m): it would be inside the table",
                    sensor.pos.x, sensor.pos.y, sensor.pos.z
                ),
            )));
        }
    }
    for episode in episodes {
        let state = env.reset(episode)?;
        for object in &state.objects {
            for (v, sensor) in corners.iter().zip(&sensors) {
                let (px, depth) = sensor.project(object.pos);
                if depth <= 0.0 {
                    return Ok(Some((
                        blame(None, false),
                        format!(
                            "the camera moved and turned by {:?} has {} behind it at the start of episode \
                             {episode}: it points away from the workspace",
                            &v[2..],
                            object.name
                        ),
                    )));
                }
                for axis in 0..2 {
                    let moved = px[axis] + v[axis];
                    if !(0.0..size).contains(&moved) {
                        let unmoved = env.camera().project(object.pos).0[axis] + v[axis];
                        let pixel_alone_leaves = !(0.0..size).contains(&unmoved);
                        let what = if v[2..].iter().all(|x| *x == 0.0) {
                            format!("a shift of {} px", v[axis])
                        } else {
                            format!(
                                "the camera moved and turned by {:?} (x, y, z m; pan, tilt, roll \
                                 deg), with a pixel shift of {:?} px,",
                                &v[2..],
                                &v[..2]
                            )
                        };
                        return Ok(Some((
                            blame(Some(axis), pixel_alone_leaves),
                            format!(
                                "{what} moves {}'s projected centre to {moved:.1} px, out of the \
                                 {PERCEPTION_SIZE}x{PERCEPTION_SIZE} sensor image, at the start \
                                 of episode {episode}: the perception would see no {} there",
                                object.name, object.name
                            ),
                        )));
                    }
                }
            }
        }
    }
    Ok(None)
}
