//! Every protocol config, whatever its kind, end to end on a small configuration (2 seeds,
//! one episode per arm and mix): the shared pipeline checks on real closed-loop runs, not
//! the headline numbers. One test binary for all protocols, so a new config or kind is
//! tested the moment it exists, without a new link.

use std::path::{Path, PathBuf};

use csa_core::{Holdout, Mask, TrainMask};
use eval::perception::GraspSense;
use eval::protocol::Protocol;
use eval::protocol::bc::BcConfig;
use eval::protocol::registry::{KINDS, load_all};
use eval::run::work::{LocalReport, Merged, Work, run_local};
use eval::summary::{SeedResult, Summary};
use eval::sweep::{Axis, Sweep, SweepMode, SweepSummary};

/// These tests check that a recomputation gives the same bytes (resumed, at another thread
/// count, one mix alone). Reuse of identical work stays on, but between the two runs they
/// compare they call `forget_reused`, so the second run recomputes instead of reading the
/// first back; `csa/tests/cli.rs` checks that reuse changes no byte.
fn recompute_from_here() {
    eval::protocol::forget_reused();
}

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

fn small(p: Protocol) -> Protocol {
    let mut p = p.quick();
    p.settings_mut().residual_mut().identify.n_transition_probes = 48;
    // A protocol of families evaluates on three of its mixes here: the first pair, the
    // first pair of two factors of one module, and all of its factors (a listed `held_out`).
    if !p.factors().is_paper() {
        let mixes = p.factors().mixes();
        let within = mixes
            .iter()
            .find(|m| {
                m.count() == 2
                    && m.factors()
                        .all(|f| Some(f.module()) == m.factors().next().map(|g| g.module()))
            })
            .copied();
        let mut listed = vec![mixes[0]];
        listed.extend(within.filter(|m| *m != mixes[0]));
        listed.push(p.factors().all());
        p.common.held_out = Some(listed);
    }
    p
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("csa-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn run_with_threads(p: &Protocol, root: &Path, threads: usize) -> (LocalReport, Summary) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let work = Work::Run {
        protocol: p.clone(),
        run: "main".into(),
    };
    let report = pool
        .install(|| run_local(&work, root, false, &|_| {}))
        .expect("protocol runs");
    let Merged::Run(summary) = report.merged.clone() else {
        panic!("a protocol run merges into a summary")
    };
    (report, summary)
}

/// The shared checks: every arm on every held-out mix, intervals around their means, the
/// files of DESIGN §8, and a resumed one-thread run that gives the same bytes.
fn check_pipeline(p: &Protocol) -> Summary {
    let id = p.id().to_string();
    let kind = p.kind();
    let root = scratch(&id);
    let (report, summary) = run_with_threads(p, &root, 2);
    assert_eq!((report.computed, report.resumed), (2, 0), "{id}");
    let dir = root.join(&id).join("main");

    assert_eq!(summary.held_out, p.held_out(), "{id}");
    for &arm in kind.arms() {
        let a = summary
            .arms
            .get(&arm)
            .unwrap_or_else(|| panic!("{id}: arm {arm} missing"));
        assert_eq!(a.per_seed.len(), 2, "{id}: {arm} per seed");
        for mix in &p.held_out() {
            assert!(
                a.per_mix[mix].is_finite(),
                "{id}: {arm} not evaluated on {mix}"
            );
        }
        assert!(
            a.ci95_bootstrap[0] <= a.success_mean + 1e-12
                && a.success_mean <= a.ci95_bootstrap[1] + 1e-12,
            "{id}: {arm} bootstrap CI"
        );
        assert!(
            a.ci95_t[0] <= a.success_mean + 1e-12 && a.success_mean <= a.ci95_t[1] + 1e-12,
            "{id}: {arm} t CI"
        );
    }
    assert_eq!(
        summary.arms.keys().copied().collect::<Vec<_>>().len(),
        kind.arms().len(),
        "{id}: arms the kind does not declare"
    );
    // The evaluation seeds, from the config's first_seed on (never its calibration seeds).
    let first = p.common.first_seed;
    assert!(first >= p.common.calibration_seeds.end, "{id}");
    let second_seed = format!("seeds/{}.json", first + 1);
    for f in [
        "config.toml",
        "summary.json",
        "table.md",
        "success.png",
        &format!("seeds/{first}.json"),
        &second_seed,
    ] {
        assert!(dir.join(f).is_file(), "{id}: {f} missing");
    }
    if kind.name() == "delay" {
        assert!(dir.join("stress.png").is_file(), "{id}: stress.png missing");
    }

    // A resumed run (one seed lost) on one thread gives the same bytes, and says what it
    // resumed.
    let original = std::fs::read(dir.join("summary.json")).unwrap();
    std::fs::remove_file(dir.join(&second_seed)).unwrap();
    recompute_from_here();
    let (again, _) = run_with_threads(p, &root, 1);
    assert_eq!((again.computed, again.resumed), (1, 1), "{id}");
    assert_eq!(
        std::fs::read(dir.join("summary.json")).unwrap(),
        original,
        "{id}: resumed one-thread run differs"
    );
    std::fs::remove_dir_all(&root).unwrap();
    summary
}

