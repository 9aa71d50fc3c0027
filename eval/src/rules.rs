//! The decision rules of DESIGN §3 and §7, and their thresholds, named once. Summaries,
//! tables, docs and the `csa calibrate` header read them from here.

use csa_core::{ArmKind, Factor};

/// Calibration rule (DESIGN §3): each single must hurt the zero-shot controller to at most
/// this success rate...
pub const CALIBRATION_MAX_ZERO_SHOT: f64 = 0.30;
/// ...and its own single-factor inverse must restore it to at least this one.
pub const CALIBRATION_MIN_OWN_INVERSE: f64 = 0.90;

/// Go/No-Go (DESIGN §7): compose within this many success-rate units of the oracle...
pub const MAX_GAP_TO_ORACLE: f64 = 0.05;
/// ...and at least this many above the best non-compositional arm.
pub const MIN_GAIN_OVER_NON_COMPOSITIONAL: f64 = 0.08;

/// Arms that see the same singles but do not compose: the baselines composition must beat
/// (those a kind runs; `policy_only` is the delay protocols', the two BC adaptations the
/// `bc_adapt` kind's). `bc_target_finetune` is not among them: it uses held-out labels.
pub const NON_COMPOSITIONAL: [ArmKind; 6] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::PolicyOnly,
    ArmKind::BcPooledSingles,
    ArmKind::BcHeadAverage,
];

/// Arms that deploy the same correction whatever the mix: the baselines a gate must beat.
pub const FIXED: [ArmKind; 4] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::FullUpdate,
];

/// The commutator stress (DESIGN §7), stated before any delay protocol ran: a declared-
/// commutative pair is order-insensitive when the open-loop command streams of its two
/// orders differ by at most this mean L2 per step, 1% of `pd_ee_delta_pose`'s action bound.
pub const MAX_COMMUTATIVE_DISTANCE: f64 = 0.01;

/// The extras key of the commutative pair's open-loop distance
/// (`eval::protocol::pipeline::stress_key("commutative", "l2")`).
pub const COMMUTATIVE_DISTANCE_KEY: &str = "stress_commutative_l2";

/// The seed's first evaluation episodes the commutator stress replays in open loop, unless a
/// kind sets its own count (the delay kind's `delay.stress_episodes`). One: the stress is a
/// property of the fitted operators along a source episode, and one recorded episode of the
/// source solver is 60 to 150 control steps.
pub const COMMUTATOR_STRESS_EPISODES: usize = 1;

/// Tolerance on the thresholds, for means of episode counts that land on them exactly.
const EPS: f64 = 1e-12;

/// The calibration rule's wording, for table headers.
pub fn calibration_rule_text() -> String {
    format!(
        "zero shot ≤ {CALIBRATION_MAX_ZERO_SHOT:.2}, own inverse ≥ {CALIBRATION_MIN_OWN_INVERSE:.2}"
    )
}

/// Whether a single's zero shot is hurt enough.
pub fn single_hurts(zero_shot: f64) -> bool {
    zero_shot <= CALIBRATION_MAX_ZERO_SHOT + EPS
}

/// Whether a single's own inverse restores enough.
pub fn single_restored(own_inverse: f64) -> bool {
    own_inverse >= CALIBRATION_MIN_OWN_INVERSE - EPS
}

/// What one single scored on its own deployment: the calibration rule reads only these.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SingleScores {
    pub zero_shot: f64,
    pub own_inverse: f64,
}

impl SingleScores {
    pub fn meets_rule(&self) -> bool {
        single_hurts(self.zero_shot) && single_restored(self.own_inverse)
    }
}

/// The single-factor table of one seed, or of means over seeds, in factor order.
pub type SinglesTable = Vec<(Factor, SingleScores)>;

/// What a compared arm is measured against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Baseline {
    /// `oracle_mixed`, fitted on the held-out mix itself.
    Oracle,
    /// The best of these arms (the highest mean among those present).
    BestOf(&'static [ArmKind]),
    /// One named arm.
    Arm(ArmKind),
}

