//! The protocol module's own tests: configs, kinds and the seed file.

use super::registry::{KINDS, load_all};
use super::*;

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(name)
}

/// Evaluation seeds never meet calibration seeds (DESIGN §3, §7), and a config without
/// calibration seeds is refused, each by the field's name.
#[test]
fn evaluation_seeds_overlapping_calibration_seeds_or_no_calibration_seeds_are_refused() {
    let path = shipped("stack-residual.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let protocol = Protocol::from_toml(&text, &path).unwrap();
    assert_eq!(protocol.common.calibration_seeds, 0..6);
    assert!(protocol.common.first_seed >= 6);
    for (from, to, field) in [
        ("first_seed = 100", "first_seed = 5", "first_seed"),
        (
            "calibration_seeds = 6",
            "calibration_seeds = \"95..101\"",
            "first_seed",
        ),
        (
            "calibration_seeds = 6",
            "calibration_seeds = 0",
            "calibration_seeds",
        ),
        (
            "calibration_seeds = 6",
            "calibration_seeds = \"6..6\"",
            "calibration_seeds",
        ),
        ("calibration_seeds = 6\n", "", "calibration_seeds"),
        // The phase diagrams score held-out mixes: not on calibration seeds either.
        (
            "seeds = \"100..106\"",
            "seeds = \"2..8\"",
            "sweeps[4].seeds",
        ),
    ] {
        let bad = text.replace(from, to);
        assert_ne!(bad, text, "{from}");
        let err = crate::error_chain(&Protocol::from_toml(&bad, &path).unwrap_err());
        assert!(err.contains(field), "{from} -> {to}: {err}");
    }
    // A range reads as itself, and a seed override keeps the calibration seeds.
    let ranged = text.replace("calibration_seeds = 6", "calibration_seeds = \"10..16\"");
    let ranged = Protocol::from_toml(&ranged, &path).unwrap();
    assert_eq!(ranged.common.calibration_seeds, 10..16);
    assert_eq!(
        protocol.clone().with_seeds(3).common.calibration_seeds,
        0..6
    );
    assert_eq!(protocol.clone().quick().common.calibration_seeds, 0..6);
    // From the command line too: held-out arms on calibration seeds are refused, a
    // singles sweep (calibration's own kind of measurement) is not.
    let axes = || vec!["dynamics.actuator_gain=0.98".parse().unwrap()];
    let sweep = |mode, seeds| crate::sweep::Sweep::new(protocol.clone(), axes(), mode, seeds, None);
    let err = crate::error_chain(&sweep(crate::sweep::SweepMode::Arms, 5..7).unwrap_err());
    assert!(
        err.contains("--seeds") && err.contains("calibration seeds 0..6"),
        "{err}"
    );
    assert!(sweep(crate::sweep::SweepMode::Arms, 6..8).is_ok());
    assert!(sweep(crate::sweep::SweepMode::Singles, 0..2).is_ok());
}

/// A pixel shift as wide as the sensor image is refused by name in every kind: the state
/// kinds project the objects' centres into that image as the vision kinds render it (before,
/// a state protocol took `dx = 5000` and reported GO); a sweep cell is held to it too.
#[test]
fn a_pixel_shift_as_wide_as_the_image_is_refused_in_every_kind() {
    for name in [
        "stack-residual.toml",
        "stack-delay.toml",
        "bc-thin.toml",
        "stack-vision.toml",
    ] {
        let path = shipped(name);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("dx = 6.0"), "{name}");
        let bad = text.replace("dx = 6.0", "dx = 5000.0");
        let err = crate::error_chain(&Protocol::from_toml(&bad, &path).unwrap_err());
        assert!(
            err.contains(name) && err.contains("shift.observation.pixel.dx") && err.contains("128"),
            "{name}: {err}"
        );
    }
    let path = shipped("stack-residual.toml");
    let protocol = Protocol::load(&path).unwrap();
    let axes = vec!["observation.pixel.dx=6,128".parse().unwrap()];
    let err = crate::error_chain(
        &crate::sweep::Sweep::new(protocol, axes, crate::sweep::SweepMode::Singles, 0..1, None)
            .unwrap_err(),
    );
    assert!(err.contains("observation.pixel.dx"), "{err}");
}