#[test]
fn every_protocol_passes_the_shared_pipeline_checks() {
    let protocols = load_all(&configs_dir()).expect("shipped configs are valid");
    for kind in KINDS {
        assert!(
            protocols.iter().any(|p| p.kind().name() == kind.name()),
            "kind {} is registered but has no config to test",
            kind.name()
        );
    }
    // A config that only varies another of the same kind, task and robot (an ablation, a
    // camera variant) in what does not change the code path runs the same pipeline: it is
    // validated by loading, and the first of each such family runs.
    let mut families = std::collections::BTreeSet::new();
    let mut first_of_each = Vec::new();
    for p in protocols {
        // What changes the code path: the kind, task, controller (its command space) and
        // robot, for a vision kind whether the goal is localized and how grasps are decided,
        // and for a BC kind the policy's shape.
        let sensing = p.kind().sensing(&p);
        let family = (
            p.kind().name(),
            p.common.task.clone(),
            p.common.controller,
            p.common.robot.map(tasks::RobotVariant::name),
            sensing
                .as_ref()
                .map(|s| (s.goal_cameras.is_empty(), s.grasp == GraspSense::Geometry)),
            // Whether it names its own factors (families), which changes every fit's loop, and
            // whether a state kind's observation block holds a camera motion (the view class's
            // fits; a rendered kind's camera adds rendering from the moved pose and undoing the
            // motion on what it localizes, which `eval/tests/vision.rs` checks on real frames),
            // and whether the policy block holds a frame weight (the frame class's fits).
            p.factors().is_paper(),
            p.settings().residual().identify.camera_motion && sensing.is_none(),
            p.settings().residual().identify.command_frame,
            // For a BC kind, the policy's input (phase scaffold or not) and layers.
            p.settings_as::<BcConfig>()
                .map(|c| (c.policy.phase_scaffold, c.policy.architecture.layer_norm)),
        );
        if !families.insert(family) {
            eprintln!(
                "{}: same pipeline as an earlier config, validated only",
                p.id()
            );
            continue;
        }
        first_of_each.push(small(p));
    }
    // Two at a time: each run's pool has its own threads, and the one-thread rerun of one
    // family would otherwise leave the second core idle. A rerun may then read back work
    // another family computed identically (iga's fits are stack-residual's), which is reuse
    // of the same inputs, not of the run it is compared with.
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| {
                while let Some(p) =
                    first_of_each.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
                {
                    let summary = check_pipeline(p);
                    eprintln!("{}\n{}", p.id(), summary.table_markdown());
                }
            });
        }
    });
}

