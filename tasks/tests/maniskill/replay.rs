//! ManiSkill 3.0.1's own motion-planning demonstrations (`../shared/reference/maniskill_demos`,
//! seeds 0–4 of four tasks, `pd_joint_pos`) replayed open loop on our scenes from their
//! recorded initial states: which episodes succeed here, when, and how far our TCP and
//! objects drift from ManiSkill's recorded states.
//!
//! The bounds are measured, not chosen: each says the value it was set from and the command
//! (`cargo test -p tasks --test maniskill replay -- --nocapture` prints every table).

#![allow(
    clippy::print_stdout,
    reason = "the tests print the measured tables their bounds come from"
)]

use super::demo;

use tasks::maniskill::{ReplayReport, read_trajectories, replay};

fn replayed(task: &str) -> ReplayReport {
    let file = read_trajectories(&demo(task)).expect("the reference file reads");
    assert_eq!(file.env_id, task);
    assert_eq!(file.episodes.len(), 5, "seeds 0–4");
    let report = replay(&file, 0).expect("the replay runs");
    println!("{}", report.table());
    report
}

/// Every episode that succeeded in ManiSkill succeeds here, and our TCP and objects stay
/// within the measured bounds of ManiSkill's.
fn assert_successes_carry_over(report: &ReplayReport, tcp_max_mm: f64, object_max_mm: f64) {
    for e in &report.episodes {
        if e.success_there {
            assert!(
                e.success_here,
                "{} {}: succeeded in ManiSkill at step {:?}, not here (TCP max {:.1} mm, \
                 objects {:?} mm)",
                report.task,
                e.episode,
                e.success_step_there,
                e.tcp.max_mm,
                e.objects
                    .iter()
                    .map(|o| o.divergence.max_mm)
                    .collect::<Vec<_>>()
            );
        }
        assert!(
            e.tcp.max_mm < tcp_max_mm,
            "{} {}: TCP diverged {:.2} mm (bound {tcp_max_mm} mm)",
            report.task,
            e.episode,
            e.tcp.max_mm
        );
        for o in &e.objects {
            assert!(
                o.divergence.max_mm < object_max_mm,
                "{} {}: {} diverged {:.2} mm (bound {object_max_mm} mm)",
                report.task,
                e.episode,
                o.name,
                o.divergence.max_mm
            );
        }
    }
}

#[test]
fn pick_cube_demonstrations_succeed_here_as_they_did_in_maniskill() {
    let report = replayed("PickCube-v1");
    // Measured (the printed table): TCP max 0.1 mm, cube max 2.5 mm over seeds 0–4; the
    // bounds are twice that and more, well below a real break (a wrong joint or a dropped
    // cube is centimetres).
    assert_successes_carry_over(&report, 1.0, 5.0);
}

#[test]
fn stack_cube_demonstrations_succeed_here_as_they_did_in_maniskill() {
    let report = replayed("StackCube-v1");
    // Measured: TCP max 0.7 mm, cubes max 2.9 mm.
    assert_successes_carry_over(&report, 2.0, 6.0);
}

#[test]
fn push_cube_demonstrations_succeed_here_as_they_did_in_maniskill() {
    let report = replayed("PushCube-v1");
    // Measured: TCP max 19.9 mm, cube max 16.5 mm, both in seed 1, where the cube slides
    // differently under the push (success at step 70 here, 62 there); the other seeds stay
    // under 4.1 mm. Pushing is contact-driven, the one task where the gap grows this much.
    assert_successes_carry_over(&report, 25.0, 20.0);
}