/// One conjunct of a decision on arms: `arm − against ≥ min_difference`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    pub arm: ArmKind,
    pub against: Baseline,
    pub min_difference: f64,
}

impl Comparison {
    /// The baseline arm against which `arm` is measured, given each arm's mean success:
    /// the oracle, the named arm, or the best of a set (the first of the highest). `None`
    /// when it is absent.
    pub fn baseline_arm(&self, mean_of: &dyn Fn(ArmKind) -> Option<f64>) -> Option<ArmKind> {
        match self.against {
            Baseline::Oracle => mean_of(ArmKind::OracleMixed).map(|_| ArmKind::OracleMixed),
            Baseline::Arm(a) => mean_of(a).map(|_| a),
            Baseline::BestOf(set) => set
                .iter()
                .filter_map(|&a| mean_of(a).map(|m| (a, m)))
                .fold(None::<(ArmKind, f64)>, |best, (a, m)| match best {
                    Some((_, b)) if b >= m => best,
                    _ => Some((a, m)),
                })
                .map(|(a, _)| a),
        }
    }

    /// Whether a difference (a mean, or an interval's lower end) clears the threshold.
    pub fn clears(&self, difference: f64) -> bool {
        difference >= self.min_difference - EPS
    }
}

/// Compose against the oracle and the best non-compositional arm (DESIGN §7).
const COMPOSE_COMPARISONS: [Comparison; 2] = [
    Comparison {
        arm: ArmKind::Compose,
        against: Baseline::Oracle,
        min_difference: -MAX_GAP_TO_ORACLE,
    },
    Comparison {
        arm: ArmKind::Compose,
        against: Baseline::BestOf(&NON_COMPOSITIONAL),
        min_difference: MIN_GAIN_OVER_NON_COMPOSITIONAL,
    },
];

/// Ordered composition against the oracle, the best non-compositional arm and the Abelian
/// composition (ordered necessity).
const ORDERED_COMPARISONS: [Comparison; 3] = [
    Comparison {
        arm: ArmKind::OrderedCompose,
        against: Baseline::Oracle,
        min_difference: -MAX_GAP_TO_ORACLE,
    },
    Comparison {
        arm: ArmKind::OrderedCompose,
        against: Baseline::BestOf(&NON_COMPOSITIONAL),
        min_difference: MIN_GAIN_OVER_NON_COMPOSITIONAL,
    },
    Comparison {
        arm: ArmKind::OrderedCompose,
        against: Baseline::Arm(ArmKind::Compose),
        min_difference: MIN_GAIN_OVER_NON_COMPOSITIONAL,
    },
];

/// A decision rule: comparisons of arms, each `arm − baseline ≥ threshold`, and, for every
/// kind, the commutator stress's conjunct: the declared-commutative pair's open-loop
/// distance ([`COMMUTATIVE_DISTANCE_KEY`]) at most [`MAX_COMMUTATIVE_DISTANCE`]. Seed files
/// written before the evaluation revision (2026-12-23) carry no stress for the non-delay
/// kinds; on those the conjunct is not applied (every kind measures it since).
///
/// Two decisions read the same comparisons: the paper's on means ([`DecisionRule::go`]) and
/// the interval one on paired intervals (`Summary::decisions`, `interval`).
pub trait DecisionRule: Sync {
    /// The comparisons, in the order documents show them.
    fn comparisons(&self) -> Vec<Comparison>;