/// The held-out guard: every kind evaluates only on held-out mixes, and no fit can be
/// given one.
#[test]
fn every_kind_evaluates_only_held_out_mixes_and_fitting_on_one_is_refused() {
    for kind in KINDS {
        assert!(!kind.held_out().is_empty(), "{}", kind.name());
        for &mask in kind.held_out() {
            assert!(
                mask.is_held_out(),
                "{}: {mask} is not held out",
                kind.name()
            );
            let err = TrainMask::new(mask).unwrap_err();
            assert!(err.to_string().contains(&mask.to_string()), "{err}");
        }
    }
    assert!(TrainMask::new(Mask::OBS).is_ok());
    assert_eq!(Holdout::HELD_OUT.len(), 3);
    // Every shipped protocol's mixes, the ones that name families included.
    for p in load_all(&configs_dir()).unwrap() {
        for mask in p.held_out() {
            assert!(mask.is_held_out(), "{}: {mask} is not held out", p.id());
            assert!(TrainMask::new(mask).is_err(), "{}: {mask}", p.id());
        }
    }
}

/// Regression (revision 3): one random stream ran on from the singles' fits through each
/// mix's few-shot estimate and oracle in turn, so the last mix's numbers depended on the
/// mixes before it. Now each has its own stream: a seed's result on one mix is the same
/// whether or not the other mixes run.
#[test]
fn a_seeds_result_on_one_mix_does_not_depend_on_the_other_mixes() {
    for kind in KINDS {
        let p = load_all(&configs_dir())
            .unwrap()
            .into_iter()
            .find(|p| p.kind().name() == kind.name())
            .unwrap();
        let p = small(p);
        let seed = p.seeds()[0];
        let all = kind.held_out();
        let last = *all.last().unwrap();
        let full = kind.run_seed(&p, seed, all).unwrap();
        recompute_from_here();
        let alone = kind.run_seed(&p, seed, &[last]).unwrap();
        let on = |r: &SeedResult, mix: Mask| -> Vec<(String, f64)> {
            let mut v: Vec<(String, f64)> = r
                .success
                .iter()
                .filter_map(|(arm, per_mix)| Some((arm.to_string(), *per_mix.get(&mix)?)))
                .collect();
            v.extend(
                r.extras
                    .iter()
                    .filter(|(k, _)| k.ends_with(&format!("_{mix}")))
                    .map(|(k, x)| (k.clone(), *x)),
            );
            v
        };
        let (a, b) = (on(&full, last), on(&alone, last));
        // Every arm, and the per-mix extras (few-shot θ per factor, the oracle's mix).
        assert!(a.len() >= kind.arms().len() + 4, "{}: {a:?}", p.id());
        for ((ka, xa), (kb, xb)) in a.iter().zip(&b) {
            assert_eq!(ka, kb);
            assert_eq!(xa.to_bits(), xb.to_bits(), "{}: {ka} on {last}", p.id());
        }
        assert_eq!(a.len(), b.len());
        // The seed-level numbers (singles, the dynamics choice) do not depend on the mixes
        // either.
        for (k, x) in &alone.extras {
            if !k.ends_with(&format!("_{last}")) {
                assert_eq!(full.extras[k].to_bits(), x.to_bits(), "{}: {k}", p.id());
            }
        }
    }
}

#[test]
fn a_config_with_a_bad_field_names_file_and_field() {
    let text = std::fs::read_to_string(configs_dir().join("stack-residual.toml")).unwrap();
    let bad = text.replace("actuator_gain = 0.97", "actuator_gain = -0.97");
    let err = Protocol::from_toml(&bad, Path::new("configs/bad.toml")).unwrap_err();
    let chain = format!("{err}: {}", std::error::Error::source(&err).unwrap());
    assert!(
        chain.contains("configs/bad.toml") && chain.contains("actuator_gain"),
        "{chain}"
    );
    let unknown = text.replace("episodes_per_mix", "episodes_per_mixx");
    let err = Protocol::from_toml(&unknown, Path::new("configs/bad.toml")).unwrap_err();
    let chain = format!("{err}: {}", std::error::Error::source(&err).unwrap());
    assert!(chain.contains("episodes_per_mixx"), "{chain}");
}

