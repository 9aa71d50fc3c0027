//! ManiSkill 3.0.1's `normalized_dense` rewards, ours ([`tasks::reward`]) evaluated on
//! ManiSkill's recorded states set into our scene, against the rewards ManiSkill recorded
//! for the same steps (`../shared/reference/maniskill_demos`).
//!
//! ManiSkill's `RecordEpisode` stores `rewards[t]` for the state action t led to, which is
//! `env_states` row t + 1; the test checks that alignment against the one-row-early one.
//!
//! Tolerances are measured with `cargo test -p tasks --test maniskill reward -- --nocapture`,
//! which prints each task's largest error and where it is.

#![allow(
    clippy::print_stdout,
    reason = "the tests print the measured tables their bounds come from"
)]

use super::demo;

use tasks::maniskill::{read_trajectories, rewards_on_recorded_states};
use tasks::reward::{ManiskillReward, RewardMode};
use tasks::{Env, EnvOptions};

/// Our rewards on one file's recorded states against the recorded ones.
#[derive(Debug)]
struct Agreement {
    /// max |ours(row t + 1) − recorded t|, with our grasp test.
    aligned: f64,
    /// The same one row early (row t).
    early: f64,
    /// max over steps of the smaller error of the two grasp flags: what is left when the
    /// grasp test, which reads contact forces a recorded state does not carry, is set aside.
    geometry: f64,
    /// Steps whose aligned error exceeds 1e-4 (all of them explained by the grasp flag).
    grasp_steps: usize,
    steps: usize,
    worst: String,
}

fn agreement(task: &str) -> Agreement {
    let file = read_trajectories(&demo(task)).unwrap();
    assert_eq!(file.reward_mode.as_deref(), Some("normalized_dense"));
    let mut a = Agreement {
        aligned: 0.0,
        early: 0.0,
        geometry: 0.0,
        grasp_steps: 0,
        steps: 0,
        worst: String::new(),
    };
    for episode in &file.episodes {
        let ours = rewards_on_recorded_states(&file, episode, RewardMode::NormalizedDense).unwrap();
        assert_eq!(ours.len(), episode.len() + 1);
        for (t, &recorded) in episode.rewards.iter().enumerate() {
            let here = ours[t + 1];
            let e = (here.reward - recorded).abs();
            if e > a.aligned {
                a.aligned = e;
                a.worst = format!(
                    "{} step {}: ours {:.6} (grasped {}), ManiSkill {:.6}",
                    episode.group,
                    t + 1,
                    here.reward,
                    here.is_grasped,
                    recorded
                );
            }
            if e > 1e-4 {
                a.grasp_steps += 1;
            }
            a.geometry = a
                .geometry
                .max(e.min((here.reward_other_grasp - recorded).abs()));
            a.early = a.early.max((ours[t].reward - recorded).abs());
            a.steps += 1;
        }
    }
    println!(
        "{task}: max |error| {:.3e} at {}; one row early {:.3e}; grasp flag aside {:.3e}; \
         {} of {} steps off by the grasp flag",
        a.aligned, a.worst, a.early, a.geometry, a.grasp_steps, a.steps
    );
    a
}

// Measured with `cargo test -p tasks --test maniskill reward -- --nocapture` (2 cores,
// 2026-12-24): max |error| PickCube 3.0e-7, StackCube 4.5e-7, PushCube 4.9e-7; the recorded
// states and rewards are float32 (about 6e-8 relative), so 1e-5 is a tenth of the smallest
// reward step that matters (tanh terms move ~1e-3 per mm) and far above rounding.
const REWARD_TOLERANCE: f64 = 1e-5;

#[test]
fn pick_cube_rewards_match_maniskills_recorded_rewards() {
    let a = agreement("PickCube-v1");
    assert!(a.aligned < REWARD_TOLERANCE, "{a:?}");
    assert!(
        a.early > 100.0 * a.aligned,
        "the recorded reward is of the state after the action"
    );
}

#[test]
fn stack_cube_rewards_match_maniskills_recorded_rewards() {
    let a = agreement("StackCube-v1");
    assert!(a.aligned < REWARD_TOLERANCE, "{a:?}");
    assert!(
        a.early > 100.0 * a.aligned,
        "the recorded reward is of the state after the action"
    );
}

#[test]
fn push_cube_rewards_match_maniskills_recorded_rewards() {
    let a = agreement("PushCube-v1");
    assert!(a.aligned < REWARD_TOLERANCE, "{a:?}");
    assert!(
        a.early > 100.0 * a.aligned,
        "the recorded reward is of the state after the action"
    );
}

