//! The L1 kind (DESIGN §6 `pick-l1`, `pick-p1`; paper §VI-D): PickCube with no privileged
//! state in the control loop. The cube is localized from sensor cameras (RGB-D +
//! segmentation), the green goal marker is made visible to them and localized as a sphere
//! (agent camera first, then the configured fallbacks), and a grasp is decided from the
//! gripper's geometry rather than contact; the end effector is proprioception and the FSM is
//! scripted. The simulator's state scores episodes only. Each protocol's `[l1.sensing]` table
//! names the cameras ([`crate::perception::Sensing`]); the ablations and the wrist-camera
//! variants (P1) are configs of this kind that change it.
//!
//! Per seed it is the vision kind's run ([`super::rendered::run_seed_sensing`]: the observation
//! single fitted on rendered pairs, every closed loop perceiving from renders), on the
//! residual protocols' three held-out mixes.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use csa_core::{ArmKind, Mask};
use serde::{Deserialize, Serialize};

use super::config::ResidualConfig;
use super::doc_parts::best_non_compositional;
use super::doc_parts::{arm_table, calibration_part, decision_text, interval_text};
use super::extras::{goal_key, localization_kept_key, localization_key, localized_from_key};
use super::probes::validate_probes;
use super::rendered::{
    ARMS, OBS_FIT_ERROR, SOURCE_LOCALIZATION, SOURCE_SUCCESS, run_seed_sensing, singles_sensing,
};
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::deploy::{MakeController, Scripted};
use crate::perception::{GraspSense, Sensing};
use crate::rules::{NON_COMPOSITIONAL, SinglesTable};
use crate::summary::{SeedResult, Summary};

/// The L1 kind.
#[derive(Debug, Clone, Copy)]
pub struct L1;

/// The L1 kind's settings (the config's `[l1]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct L1Config {
    /// Probes and fits, as in a residual protocol's `[residual]` table.
    pub residual: ResidualConfig,
    /// The cameras the objects and the goal are localized in, and how a grasp is decided.
    pub sensing: Sensing,
}

impl KindSettings for L1Config {
    fn residual(&self) -> &ResidualConfig {
        &self.residual
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        &mut self.residual
    }

    fn quick(&mut self) {
        self.residual.quick();
    }
}

/// The config's sensing with the goal marker shown, whether or not it is localized.
fn l1_sensing(c: &L1Config) -> Sensing {
    Sensing {
        show_goal_marker: true,
        ..c.sensing.clone()
    }
}

/// The protocol that the ladder's first row (residual CSA on the state stack) reads.
const RESIDUAL_PROTOCOL: &str = "pick-residual";
/// The ladder's vision rung with the goal privileged (the vision kind on PickCube).
const VISION_PROTOCOL: &str = "pick-vision";

impl Kind for L1 {
    const NAME: &'static str = "l1";
    type Config = L1Config;

    fn validate(&self, protocol: &Protocol, c: &L1Config) -> Result<(), EvalError> {
        validate_probes(protocol, "l1.residual")?;
        let scene = protocol.load_scene()?;
        c.sensing
            .check(&scene)
            .map_err(|reason| protocol.bad("l1.sensing", reason))?;
        if !c.sensing.goal_cameras.is_empty()
            && scene.geom_id(crate::perception::GOAL_GEOM).is_err()
        {
            return Err(protocol.bad(
                "l1.sensing.goal_cameras",
                format!(
                    "the task's scene has no goal marker geom `{}` to localize; leave the list \
                     empty for the goal from the simulator",
                    crate::perception::GOAL_GEOM
                ),
            ));
        }
        Ok(())
    }

    fn sensing(&self, _: &Protocol, c: &L1Config) -> Option<Sensing> {
        Some(l1_sensing(c))
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        c: &L1Config,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        run_seed_sensing(protocol, seed, mixes, l1_sensing(c), Arc::new(Scripted))
    }

    fn run_seed_by(
        &self,
        protocol: &Protocol,
        c: &L1Config,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        Some(run_seed_sensing(
            protocol,
            seed,
            mixes,
            l1_sensing(c),
            controller,
        ))
    }

    fn singles(
        &self,
        protocol: &Protocol,
        c: &L1Config,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        singles_sensing(protocol, seed, l1_sensing(c))
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: "CSA_PICKCUBE_L1_FROZEN.md",
            template: include_str!("../../../docs/src/CSA_PICKCUBE_L1_FROZEN.md"),
        }
    }

    fn doc_overview(
        &self,
        results_root: &Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        ladder(results_root, protocols)
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, c: &L1Config) -> String {
        section(summary, protocol, c)
    }
}