    /// The arm the rule judges and the baselines it must beat (the phase diagram's
    /// quantities: it compares that arm with the best of them and with the oracle).
    fn method(&self) -> (ArmKind, &'static [ArmKind]);

    /// The paper's decision, on means (per seed, or over seeds): every comparison clears its
    /// threshold and the commutative pair commutes. An absent arm fails its comparison.
    fn go(
        &self,
        mean_of: &dyn Fn(ArmKind) -> Option<f64>,
        extra_of: &dyn Fn(&str) -> Option<f64>,
    ) -> bool {
        let arms = self.comparisons().iter().all(|c| {
            let (Some(arm), Some(base)) =
                (mean_of(c.arm), c.baseline_arm(mean_of).and_then(mean_of))
            else {
                return false;
            };
            c.clears(arm - base)
        });
        arms && commutes(extra_of(COMMUTATIVE_DISTANCE_KEY))
    }
}

/// A decision as the documents write it.
pub fn go_label(go: bool) -> &'static str {
    if go { "GO" } else { "NO-GO" }
}

/// The commutator conjunct on a measured distance (or the upper end of its interval);
/// unmeasured (records before the evaluation revision) is not held against a rule.
pub fn commutes(distance: Option<f64>) -> bool {
    distance.is_none_or(|d| d <= MAX_COMMUTATIVE_DISTANCE)
}

/// DESIGN §7: compose within [`MAX_GAP_TO_ORACLE`] of the oracle and at least
/// [`MIN_GAIN_OVER_NON_COMPOSITIONAL`] above the best non-compositional arm.
#[derive(Debug, Clone, Copy)]
pub struct ComposeVsOracle;

impl DecisionRule for ComposeVsOracle {
    fn comparisons(&self) -> Vec<Comparison> {
        COMPOSE_COMPARISONS.to_vec()
    }

    fn method(&self) -> (ArmKind, &'static [ArmKind]) {
        (ArmKind::Compose, &NON_COMPOSITIONAL)
    }
}

/// IGA as a method (paper §VII, DESIGN §7's thresholds): the gated arm within
/// [`MAX_GAP_TO_ORACLE`] of the oracle and at least [`MIN_GAIN_OVER_NON_COMPOSITIONAL`] above
/// the best [`FIXED`] arm.
#[derive(Debug, Clone, Copy)]
pub struct GateVsOracle {
    pub arm: ArmKind,
}

impl DecisionRule for GateVsOracle {
    fn comparisons(&self) -> Vec<Comparison> {
        vec![
            Comparison {
                arm: self.arm,
                against: Baseline::Oracle,
                min_difference: -MAX_GAP_TO_ORACLE,
            },
            Comparison {
                arm: self.arm,
                against: Baseline::BestOf(&FIXED),
                min_difference: MIN_GAIN_OVER_NON_COMPOSITIONAL,
            },
        ]
    }

    fn method(&self) -> (ArmKind, &'static [ArmKind]) {
        (self.arm, &FIXED)
    }
}

/// The delay protocols (DESIGN §7): `ordered_compose` within [`MAX_GAP_TO_ORACLE`] of the
/// oracle and at least [`MIN_GAIN_OVER_NON_COMPOSITIONAL`] above the best of
/// [`NON_COMPOSITIONAL`]; ordered necessity, at least that much above the Abelian
/// `compose`; and the declared-commutative pair order-insensitive in open loop (at most
/// [`MAX_COMMUTATIVE_DISTANCE`]), as for every rule.
#[derive(Debug, Clone, Copy)]
pub struct OrderedNecessity;

impl DecisionRule for OrderedNecessity {
    fn comparisons(&self) -> Vec<Comparison> {
        ORDERED_COMPARISONS.to_vec()
    }

