//! The observation shift against the sensor image, object by object: a pixel shift that
//! moves an object's projected centre out of the perception camera's image at the start of
//! an episode is refused by name, in every kind (the state kinds perceive that centre, the
//! vision kinds render and localize the object in that image; before this check a state
//! protocol took a shift that put every cube off the image and reported GO).

use std::sync::Arc;

use csa_core::{ResolvedSpec, ShiftSpec};
use mujoco::Model;
use tasks::shift::PERCEPTION_SIZE;
use tasks::{EnvOptions, ShiftedEnv};

use crate::EvalError;

/// Start states checked beside the protocol's own episodes: the task's first episodes, a
/// sample of its start distribution (the objects' spawn regions). A sample can miss a rare
/// start, which is why the protocol's own episodes are checked too: measured with this check
/// at 2,000 episodes (`csa list --configs` on copies of stack-residual), a 32-px shift first
/// leaves StackCube's image at episode 32 (cubeA at 98.4 px) and a −32-px one only at
/// episode 436, while −28 px never does.
pub(super) const SAMPLED_EPISODES: u64 = 200;

/// The field and the reason when any extreme of `spec`'s pixel shift (each end of a drawn
/// range) moves an object's projected centre out of the `PERCEPTION_SIZE`² image at the
/// start of one of `episodes` of `task`, naming the object, the episode and where its
/// centre lands; `None` when every centre stays in.
pub(super) fn off_image(
    task: &str,
    scene: impl FnOnce() -> Result<Arc<Model>, EvalError>,
    options: EnvOptions,
    spec: &ShiftSpec,
    episodes: impl IntoIterator<Item = u64>,
) -> Result<Option<(String, String)>, EvalError> {
    let Some(pixel) = spec.observation.as_ref().and_then(|o| o.pixel.as_ref()) else {
        return Ok(None);
    };
    let ends =
        |m: &Option<csa_core::spec::Magnitude>| m.as_ref().map_or((0.0, 0.0), |m| m.bounds());
    let (dx, dy) = (ends(&pixel.dx), ends(&pixel.dy));
    let source = ResolvedSpec {
        observation: None,
        policy: None,
        actuator: None,
        dynamics: None,
    };
    let mut env = ShiftedEnv::with_source(task, scene()?, options, &source)?;
    let size = PERCEPTION_SIZE as f64;
    for episode in episodes {
        let state = env.reset(episode)?;
        for (object, px) in state.objects.iter().zip(env.object_pixels(&state)) {
            for (axis, field, (lo, hi)) in [(0, "dx", dx), (1, "dy", dy)] {
                for shift in [lo, hi] {
                    let moved = px[axis] + shift;
                    if !(0.0..size).contains(&moved) {
                        return Ok(Some((
                            format!("shift.observation.pixel.{field}"),
                            format!(
                                "a shift of {shift} px moves {}'s projected centre from {:.1} \
                                 to {moved:.1} px, out of the {PERCEPTION_SIZE}x{PERCEPTION_SIZE} \
                                 sensor image, at the start of episode {episode}: the perception \
                                 would see no {} there",
                                object.name, px[axis], object.name
                            ),
                        )));
                    }
                }
            }
        }
    }
    Ok(None)
}