/// Mean over the held-out mixes of a per-(arm, mix) extra.
fn over_mixes(summary: &Summary, key: impl Fn(Mask) -> String) -> Option<f64> {
    let values: Vec<f64> = summary
        .held_out
        .iter()
        .filter_map(|&m| summary.extras_mean.get(&key(m)).copied())
        .collect();
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

fn cameras_text(list: &[String]) -> String {
    if list.is_empty() {
        "simulator (privileged)".into()
    } else {
        list.iter()
            .map(|c| format!("`{c}`"))
            .collect::<Vec<_>>()
            .join(" → ")
    }
}

fn grasp_text(grasp: GraspSense) -> &'static str {
    match grasp {
        GraspSense::Geometry => "geometry",
        GraspSense::Contact => "contact (privileged)",
    }
}

fn ladder(
    results_root: &Path,
    protocols: &[(&Protocol, Option<&Summary>)],
) -> Result<String, EvalError> {
    let mut out = String::from(
        "## The PickCube ladder (held-out mixes; compose against the best non-compositional arm)\n\n\
         | protocol | robot | cube from | goal from | grasp | compose (ours) | best non-comp (ours) | oracle (ours) | source cube / goal error (cm) | goal loc-fail (compose) | paper compose | paper best non-comp |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.2}"));
    let paper_best = |p: &Protocol| {
        fmt(NON_COMPOSITIONAL
            .iter()
            .filter_map(|a| p.paper.arms.get(a).copied())
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v)))))
    };
    // The rungs below L1, from their own protocols (configs beside the L1 ones): every object
    // from the simulator, then the cube from vision with the goal privileged.
    let configs = protocols
        .first()
        .and_then(|(p, _)| p.path.parent())
        .map(Path::to_path_buf)
        .unwrap_or_default();
    for (id, label, cube) in [
        (RESIDUAL_PROTOCOL, "state `E`", "simulator"),
        (
            VISION_PROTOCOL,
            "vision, goal privileged",
            "`render base camera`",
        ),
    ] {
        let path = results_root.join(id).join("main").join("summary.json");
        let (Ok(bytes), Ok(rung)) = (
            std::fs::read(&path),
            Protocol::load(&configs.join(format!("{id}.toml"))),
        ) else {
            continue;
        };
        let s: Summary = serde_json::from_slice(&bytes)
            .map_err(EvalError::encode(&path, "unreadable summary"))?;
        let compose = s.arms.get(&ArmKind::Compose);
        let source_cube = s.extras_mean.get(SOURCE_LOCALIZATION).copied();
        let _ = writeln!(
            out,
            "| {id} ({label}) | panda | {cube} | simulator | contact | {} | {} | {} | {} / — | — | {} | {} |",
            compose.map_or("—".into(), |a| format!(
                "{:.2} [{:.2}, {:.2}]",
                a.success_mean, a.ci95_bootstrap[0], a.ci95_bootstrap[1]
            )),
            fmt(best_non_compositional(&s).map(|b| b.1)),
            fmt(s.arms.get(&ArmKind::OracleMixed).map(|a| a.success_mean)),
            source_cube.map_or("—".into(), |e| format!("{e:.2}")),
            fmt(rung.paper.arms.get(&ArmKind::Compose).copied()),
            paper_best(&rung),
        );
    }
    for (p, summary) in protocols {
        // The ladder's rungs are the protocols that perceive from renders (every L1 one).
        let Some(sensing) = p.kind().sensing(p) else {
            continue;
        };
        let robot = p.common.robot.map_or("panda", tasks::RobotVariant::name);
        let paper = |arm: ArmKind| fmt(p.paper.arms.get(&arm).copied());
        let paper_best = fmt(NON_COMPOSITIONAL
            .iter()
            .filter_map(|a| p.paper.arms.get(a).copied())
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v)))));
        let Some(s) = summary else {
            let _ = writeln!(
                out,
                "| {} | {robot} | {} | {} | {} | not run | | | | | {} | {paper_best} |",
                p.id(),
                cameras_text(&sensing.object_cameras),
                cameras_text(&sensing.goal_cameras),
                grasp_text(sensing.grasp),
                paper(ArmKind::Compose),
            );
            continue;
        };
        let compose = s.arms.get(&ArmKind::Compose);
        let source_goal = s.extras_mean.get(&goal_key("error_cm", "source")).copied();
        let _ = writeln!(
            out,
            "| {} | {robot} | {} | {} | {} | {} | {} | {} | {} / {} | {} | {} | {paper_best} |",
            p.id(),
            cameras_text(&sensing.object_cameras),
            cameras_text(&sensing.goal_cameras),
            grasp_text(sensing.grasp),
            compose.map_or("—".into(), |a| format!(
                "{:.2} [{:.2}, {:.2}]",
                a.success_mean, a.ci95_bootstrap[0], a.ci95_bootstrap[1]
            )),
            fmt(best_non_compositional(s).map(|b| b.1)),
            fmt(s.arms.get(&ArmKind::OracleMixed).map(|a| a.success_mean)),
            fmt(s.extras_mean.get(SOURCE_LOCALIZATION).copied()),
            fmt(source_goal),
            fmt(over_mixes(s, |m| goal_key(
                "failure",
                &format!("{}_{m}", ArmKind::Compose)
            ))),
            paper(ArmKind::Compose),
        );
    }
    Ok(out)
}