    fn method(&self) -> (ArmKind, &'static [ArmKind]) {
        (ArmKind::OrderedCompose, &NON_COMPOSITIONAL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_calibration_rule_holds_on_its_thresholds_and_fails_past_them() {
        assert!(
            SingleScores {
                zero_shot: 0.30,
                own_inverse: 0.90
            }
            .meets_rule()
        );
        assert!(
            !SingleScores {
                zero_shot: 0.31,
                own_inverse: 1.0
            }
            .meets_rule()
        );
        assert!(
            !SingleScores {
                zero_shot: 0.0,
                own_inverse: 0.89
            }
            .meets_rule()
        );
    }

    #[test]
    fn go_needs_both_the_oracle_gap_and_the_baseline_gain() {
        let means = |compose: f64, oracle: f64, zero: f64| {
            move |arm: ArmKind| match arm {
                ArmKind::Compose => Some(compose),
                ArmKind::OracleMixed => Some(oracle),
                ArmKind::ZeroShot => Some(zero),
                _ => None,
            }
        };
        let rule = ComposeVsOracle;
        assert!(rule.go(&means(1.0, 1.0, 0.33), &|_| None));
        assert!(
            !rule.go(&means(0.9, 1.0, 0.33), &|_| None),
            "10 pp below oracle"
        );
        assert!(
            !rule.go(&means(1.0, 1.0, 0.95), &|_| None),
            "only 5 pp over the baseline"
        );
        assert!(
            rule.go(&means(0.96, 1.0, 0.88), &|_| None),
            "4 pp below oracle and 8 pp above the baseline"
        );
        assert!(!rule.go(&|_| None, &|_| None), "no arms, no decision");
        let stress = |d: f64| move |key: &str| (key == COMMUTATIVE_DISTANCE_KEY).then_some(d);
        assert!(rule.go(&means(1.0, 1.0, 0.33), &stress(0.01)));
        assert!(
            !rule.go(&means(1.0, 1.0, 0.33), &stress(0.011)),
            "the commutative pair is order-sensitive: the conjunct holds for every kind"
        );
    }

    #[test]
    fn the_gate_rule_compares_the_gated_arm_with_the_oracle_and_the_fixed_arms() {
        let means = |iga: f64, oracle: f64, full: f64| {
            move |arm: ArmKind| match arm {
                ArmKind::Iga => Some(iga),
                ArmKind::OracleMixed => Some(oracle),
                ArmKind::FullUpdate => Some(full),
                ArmKind::Compose => Some(1.0),
                _ => None,
            }
        };
        let rule = GateVsOracle { arm: ArmKind::Iga };
        assert!(rule.go(&means(0.96, 1.0, 0.5), &|_| None));
        assert!(
            !rule.go(&means(0.9, 1.0, 0.5), &|_| None),
            "10 pp below oracle"
        );
        assert!(
            !rule.go(&means(1.0, 1.0, 0.95), &|_| None),
            "5 pp over the full update"
        );
        assert!(!rule.go(&|_| None, &|_| None));
    }

    #[test]
    fn ordered_necessity_needs_the_oracle_the_baselines_the_abelian_gap_and_commuting_controls() {
        let means = |ordered: f64, abelian: f64, policy_only: f64| {
            move |arm: ArmKind| match arm {
                ArmKind::OrderedCompose => Some(ordered),
                ArmKind::OracleMixed => Some(0.9),
                ArmKind::Compose => Some(abelian),
                ArmKind::PolicyOnly => Some(policy_only),
                _ => None,
            }
        };
        let commuting = |key: &str| (key == COMMUTATIVE_DISTANCE_KEY).then_some(0.0);
        let rule = OrderedNecessity;
        assert!(rule.go(&means(0.9, 0.5, 0.6), &commuting));
        assert!(
            !rule.go(&means(0.8, 0.5, 0.6), &commuting),
            "10 pp below oracle"
        );
        assert!(
            !rule.go(&means(0.9, 0.85, 0.6), &commuting),
            "5 pp over Abelian"
        );
        assert!(
            !rule.go(&means(0.9, 0.5, 0.85), &commuting),
            "5 pp over policy only"
        );
        assert!(
            !rule.go(&means(0.9, 0.5, 0.6), &|_| Some(0.02)),
            "the commutative pair is order-sensitive"
        );
        assert!(
            rule.go(&means(0.9, 0.5, 0.6), &|_| None),
            "a record without the stress (before the evaluation revision) is decided on its arms"
        );
    }
}