#[test]
fn failed_peg_episodes_are_reported_with_their_divergence() {
    let report = replayed("PegInsertionSide-v1");
    let failed: Vec<_> = report
        .episodes
        .iter()
        .filter(|e| !e.success_there)
        .collect();
    assert_eq!(failed.len(), 3, "seeds 0, 1 and 3 failed in ManiSkill");
    for e in &report.episodes {
        let sizes = e
            .peg_sizes
            .expect("the peg's sizes come from the observations");
        assert!((0.085..0.125).contains(&sizes.half_length), "{sizes:?}");
        assert!(e.tcp.per_step_mm.len() == e.steps && e.tcp.max_mm.is_finite());
        assert_eq!(e.objects.len(), 1);
        // Measured: TCP max 76.1 mm and peg max 114.4 mm (seed 1 and 0, where our peg jams
        // or slips at the hole); a blow-up or a wrong scene would be far beyond.
        assert!(
            e.tcp.max_mm < 120.0,
            "{}: TCP {} mm",
            e.episode,
            e.tcp.max_mm
        );
        assert!(
            e.objects[0].divergence.max_mm < 180.0,
            "{}: peg {} mm",
            e.episode,
            e.objects[0].divergence.max_mm
        );
        println!(
            "{} there {} @{:?}, here {} @{:?} (ManiSkill's rule @{:?}); TCP {:.2}/{:.2} mm, \
             peg {:.2}/{:.2} mm",
            e.episode,
            e.success_there,
            e.success_step_there,
            e.success_here,
            e.success_step_here,
            e.maniskill_success_step_here,
            e.tcp.mean_mm,
            e.tcp.max_mm,
            e.objects[0].divergence.mean_mm,
            e.objects[0].divergence.max_mm,
        );
    }
}

#[test]
fn peg_sizes_are_written_as_the_tasks_own_reconfiguration_writes_them() {
    use tasks::maniskill::PegEpisodeSizes;
    use tasks::{Env, EnvOptions, PegSizes, task_entry};
    for seed in [0, 7, 42] {
        let sizes = PegSizes::sample(seed);
        let mut env = Env::make("PegInsertionSide-v1", EnvOptions::default()).unwrap();
        env.configure(seed).unwrap();
        let theirs = env.sim().model();
        let mut ours = task_entry("PegInsertionSide-v1")
            .unwrap()
            .load_model()
            .unwrap();
        PegEpisodeSizes {
            half_length: sizes.half_length,
            half_width: sizes.half_width,
            hole_offset: sizes.hole_offset,
        }
        .write(&mut ours)
        .unwrap();
        for name in [
            "peg",
            "peg_head",
            "peg_tail",
            "box_top",
            "box_bottom",
            "box_left",
            "box_right",
        ] {
            let g = ours.geom_id(name).unwrap().index();
            assert_eq!(ours.geom_size()[g], theirs.geom_size()[g], "{name} size");
            assert_eq!(ours.geom_pos()[g], theirs.geom_pos()[g], "{name} pos");
            assert_eq!(
                ours.geom_rbound()[g],
                theirs.geom_rbound()[g],
                "{name} rbound"
            );
        }
        let b = ours.body_id("peg").unwrap().index();
        assert_eq!(ours.body_mass()[b], theirs.body_mass()[b]);
        assert_eq!(ours.body_inertia()[b], theirs.body_inertia()[b]);
    }
}

#[test]
fn our_forward_kinematics_reproduces_maniskills_recorded_tcp() {
    for task in [
        "PickCube-v1",
        "StackCube-v1",
        "PushCube-v1",
        "PegInsertionSide-v1",
    ] {
        let file = read_trajectories(&demo(task)).unwrap();
        for episode in &file.episodes {
            let report = tasks::maniskill::replay_episode(&file, episode).unwrap();
            let fk = report
                .fk_check_max_mm
                .expect("state observations are recorded");
            // Measured: at most 0.001 mm (float32 rounding of the recorded joints and pose).
            assert!(fk < 0.01, "{task} {}: FK off by {fk} mm", episode.group);
            assert!(
                report.root_offset_mm < 1e-3,
                "{task}: root {} mm",
                report.root_offset_mm
            );
        }
    }
}

#[test]
fn the_replay_report_serializes_to_json_with_every_episode() {
    let report = replayed("PushCube-v1");
    let json: serde_json::Value = serde_json::from_str(&report.to_json().unwrap()).unwrap();
    assert_eq!(json["task"], "PushCube-v1");
    let episodes = json["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 5);
    for key in [
        "success_there",
        "success_step_here",
        "tcp",
        "objects",
        "rewards",
        "joints_max_rad",
    ] {
        assert!(episodes[0].get(key).is_some(), "missing {key}");
    }
    assert!(json["unmapped"].as_array().unwrap().iter().any(|u| {
        u["field"]
            .as_str()
            .is_some_and(|f| f.contains("table-workspace"))
    }));
}