fn section(summary: &Summary, protocol: &Protocol, c: &L1Config) -> String {
    let sensing = &c.sensing;
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    let _ = writeln!(
        out,
        "Robot `{}`; cube from {}; goal from {}; grasp from {}.\n",
        protocol
            .common
            .robot
            .map_or("panda", tasks::RobotVariant::name),
        cameras_text(&sensing.object_cameras),
        cameras_text(&sensing.goal_cameras),
        grasp_text(sensing.grasp),
    );
    out += &calibration_part(summary, protocol);
    out += &arm_table(summary, protocol);
    let objects = &sensing.object_cameras;
    let goals = &sensing.goal_cameras;
    let _ = writeln!(
        out,
        "\n### Localization per arm (means over the held-out mixes and seeds)\n\n\
         Cube and goal errors in cm; *kept*: share of estimates where the belief was kept (hidden \
         or partly hidden); *from*: share of estimates each camera gave whole; *loc-fail*: share \
         of episodes in which no goal camera localized the marker at all.\n"
    );
    let mut header = String::from("| arm | cube error | cube kept |");
    let mut rule = String::from("|---|---|---|");
    if objects.len() > 1 {
        for c in objects {
            let _ = write!(header, " cube from `{c}` |");
            rule.push_str("---|");
        }
    }
    if !goals.is_empty() {
        header.push_str(" goal error | goal kept | goal loc-fail |");
        rule.push_str("---|---|---|");
        for c in goals {
            let _ = write!(header, " goal from `{c}` |");
            rule.push_str("---|");
        }
    }
    let _ = writeln!(out, "{header}\n{rule}");
    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.2}"));
    for arm in ARMS {
        let who = |m: Mask| format!("{arm}_{m}");
        let Some(cube) = over_mixes(summary, |m| localization_key(arm, m)) else {
            continue;
        };
        let mut row = format!(
            "| {arm} | {cube:.2} | {} |",
            fmt(over_mixes(summary, |m| localization_kept_key(arm, m)))
        );
        if objects.len() > 1 {
            for c in objects {
                let _ = write!(
                    row,
                    " {} |",
                    fmt(over_mixes(summary, |m| localized_from_key(c, &who(m))))
                );
            }
        }
        if !goals.is_empty() {
            let _ = write!(
                row,
                " {} | {} | {} |",
                fmt(over_mixes(summary, |m| goal_key("error_cm", &who(m)))),
                fmt(over_mixes(summary, |m| goal_key("kept", &who(m)))),
                fmt(over_mixes(summary, |m| goal_key("failure", &who(m)))),
            );
            for c in goals {
                let _ = write!(
                    row,
                    " {} |",
                    fmt(over_mixes(summary, |m| goal_key(
                        &format!("from_{c}"),
                        &who(m)
                    )))
                );
            }
        }
        let _ = writeln!(out, "{row}");
    }
    let source = |key: &str| interval_text(summary, key).map_or("—".into(), |(_, t)| t);
    let _ = writeln!(
        out,
        "\nSource (no shift, perceiving the same way): success {}, cube error {} cm, goal error {} cm, goal loc-fail {}. Observation fit's distance from the true shift: {} px.\n",
        summary
            .extras_mean
            .get(SOURCE_SUCCESS)
            .map_or("—".into(), |v| format!("{v:.2}")),
        source(SOURCE_LOCALIZATION),
        source(&goal_key("error_cm", "source")),
        summary
            .extras_mean
            .get(&goal_key("failure", "source"))
            .map_or("—".into(), |v| format!("{v:.2}")),
        source(OBS_FIT_ERROR),
    );
    if let Some(mix) = summary.extras_per_seed.get("mix") {
        let zero = mix.iter().filter(|m| **m == 0.0).count();
        let _ = writeln!(
            out,
            "Closed-loop dynamics mix (the residual blend the fit selects): mean {:.2}, 0 on {zero} of {} seeds (paper: 0 on every seed).\n",
            mix.iter().sum::<f64>() / mix.len().max(1) as f64,
            mix.len()
        );
    }
    let best = best_non_compositional(summary);
    let _ = writeln!(
        out,
        "Decision: {} (per-seed GO rate {:.2}; best non-compositional arm {}). Diverged episodes: {}.\n\nPaper: {}.\n",
        decision_text(summary),
        summary.go_rate,
        best.map_or("—".into(), |(a, v)| format!("{a} {v:.2}")),
        summary.diverged_episodes,
        protocol.paper.notes
    );
    out
}