#[test]
fn a_peg_config_on_another_task_or_with_a_remap_of_the_wrong_space_is_refused_by_name() {
    let pose = std::fs::read_to_string(configs_dir().join("peg-pose7.toml")).unwrap();
    let joint = std::fs::read_to_string(configs_dir().join("peg-joint8.toml")).unwrap();
    let chain = |toml: &str| {
        let err = Protocol::from_toml(toml, Path::new("configs/bad.toml")).unwrap_err();
        let mut s = err.to_string();
        let mut source = std::error::Error::source(&err);
        while let Some(e) = source {
            s += &format!(": {e}");
            source = e.source();
        }
        s
    };
    let other = chain(&pose.replace("task = \"PegInsertionSide-v1\"", "task = \"PickCube-v1\""));
    assert!(
        other.contains("configs/bad.toml") && other.contains("task"),
        "{other}"
    );
    // pose7's 3-entry TCP remap on joint commands, and joint8's 7-entry one on TCP commands.
    let tcp_remap_on_joints = chain(&pose.replace(
        "controller = \"pd_ee_delta_pose\"",
        "controller = \"pd_joint_pos\"",
    ));
    assert!(
        tcp_remap_on_joints.contains("shift.policy")
            && tcp_remap_on_joints.contains("covers 3 command entries")
            && tcp_remap_on_joints.contains("7 joint entries"),
        "{tcp_remap_on_joints}"
    );
    let joint_remap_on_tcp = chain(&joint.replace(
        "controller = \"pd_joint_pos\"",
        "controller = \"pd_ee_delta_pose\"",
    ));
    assert!(
        joint_remap_on_tcp.contains("shift.policy")
            && joint_remap_on_tcp.contains("covers 7 command entries"),
        "{joint_remap_on_tcp}"
    );
    let delta = chain(&joint.replace(
        "controller = \"pd_joint_pos\"",
        "controller = \"pd_joint_delta_pos\"",
    ));
    assert!(
        delta.contains("controller") && delta.contains("pd_joint_delta_pos"),
        "{delta}"
    );
    let delayed = chain(&joint.replace("actuator_gain = ", "delay = 1\nactuator_gain = "));
    assert!(
        delayed.contains("shift.dynamics.delay") && delayed.contains("joint-space"),
        "{delayed}"
    );
    // No delay is estimated in joint space either, and a sequence must fit the 7-entry
    // remap at every lag tried.
    let estimated = chain(&joint.replace("max_delay = 0", "max_delay = 2"));
    assert!(
        estimated.contains("peg.residual.identify.max_delay") && estimated.contains("must be 0"),
        "{estimated}"
    );
    let short = chain(&joint.replace("max_delay = 0", "max_delay = 0\nsequence_len = 7"));
    assert!(
        short.contains("peg.residual.identify.sequence_len") && short.contains("at least 8"),
        "{short}"
    );
    // The cube kinds stay in TCP space.
    let stack = std::fs::read_to_string(configs_dir().join("stack-residual.toml")).unwrap();
    let stack_joint = chain(&stack.replace(
        "controller = \"pd_ee_delta_pose\"",
        "controller = \"pd_joint_pos\"",
    ));
    assert!(
        stack_joint.contains("controller") && stack_joint.contains("pd_ee_delta_pose"),
        "{stack_joint}"
    );
}