/// A pixel shift narrower than the image that still moves an object's projected centre out
/// of it is refused by name too, naming the object and the episode: StackCube's cubeA starts
/// at x = 84 px in its first episode (measured with `csa list --configs` on a copy of
/// stack-residual at dx = 60), so 60 px puts it at 144 in a 128-px image, in every kind.
#[test]
fn a_pixel_shift_that_moves_an_object_off_the_image_is_refused_naming_the_object() {
    for name in ["stack-residual.toml", "bc-thin.toml", "stack-vision.toml"] {
        let path = shipped(name);
        let text = std::fs::read_to_string(&path).unwrap();
        let bad = text.replace("dx = 6.0", "dx = 60.0");
        let err = crate::error_chain(&Protocol::from_toml(&bad, &path).unwrap_err());
        assert!(
            err.contains("shift.observation.pixel.dx")
                && err.contains("projected centre")
                && err.contains("episode"),
            "{name}: {err}"
        );
        assert!(
            Protocol::from_toml(&text.replace("dx = 6.0", "dx = 20.0"), &path).is_ok(),
            "{name}: 20 px keeps every cube in the image"
        );
    }
}

/// A camera shift that puts the camera inside the table, or points it away so that an
/// object leaves the sensor image, is refused by name, in a state kind and in a kind that
/// renders.
#[test]
fn a_camera_inside_the_table_or_turned_away_is_refused_by_name() {
    let path = shipped("stack-camera.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(Protocol::from_toml(&text, &path).is_ok());
    let vision = shipped("stack-vision.toml");
    let rendered = std::fs::read_to_string(&vision).unwrap().replace(
        "[shift.observation.pixel]",
        "[shift.observation.extrinsic]\nx = 0.03\npan_deg = 3.0\n\n[shift.observation.pixel]",
    );
    assert!(Protocol::from_toml(&rendered, &vision).is_ok());
    for (path, text) in [(&path, &text), (&vision, &rendered)] {
        for (from, to, field, says) in [
            // The base camera is 0.6 m above the table top.
            (
                "x = 0.03\n",
                "x = 0.03\nz = -0.7\n",
                "shift.observation.extrinsic.z",
                "table",
            ),
            (
                "pan_deg = 3.0",
                "pan_deg = 45.0",
                "shift.observation.extrinsic",
                "sensor image",
            ),
            // The pixel shift alone leaves the image from the unmoved camera: it is named.
            (
                "dx = 6.0",
                "dx = 60.0",
                "shift.observation.pixel.dx",
                "projected centre",
            ),
        ] {
            assert!(text.contains(from), "{from}");
            let bad = text.replacen(from, to, 1);
            let err = crate::error_chain(&Protocol::from_toml(&bad, path).unwrap_err());
            assert!(err.contains(field) && err.contains(says), "{to}: {err}");
        }
    }
}

/// A TCP frame is undone at the TCP's rotation when each command is sent, which only the
/// drive's coordinates carry exactly: in the command coordinates the frame class is refused by
/// name (the paper's class, which never reads it, is not), the frame class without the frame
/// family among the factors too, and an unknown frame's word by the spec, which lists the
/// words it knows.
#[test]
fn a_tcp_frame_outside_the_drives_coordinates_is_refused_by_name() {
    let path = shipped("stack-frame.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(Protocol::from_toml(&text, &path).is_ok());
    let command = text.replace("dynamics_coords = \"drive\"\n", "");
    let err = crate::error_chain(&Protocol::from_toml(&command, &path).unwrap_err());
    assert!(
        err.contains("shift.policy.frame") && err.contains("dynamics_coords"),
        "{err}"
    );
    // The paper's class never reads the frame, so it may run in the command coordinates.
    let paper = command.replace("command_frame = true", "command_frame = false");
    assert!(Protocol::from_toml(&paper, &path).is_ok());
    // The frame class fits the frame family's own weight: without the family it is refused.
    let no_family = text.replace("    \"policy.frame\",\n", "");
    let err = crate::error_chain(&Protocol::from_toml(&no_family, &path).unwrap_err());
    assert!(err.contains("identify.command_frame"), "{err}");
    let unknown = text.replace("frame = \"tcp\"", "frame = \"camera\"");
    let err = crate::error_chain(&Protocol::from_toml(&unknown, &path).unwrap_err());
    assert!(err.contains("camera") && err.contains("tcp"), "{err}");
}

/// A direct lead predicts through the commands a delay keeps in flight: stack-delay's runs,
/// and one asked for without a delay is refused by name.
#[test]
fn a_direct_lead_without_a_delay_is_refused_by_name() {
    let delay = shipped("stack-delay.toml");
    let text = std::fs::read_to_string(&delay).unwrap();
    assert!(text.contains("direct_lead = true"));
    assert!(Protocol::from_toml(&text, &delay).is_ok());
    let path = shipped("stack-residual.toml");
    let text = std::fs::read_to_string(&path).unwrap().replace(
        "[residual.identify]\n",
        "[residual.identify]\ndirect_lead = true\n",
    );
    let err = crate::error_chain(&Protocol::from_toml(&text, &path).unwrap_err());
    assert!(
        err.contains("residual.identify.direct_lead") && err.contains("shift.dynamics.delay"),
        "{err}"
    );
}

/// A simulator lead steps the commands a delay keeps in flight: one asked for without a
/// delay, or beside a direct lead, is refused by name.
#[test]
fn a_simulator_lead_without_a_delay_or_beside_a_direct_lead_is_refused_by_name() {
    let path = shipped("stack-residual.toml");
    let text = std::fs::read_to_string(&path).unwrap().replace(
        "[residual.identify]\n",
        "[residual.identify]\nsimulator_lead = true\n",
    );
    let err = crate::error_chain(&Protocol::from_toml(&text, &path).unwrap_err());
    assert!(
        err.contains("residual.identify.simulator_lead") && err.contains("shift.dynamics.delay"),
        "{err}"
    );
    let delay = shipped("stack-delay.toml");
    let text = std::fs::read_to_string(&delay).unwrap().replace(
        "direct_lead = true",
        "direct_lead = true\nsimulator_lead = true",
    );
    let err = crate::error_chain(&Protocol::from_toml(&text, &delay).unwrap_err());
    assert!(
        err.contains("delay.residual.identify.simulator_lead") && err.contains("direct_lead"),
        "{err}"
    );
}

/// A horizon correction plans at least one step, within the bound of TCP commands, without a
/// delay lead and within the tracking probes' length: every other setting is refused by
/// `identify.horizons`, and stack-residual with candidate horizons loads.
#[test]
fn a_horizon_that_cannot_run_is_refused_by_name() {
    let with_horizons = |name: &str, horizons: &str| -> String {
        std::fs::read_to_string(shipped(name)).unwrap().replace(
            "identify]\n",
            &format!("identify]\nhorizons = {horizons}\n"),
        )
    };
    let path = shipped("stack-residual.toml");
    let text = with_horizons("stack-residual.toml", "[1, 3, 5]");
    assert!(Protocol::from_toml(&text, &path).is_ok());
    let refused = |name: &str, horizons: &str, reason: &str| {
        let text = with_horizons(name, horizons);
        let err = crate::error_chain(&Protocol::from_toml(&text, &shipped(name)).unwrap_err());
        assert!(
            err.contains("identify.horizons") && err.contains(reason),
            "{name} with {horizons}: {err}"
        );
    };
    refused("stack-residual.toml", "[1, 0]", "at least 1");
    refused("stack-residual.toml", "[]", "at least 1");
    refused("stack-residual.toml", "[1, 17]", "keep 16");
    refused("stack-delay.toml", "[1, 3]", "delay lead");
    refused("peg-joint8.toml", "[1, 3]", "absolute target");
}

/// Every committed summary is recomputed, to the byte, from its seed files alone; and a
/// run whose seeds keep their episodes reports the episode-level intervals, the paired
/// differences and both decisions.
#[test]
fn committed_summaries_are_recomputed_from_their_seed_files_alone() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../results");
    let mut checked = 0;
    for protocol in load_all(&shipped("")).unwrap() {
        let dir = ResultsDir::at(&results.join(protocol.id()).join("main"));
        let Ok(config) = std::fs::read_to_string(dir.path().join("config.toml")) else {
            continue;
        };
        if config != resolved_config(&protocol).unwrap() {
            continue; // awaiting its rerun (the revision test reports it)
        }
        let seeds: Vec<SeedResult> = protocol
            .seeds()
            .iter()
            .map(|&s| dir.require_seed(s).unwrap())
            .collect();
        let summary = summarize(&protocol, &seeds);
        let mut json = serde_json::to_vec_pretty(&summary).unwrap();
        json.push(b'\n');
        let committed = std::fs::read(dir.path().join("summary.json")).unwrap();
        assert!(
            json == committed,
            "{}: summary.json differs from its seeds'",
            protocol.id()
        );
        if seeds.iter().all(|s| !s.episodes.is_empty()) {
            assert!(summary.decisions.is_some(), "{}", protocol.id());
            assert!(!summary.paired.is_empty(), "{}", protocol.id());
            for (arm, a) in &summary.arms {
                let e = a.episodes.as_ref().unwrap();
                assert_eq!(
                    e.episodes,
                    seeds.len() * summary.held_out.len() * protocol.common.episodes_per_mix,
                    "{}: {arm}",
                    protocol.id()
                );
                assert!(e.effective_episodes <= e.episodes);
            }
        }
        checked += 1;
    }
    eprintln!("{checked} committed summaries recomputed");
    assert!(checked > 0, "no committed summary was recomputed");
}

/// Every shipped config evaluates on seeds apart from its calibration seeds.
#[test]
fn no_shipped_config_evaluates_on_its_calibration_seeds() {
    for p in load_all(&shipped("")).unwrap() {
        let c = &p.common;
        let evaluation = c.first_seed..c.first_seed + c.n_seeds as u64;
        assert!(
            evaluation.start >= c.calibration_seeds.end
                || evaluation.end <= c.calibration_seeds.start,
            "{}: {evaluation:?} meets {:?}",
            p.id(),
            c.calibration_seeds
        );
        for s in p.sweeps.iter().filter(|s| !s.singles) {
            assert!(
                s.seeds.start >= c.calibration_seeds.end
                    || s.seeds.end <= c.calibration_seeds.start,
                "{}: sweep {} on {:?}",
                p.id(),
                s.name,
                s.seeds
            );
        }
    }
}

#[test]
fn every_shipped_config_loads_names_a_registered_kind_and_every_kind_has_one() {
    let protocols = load_all(&shipped("")).unwrap();
    assert!(!protocols.is_empty());
    for kind in KINDS {
        assert!(
            protocols.iter().any(|p| p.kind().name() == kind.name()),
            "kind {} has no config in configs/",
            kind.name()
        );
    }
    let orders: Vec<u32> = protocols.iter().map(|p| p.paper.order).collect();
    assert!(orders.is_sorted(), "{orders:?}");
}

#[test]
fn a_config_without_a_paper_table_loads_and_is_listed_after_the_papers() {
    let path = shipped("push-residual.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let start = text.find("[paper]").unwrap();
    let end = text.find("[shift]").unwrap();
    let without = format!("{}{}", &text[..start], &text[end..]);
    let p = Protocol::from_toml(&without, &path).unwrap();
    assert_eq!(p.paper, PaperNumbers::not_in_paper());
    let with = Protocol::from_toml(&text, &path).unwrap();
    assert!(with.paper.order < p.paper.order);
    assert_eq!(p.paper.seeds_phrase(), "not in the paper");
    assert_eq!(with.paper.seeds_phrase(), "9 in the paper");
    assert_eq!(
        resolved_config(&p).unwrap(),
        resolved_config(&with).unwrap()
    );
}

#[test]
fn an_unknown_kind_or_field_is_an_error_naming_it() {
    let path = shipped("stack-residual.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let err = Protocol::from_toml(
        &text.replace("kind = \"residual\"", "kind = \"nope\""),
        &path,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("nope") && err.contains("residual"), "{err}");
    let err = Protocol::from_toml(&text.replace("probe_every", "probe_everyy"), &path).unwrap_err();
    let chain = format!("{err}: {}", std::error::Error::source(&err).unwrap());
    assert!(
        chain.contains("probe_everyy") && chain.contains("residual"),
        "{chain}"
    );
}

#[test]
fn a_delay_as_long_as_the_episode_or_negative_is_refused_naming_the_field() {
    let path = shipped("stack-delay.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(Protocol::from_toml(&text, &path).is_ok());
    let budget = tasks::task_entry("StackCube-v1").unwrap().solver_budget;
    for delay in [budget as i64, -1] {
        let bad = text.replace("delay = 2", &format!("delay = {delay}"));
        assert_ne!(bad, text);
        let err = Protocol::from_toml(&bad, &path).unwrap_err().to_string();
        assert!(
            err.contains("dynamics.delay") && err.contains("stack-delay.toml"),
            "{err}"
        );
    }
    // One step short of the budget is a (useless but) valid residual ShiftSpec; the
    // delay kind also needs its identification to reach it.
    let long = text.replace("delay = 2", &format!("delay = {}", budget - 1));
    let err = Protocol::from_toml(&long, &path).unwrap_err().to_string();
    assert!(err.contains("max_delay"), "{err}");
}

#[test]
fn declared_sweeps_are_read_and_a_bad_one_names_its_entry() {
    let path = shipped("stack-residual.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let protocol = Protocol::from_toml(&text, &path).unwrap();
    let gain = protocol
        .sweeps
        .iter()
        .find(|s| s.name == "dynamics.actuator_gain-singles")
        .expect("the shipped config declares the gain sweep");
    assert!(gain.singles);
    assert_eq!(gain.axes[0].field, "dynamics.actuator_gain");
    assert!(gain.axes[0].values.len() >= 5);
    assert!(!gain.seeds.is_empty());
    // Declared sweeps do not change the protocol's own results, so they are not part
    // of the recorded config.
    assert!(!resolved_config(&protocol).unwrap().contains("sweeps"));
    for (from, to, field) in [
        ("seeds = \"0..6\"", "seeds = \"6..0\"", "sweeps[0].seeds"),
        (
            "\"dynamics.actuator_gain=0.9,",
            "\"dynamics.actuator_gain=x,",
            "sweeps[0].set",
        ),
    ] {
        let bad = text.replacen(from, to, 1);
        assert_ne!(bad, text, "{from}");
        let err = Protocol::from_toml(&bad, &path).unwrap_err().to_string();
        assert!(err.contains(field), "{err}");
    }
}

#[test]
fn the_recorded_config_does_not_depend_on_where_the_checkout_lives() {
    let source = shipped("stack-residual.toml");
    let text = std::fs::read_to_string(&source).unwrap();
    let elsewhere = std::env::temp_dir()
        .join(format!("csa-elsewhere-{}", std::process::id()))
        .join("configs");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let copy = elsewhere.join("stack-residual.toml");
    std::fs::write(&copy, &text).unwrap();
    let here = resolved_config(&Protocol::load(&source).unwrap()).unwrap();
    let there = resolved_config(&Protocol::load(&copy).unwrap()).unwrap();
    std::fs::remove_dir_all(elsewhere.parent().unwrap()).unwrap();
    assert_eq!(here, there);
    assert!(here.starts_with("# resolved from stack-residual.toml"));
    assert!(
        here.lines()
            .next()
            .unwrap()
            .ends_with(&format!("method revision {METHOD_REVISION}"))
    );
    // The recorded config reads back as the same protocol.
    let body = here.split_once('\n').unwrap().1;
    let reread: toml::Table = toml::from_str(body).unwrap();
    assert_eq!(reread["kind"].as_str(), Some("residual"));
    assert!(reread.contains_key("residual") && reread.contains_key("shift"));
}

/// Committed results resume only if they were written from the same config at the same
/// method revision. A config edit without a rerun shows here; an older revision means
/// the results await their rerun (`cargo xtask reproduce --fresh`).
#[test]
fn committed_results_are_from_this_config_or_an_older_revision() {
    for protocol in load_all(&shipped("")).unwrap() {
        let committed = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../results")
            .join(protocol.id())
            .join("main/config.toml");
        let Ok(text) = std::fs::read_to_string(&committed) else {
            eprintln!("{}: no committed results", protocol.id());
            continue;
        };
        let first = text.lines().next().unwrap_or("");
        let number = |label: &str| -> Option<u32> {
            let (_, rest) = first.split_once(label)?;
            rest.split(',').next()?.trim().parse().ok()
        };
        let revision =
            number("method revision ").expect("the first line names the method revision");
        let vision = number("vision revision ").unwrap_or(1);
        assert!(revision <= METHOD_REVISION, "{}", committed.display());
        let current_vision =
            protocol.kind().sensing(&protocol).is_none() || vision == VISION_REVISION;
        if revision == METHOD_REVISION && current_vision {
            assert_eq!(
                text,
                resolved_config(&protocol).unwrap(),
                "{} was written from another config; rerun `cargo xtask reproduce \
                 --protocol {} --fresh`",
                committed.display(),
                protocol.id()
            );
        } else {
            eprintln!(
                "{}: committed results are method revision {revision} (vision {vision}), \
                 this code is {METHOD_REVISION} (vision {VISION_REVISION}); rerun `cargo \
                 xtask reproduce --fresh`",
                protocol.id()
            );
        }
    }
}

#[test]
fn an_interaction_config_without_its_class_or_family_or_on_joint_commands_is_refused_by_name() {
    let path = shipped("stack-actuator.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let refused = |edited: String, field: &str| {
        let err = Protocol::from_toml(&edited, &path).unwrap_err().to_string();
        assert!(
            err.contains(field) && err.contains("stack-actuator.toml"),
            "{field}: {err}"
        );
    };
    refused(
        text.replace("actuator_knots = 21", "actuator_knots = 0"),
        "interaction.identify.actuator_knots",
    );
    refused(
        text.replace("actuator_knots = 21", "actuator_knots = 1"),
        "interaction.identify.actuator_knots",
    );
    refused(
        text.replace("deadzone = [0.2, 0.2, 0.2]", "scale = [0.5, 0.5, 0.5]"),
        "shift.policy",
    );
    refused(
        text.replace("command_probe_noise = 0.5", "command_probe_noise = -1.0"),
        "interaction.command_probe_noise",
    );
    refused(
        text.replace("deadzone = [0.2, 0.2, 0.2]", "deadzone = [0.2, 0.2, 1.5]"),
        "deadzone[2]",
    );
    // The same family in the residual kind is accepted: it is the linear class alone there.
    let residual = text
        .replace("kind = \"interaction\"", "kind = \"residual\"")
        .replace("[interaction", "[residual");
    assert!(Protocol::from_toml(&residual, &path).is_ok());
}

/// A config's factors and held-out mixes: each bad input is refused naming the file, the
/// field and what to write instead.
#[test]
fn a_bad_factor_list_or_held_out_mix_is_refused_by_name() {
    let path = shipped("push-families.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let protocol = Protocol::from_toml(&text, &path).unwrap();
    assert_eq!(protocol.factors().factors().len(), 5);
    // Without a list every mix of two or more of the five factors is held out.
    assert_eq!(protocol.held_out().len(), 26);
    let refused = |edited: String, field: &str, reason: &str| {
        let err = Protocol::from_toml(&edited, &path).unwrap_err().to_string();
        assert!(
            err.contains(field) && err.contains(reason) && err.contains("push-families.toml"),
            "{field} / {reason}: {err}"
        );
    };
    let list = "    \"dynamics.joint_damping\",\n]";
    refused(
        text.replace(
            list,
            "    \"dynamics.joint_damping\",\n    \"policy.remap\",\n]",
        ),
        "policy.remap",
        "named twice",
    );
    refused(
        text.replace(
            list,
            "    \"dynamics.joint_damping\",\n    \"dynamics\",\n]",
        ),
        "dynamics",
        "overlap",
    );
    refused(
        text.replace(
            "\"dynamics.joint_damping\"",
            "\"observation.joint_damping\"",
        ),
        "observation.joint_damping",
        "write `dynamics.joint_damping`",
    );
    refused(
        text.replace("\"dynamics.joint_damping\"", "\"dynamics.object_mass\""),
        "dynamics.object_mass",
        "does not shift it",
    );
    refused(
        text.replace("factors = [", "held_out = [\"pixel+mass\"]\nfactors = ["),
        "held_out[0]",
        "names `mass`",
    );
    refused(
        text.replace("factors = [", "held_out = [\"gain\"]\nfactors = ["),
        "held_out[0]",
        "trained on",
    );
    refused(
        text.replace(
            "factors = [",
            "held_out = [\"pixel+gain\", \"gain+pixel\"]\nfactors = [",
        ),
        "held_out[1]",
        "listed twice",
    );
    let listed = Protocol::from_toml(
        &text.replace(
            "factors = [",
            "held_out = [\"gain+damping\", \"pixel+remap\"]\nfactors = [",
        ),
        &path,
    )
    .unwrap();
    assert_eq!(
        listed
            .held_out()
            .iter()
            .map(|m| m.name())
            .collect::<Vec<_>>(),
        ["gain+damping", "pixel+remap"]
    );
    // A kind built on the paper's three modules refuses a factor list.
    let iga = shipped("iga.toml");
    let iga_text = std::fs::read_to_string(&iga).unwrap();
    let err = Protocol::from_toml(
        &iga_text.replace(
            "calibration_seeds = 6",
            "calibration_seeds = 6\nfactors = [\"observation.pixel\", \"dynamics.actuator_gain\"]",
        ),
        &iga,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("factors") && err.contains("paper's three"),
        "{err}"
    );
}

/// The composition-cost table reads the seed files: per mix, the worst of its singles' own
/// inverses against compose on the mix, paired per seed (here seed 1's triple costs 0.5).
#[test]
fn the_composition_cost_table_pairs_each_mix_with_its_worst_single_per_seed() {
    use crate::summary::{SeedResult, SingleArm, single_key};
    use csa_core::Factor;
    let protocol = Protocol::load(&shipped("stack-actuator.toml")).unwrap();
    let root = std::env::temp_dir().join(format!("csa-cost-{}", std::process::id()));
    let dir = crate::results::ResultsDir::new(&root, protocol.id(), "main");
    for (seed, triple) in [(0u64, 1.0), (1, 0.25)] {
        let mut result = SeedResult {
            seed,
            success: Default::default(),
            diverged: Vec::new(),
            extras: Default::default(),
            episodes: Default::default(),
        };
        for (f, own) in [
            (Factor::Obs, 1.0),
            (Factor::Policy, 0.75),
            (Factor::Dynamics, 1.0),
        ] {
            result
                .extras
                .insert(single_key(f, SingleArm::OwnInverse), own);
        }
        for &mask in &protocol.held_out() {
            let rate = if mask == Mask::ALL { triple } else { 1.0 };
            result
                .success
                .entry(ArmKind::Compose)
                .or_default()
                .insert(mask, rate);
        }
        dir.write_seed(&result).unwrap();
    }
    let table = super::doc_parts::composition_cost(&root, &protocol).unwrap();
    // obs+dyn: worst single 1.00, compose 1.00; the triple: worst 0.75, compose 0.625.
    assert!(
        table.contains("| obs+dyn | 1.00 | 1.00 | +0.00 [+0.00, +0.00] |"),
        "{table}"
    );
    assert!(
        table.contains("| obs+pol+dyn | 0.75 | 0.62 | -0.12 ["),
        "{table}"
    );
    assert!(table.contains("| 3 | `obs+pol+dyn` | 0.62 ["), "{table}");
    std::fs::remove_dir_all(&root).unwrap();
}