/// PegInsertionSide's reward asks `is_grasping(peg, max_angle = 20)`: each finger's contact
/// force within 20° of its opening direction. On ManiSkill's recorded states set into our
/// scene, MuJoCo's contact forces (friction included) lean 20–35° on some steps where
/// PhysX's leaned less, so our flag says "not grasped" there and the reward drops by the
/// grasped terms. Every other term matches to float32 rounding, which is what this asserts;
/// the number of flag steps is bounded by its measurement.
#[test]
fn peg_insertion_rewards_match_maniskills_recorded_rewards_but_for_the_grasp_flag() {
    let a = agreement("PegInsertionSide-v1");
    assert!(a.geometry < REWARD_TOLERANCE, "{a:?}");
    // Measured: 57 of 731 steps (traj_0..4; the printed line), with every other term within
    // 2.7e-7; 70 leaves room for a change in contact settings, while a broken grasp test or
    // state setting flips hundreds (every grasped step).
    assert!(a.grasp_steps <= 70, "{a:?}");
    assert!(
        a.early > 100.0 * a.geometry,
        "the recorded reward is of the state after the action"
    );
}

#[test]
fn reward_modes_are_maniskills_names_and_sparse_is_the_success_flag() {
    for mode in RewardMode::ALL {
        assert_eq!(RewardMode::from_name(mode.name()), Some(mode));
        assert_eq!(
            serde_json::to_value(mode).unwrap(),
            serde_json::Value::from(mode.name())
        );
    }
    let file = read_trajectories(&demo("PickCube-v1")).unwrap();
    let episode = &file.episodes[0];
    let of = |mode| -> Vec<f64> {
        rewards_on_recorded_states(&file, episode, mode)
            .unwrap()
            .iter()
            .map(|r| r.reward)
            .collect()
    };
    let (sparse, dense, normalized) = (
        of(RewardMode::Sparse),
        of(RewardMode::Dense),
        of(RewardMode::NormalizedDense),
    );
    for t in 0..sparse.len() {
        assert!(sparse[t] == 0.0 || sparse[t] == 1.0);
        assert!((dense[t] / 5.0 - normalized[t]).abs() < 1e-12);
        if sparse[t] == 1.0 {
            assert_eq!(dense[t], 5.0, "success is the maximum");
        }
    }
    assert_eq!(
        sparse.iter().position(|&s| s == 1.0),
        episode.success_step(),
        "ManiSkill's success flag on its own states (row t + 1 is step t + 1's state)"
    );
}

/// On a fresh episode of our own environment nothing is grasped, placed or reached, so each
/// task's dense reward is its reaching term alone, computed here by hand from the state.
#[test]
fn on_a_fresh_episode_of_our_env_the_reward_is_the_reaching_term_alone() {
    let reach = |a: [f64; 3], b: [f64; 3], k: f64| {
        let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        1.0 - (k * d).tanh()
    };
    for (task, max) in [
        ("PickCube-v1", 5.0),
        ("StackCube-v1", 8.0),
        ("PushCube-v1", 4.0),
        ("PegInsertionSide-v1", 10.0),
    ] {
        let mut env = Env::make(task, EnvOptions::default()).unwrap();
        let state = env.reset(3).unwrap();
        let reward = ManiskillReward::new(task, env.sim().model()).unwrap();
        assert_eq!(reward.max_dense(), max);
        let info = reward.evaluate(env.sim());
        assert!(!info.success && !info.is_grasped, "{task}: {info:?}");
        let object = &state.objects[0];
        let expected = match task {
            "PickCube-v1" => reach(object.pos, state.tcp_pos, 5.0),
            "StackCube-v1" => 2.0 * reach(object.pos, state.tcp_pos, 5.0),
            "PushCube-v1" => {
                let p = object.pos;
                reach([p[0] - 0.025, p[1], p[2]], state.tcp_pos, 5.0)
            }
            _ => {
                // The peg's tail-side grasp point, 6 cm back along its own x axis.
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    object.quat[0],
                    object.quat[1],
                    object.quat[2],
                    object.quat[3],
                ));
                let back = nalgebra::Vector3::from(object.pos)
                    + q * nalgebra::Vector3::new(-0.06, 0.0, 0.0);
                reach(back.into(), state.tcp_pos, 4.0)
            }
        };
        assert!(
            (info.dense - expected).abs() < 1e-12,
            "{task}: {} vs {expected}",
            info.dense
        );
        let normalized = reward.reward(env.sim(), RewardMode::NormalizedDense);
        assert!((normalized - expected / max).abs() < 1e-12);
        assert_eq!(reward.reward(env.sim(), RewardMode::Sparse), 0.0);
    }
}