/// The drive's coordinates (`dynamics_coords = "drive"`) have a joint-state `z`, over which no
/// lead model is fitted, so, as in joint space, a delay, configured or estimated, is refused
/// by name unless the lead is the simulator, which is accepted there; a value that is not a
/// coordinate system is refused with the field.
#[test]
fn drive_coordinates_with_a_delay_need_the_simulator_lead() {
    let stack = std::fs::read_to_string(configs_dir().join("stack-residual.toml")).unwrap();
    let delay = std::fs::read_to_string(configs_dir().join("stack-delay.toml")).unwrap();
    let chain = |toml: &str| {
        let err = Protocol::from_toml(toml, Path::new("configs/bad.toml")).unwrap_err();
        let mut s = err.to_string();
        let mut source = std::error::Error::source(&err);
        while let Some(e) = source {
            s += &format!(": {e}");
            source = e.source();
        }
        s
    };
    // stack-residual is in the drive's coordinates with no delay estimated (revision 6).
    assert!(stack.contains("dynamics_coords = \"drive\"") && stack.contains("max_delay = 0\n"));
    Protocol::from_toml(&stack, Path::new("configs/ok.toml")).unwrap();
    let estimated = chain(&stack.replace("max_delay = 0\n", ""));
    assert!(
        estimated.contains("residual.identify.max_delay")
            && estimated.contains("dynamics_coords = \"drive\""),
        "{estimated}"
    );
    let delayed = chain(&delay.replace(
        "probe_noise = 0.1",
        "probe_noise = 0.1\ndynamics_coords = \"drive\"",
    ));
    assert!(
        delayed.contains("shift.dynamics.delay")
            && delayed.contains("dynamics_coords")
            && delayed.contains("simulator_lead"),
        "{delayed}"
    );
    let simulated = delay
        .replace(
            "probe_noise = 0.1",
            "probe_noise = 0.1\ndynamics_coords = \"drive\"",
        )
        .replace("direct_lead = true", "simulator_lead = true");
    Protocol::from_toml(&simulated, Path::new("configs/ok.toml")).unwrap();
    let unknown = chain(&stack.replace(
        "dynamics_coords = \"drive\"",
        "dynamics_coords = \"joints\"",
    ));
    assert!(
        unknown.contains("dynamics_coords") && unknown.contains("drive"),
        "{unknown}"
    );
    // Joint-position commands are the drive's setpoints already.
    let joint = std::fs::read_to_string(configs_dir().join("peg-joint8.toml")).unwrap();
    let joint_drive = chain(&joint.replace(
        "probe_noise = 0.05",
        "probe_noise = 0.05\ndynamics_coords = \"drive\"",
    ));
    assert!(
        joint_drive.contains("peg.residual.dynamics_coords")
            && joint_drive.contains("pd_joint_pos"),
        "{joint_drive}"
    );
}

/// A sweep's local run and the summary it merged.
struct SweepRun {
    computed: usize,
    resumed: usize,
    summary: SweepSummary,
}

fn sweep_with_threads(sweep: &Sweep, root: &Path, threads: usize) -> SweepRun {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let report = pool
        .install(|| run_local(&Work::Sweep(sweep.clone()), root, false, &|_| {}))
        .expect("sweep runs");
    let Merged::Sweep(summary) = report.merged else {
        panic!("a sweep merges into a sweep summary")
    };
    SweepRun {
        computed: report.computed,
        resumed: report.resumed,
        summary,
    }
}

fn small_stack() -> Protocol {
    small(Protocol::load(&configs_dir().join("stack-residual.toml")).unwrap())
}

/// A singles sweep writes one folder per cell, `sweep.json` in its fixed schema, `sweep.md`
/// and the figure; a resumed one-thread run (one unit lost) gives the same bytes as the
/// two-thread run and says what it resumed.
#[test]
fn a_sweep_resumes_and_is_identical_at_one_and_two_threads() {
    let axes = vec!["dynamics.actuator_gain=0.97,0.99".parse().unwrap()];
    let s = Sweep::new(small_stack(), axes, SweepMode::Singles, 3..5, None).unwrap();
    assert_eq!(s.name, "dynamics.actuator_gain-singles");
    let root = scratch("sweep");
    let first = sweep_with_threads(&s, &root, 2);
    assert_eq!((first.computed, first.resumed), (4, 0));
    let dir = s.dir(&root);
    for f in [
        "sweep.json",
        "sweep.md",
        "sweep.png",
        "cells/dynamics.actuator_gain=0.97/seeds/3.json",
        "cells/dynamics.actuator_gain=0.99/seeds/4.json",
        "cells/dynamics.actuator_gain=0.99/config.toml",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let bytes = std::fs::read(dir.join("sweep.json")).unwrap();
    let json: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    assert_eq!(json["protocol"], "stack-residual");
    assert_eq!(
        json["fields"],
        serde_json::json!(["dynamics.actuator_gain"])
    );
    assert_eq!(json["seeds"], serde_json::json!([3, 4]));
    let cells = json["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2);
    assert_eq!(cells[1]["set"]["dynamics.actuator_gain"], 0.99);
    for factor in ["obs", "pol", "dyn"] {
        let single = &cells[0]["singles"][factor];
        for key in ["zero_shot", "own_inverse"] {
            let x = single[key].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{factor} {key} {x}");
        }
        assert_eq!(single["n"], 2, "2 seeds x 1 episode");
    }
    assert!(cells[0].get("arms").is_none());
    // Each cell deploys its own value.
    let recorded =
        std::fs::read_to_string(dir.join("cells/dynamics.actuator_gain=0.97/config.toml")).unwrap();
    assert!(recorded.contains("actuator_gain = 0.97"), "{recorded}");

    std::fs::remove_file(dir.join("cells/dynamics.actuator_gain=0.97/seeds/4.json")).unwrap();
    recompute_from_here();
    let again = sweep_with_threads(&s, &root, 1);
    assert_eq!((again.computed, again.resumed), (1, 3));
    assert_eq!(std::fs::read(dir.join("sweep.json")).unwrap(), bytes);
    std::fs::remove_dir_all(&root).unwrap();
}

/// Without `--singles`, a cell runs the kind's held-out arms, each on every held-out mix,
/// and `sweep.json` reports them under `arms`.
#[test]
fn an_arms_sweep_reports_every_arm_of_the_kind() {
    let p = small_stack();
    let kind = p.kind();
    let axes = vec!["dynamics.actuator_gain=0.98".parse().unwrap()];
    let s = Sweep::new(p, axes, SweepMode::Arms, 100..101, None).unwrap();
    let root = scratch("sweep-arms");
    let report = sweep_with_threads(&s, &root, 2);
    let arms = report.summary.cells[0].arms.as_ref().unwrap();
    for arm in kind.arms() {
        let a = &arms[arm];
        assert!(a.ci95_bootstrap[0] <= a.success_mean && a.success_mean <= a.ci95_bootstrap[1]);
    }
    assert!(report.summary.cells[0].singles.is_none());
    let cell = s.dir(&root).join("cells/dynamics.actuator_gain=0.98");
    let summary: Summary =
        serde_json::from_slice(&std::fs::read(cell.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary.held_out, kind.held_out());
    std::fs::remove_dir_all(&root).unwrap();
}

/// `--set` with a field the ShiftSpec does not have, or a value its rules refuse, is an
/// error naming the config file and the field; so is a cell that would break the kind's
/// rules. A cell keeps every factor of the protocol, so its fits stay on training masks
/// and its arms on the held-out mixes.
#[test]
fn a_sweep_refuses_bad_fields_and_values_and_keeps_the_held_out_guard() {
    let p = small_stack();
    for (set, field) in [
        ("dynamics.actuator_gainn=0.9", "dynamics.actuator_gainn"),
        ("dynamics.actuator_gain=-0.9", "dynamics.actuator_gain"),
        ("observation.pixel.dz=1", "observation.pixel.dz"),
        ("policy.matrix=1", "policy.matrix"),
    ] {
        let axes = vec![set.parse().unwrap()];
        let err = Sweep::new(p.clone(), axes, SweepMode::Singles, 0..1, None).unwrap_err();
        let chain = format!(
            "{err}: {}",
            std::error::Error::source(&err).map_or(String::new(), |s| s.to_string())
        );
        assert!(
            chain.contains(field) && chain.contains("stack-residual.toml"),
            "{set}: {chain}"
        );
    }
    assert!("dynamics.actuator_gain".parse::<Axis>().is_err());
    assert!("dynamics.actuator_gain=0.9,x".parse::<Axis>().is_err());
    assert!("dynamics.actuator_gain=0.9,0.9".parse::<Axis>().is_err());
    let axes = vec!["dynamics.joint_damping=2,4".parse().unwrap()];
    let s = Sweep::new(p.clone(), axes, SweepMode::Singles, 0..2, None).unwrap();
    for cell in &s.cells {
        assert_eq!(cell.protocol.spec.mask(), Mask::ALL);
        for &mask in cell.protocol.kind().held_out() {
            assert!(mask.is_held_out() && TrainMask::new(mask).is_err());
        }
    }
}

/// The delay kind's stress on a real seed of each of its configs: the declared-commutative
/// pair's two orders send the same commands, the policy × delay pair's do not, the additive
/// algebra's commutator is exactly 0, and the delay is found.
#[test]
fn the_delay_stress_separates_the_commutative_pair_from_the_delay_pair() {
    use eval::protocol::delay::ADDITIVE_COMMUTATOR;
    use eval::protocol::pipeline::stress_key;
    let delay_configs: Vec<Protocol> = load_all(&configs_dir())
        .unwrap()
        .into_iter()
        .filter(|p| p.kind().name() == "delay")
        .collect();
    assert!(delay_configs.len() >= 2, "stack-delay and push-hard");
    for p in delay_configs {
        let p = small(p);
        let r = p
            .kind()
            .run_seed(&p, p.seeds()[0], &[Mask::POLICY_DYNAMICS])
            .unwrap();
        let x = |k: &str| r.extras[k];
        assert_eq!(x(&stress_key("commutative", "max_l2")), 0.0, "{}", p.id());
        assert!(
            x(&stress_key("delay", "l2")) > 0.01,
            "{}: {:?}",
            p.id(),
            r.extras
        );
        assert_eq!(x(ADDITIVE_COMMUTATOR), 0.0, "{}", p.id());
        assert_eq!(x("delay"), 2.0, "{}", p.id());
    }
}

/// The local backend keeps going when a unit fails: the other units' seed files are kept,
/// the failed one leaves its error in `failed/<seed>.txt` (what `csa status` reads), the
/// merge refuses to run without it, and the rerun computes only that unit; an unreadable
/// seed file is named with its remedy, and after it is deleted only it is recomputed.
#[test]
fn a_failed_unit_is_recorded_the_others_are_kept_and_the_rerun_computes_it_alone() {
    use eval::run::status::{UnitState, status};
    use eval::run::work::Work;
    let axes = vec!["dynamics.actuator_gain=0.97,0.99".parse().unwrap()];
    let s = Sweep::new(small_stack(), axes, SweepMode::Singles, 3..5, None).unwrap();
    let work = Work::Sweep(s.clone());
    let root = scratch("failed-unit");
    let cell = s.dir(&root).join("cells/dynamics.actuator_gain=0.99");
    // A directory where the seed file goes: the rename that writes it fails.
    let blocker = cell.join("seeds/4.json");
    std::fs::create_dir_all(&blocker).unwrap();
    std::fs::write(blocker.join("keep"), b"").unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let err = pool
        .install(|| run_local(&work, &root, false, &|_| {}))
        .unwrap_err();
    match &err {
        eval::EvalError::UnitsFailed { failed, .. } => {
            assert_eq!(failed.len(), 1, "{failed:?}");
            assert!(
                failed[0].starts_with("cell dynamics.actuator_gain=0.99 seed 4: "),
                "{failed:?}"
            );
        }
        other => panic!("expected UnitsFailed, got {other}"),
    }
    let units = status(&s.dir(&root)).unwrap();
    assert_eq!(units.len(), 4);
    for u in &units {
        let failed = u.dir == "cells/dynamics.actuator_gain=0.99" && u.seed == 4;
        match &u.state {
            UnitState::Failed(e) => assert!(failed && e.contains("4.json"), "{u:?}"),
            UnitState::Done => assert!(!failed, "{u:?}"),
            _ => panic!("{u:?}"),
        }
    }
    let missing = work.merge(&root).unwrap_err().to_string();
    assert!(
        missing.contains("cell dynamics.actuator_gain=0.99 seed 4"),
        "{missing}"
    );
    assert!(!s.dir(&root).join("sweep.json").exists());

    assert_eq!(
        std::fs::read_dir(cell.join("seeds")).unwrap().count(),
        2,
        "the failed write leaves no temporary file"
    );
    std::fs::remove_dir_all(&blocker).unwrap();
    let report = pool
        .install(|| run_local(&work, &root, false, &|_| {}))
        .unwrap();
    assert_eq!((report.computed, report.resumed), (1, 3));
    assert!(
        !cell.join("failed/4.txt").exists(),
        "the failure record is cleared"
    );
    assert!(
        status(&s.dir(&root))
            .unwrap()
            .iter()
            .all(|u| u.state == UnitState::Done)
    );

    // A seed file that no longer parses is named with the way to recompute just it.
    let seed_file = cell.join("seeds/4.json");
    let good = std::fs::read(&seed_file).unwrap();
    std::fs::write(&seed_file, &good[..good.len() / 2]).unwrap();
    let err = pool
        .install(|| run_local(&work, &root, false, &|_| {}))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&seed_file.display().to_string()) && err.contains("delete it and rerun"),
        "{err}"
    );
    std::fs::remove_file(&seed_file).unwrap();
    recompute_from_here();
    let report = pool
        .install(|| run_local(&work, &root, false, &|_| {}))
        .unwrap();
    assert_eq!((report.computed, report.resumed), (1, 3));
    assert_eq!(std::fs::read(&seed_file).unwrap(), good);
    std::fs::remove_dir_all(&root).unwrap();
}

/// The recipe the Slurm backend hands its array tasks rebuilds the same sweep the command
/// line built, through the `--set` text of each axis.
#[test]
fn a_work_spec_rebuilds_the_sweep_it_describes() {
    use eval::run::work::WorkSpec;
    let path = configs_dir().join("stack-residual.toml");
    let protocol = Protocol::load(&path).unwrap();
    let axes: Vec<Axis> = vec![
        "policy.rotation_z_deg=0,22.5,90".parse().unwrap(),
        "dynamics.actuator_gain=0.1,0.97".parse().unwrap(),
    ];
    let direct = Sweep::new(protocol, axes.clone(), SweepMode::Arms, 102..104, None).unwrap();
    let spec = WorkSpec::Sweep {
        config: path,
        set: axes.iter().map(ToString::to_string).collect(),
        singles: false,
        seeds: [102, 104],
        name: None,
    };
    let Work::Sweep(rebuilt) = spec.build().unwrap() else {
        panic!("a sweep spec builds a sweep")
    };
    assert_eq!(rebuilt.name, direct.name);
    assert_eq!(rebuilt.axes, axes);
    let sets = |s: &Sweep| s.cells.iter().map(|c| c.dir_name()).collect::<Vec<_>>();
    assert_eq!(sets(&rebuilt), sets(&direct));
    assert_eq!(sets(&direct).len(), 6);
    assert_eq!(rebuilt.seeds(), vec![102, 103]);
}
