//! Factor masks `m ∈ {0,1}^3` and the factor-family holdout.
//!
//! The holdout is a property of the method, not of a config: obs∘dyn, policy∘dyn and the
//! triple are never fitted or tuned on. [`TrainMask`] is the only way into the fitting
//! entry points of [`crate::identify`], and it cannot be built from a held-out mask.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{CsaError, Result};

/// One of the three shift factors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Factor {
    /// Perception `E`: pixel translation and appearance.
    Obs,
    /// Action interface `g`: remap of the commanded arm action.
    Policy,
    /// Dynamics `f`: physics multipliers and action delay.
    Dynamics,
}

impl Factor {
    /// All factors in the canonical order obs, policy, dynamics.
    pub const ALL: [Factor; 3] = [Factor::Obs, Factor::Policy, Factor::Dynamics];

    /// Short name used in mask names: `obs`, `pol`, `dyn`.
    pub fn short_name(self) -> &'static str {
        match self {
            Factor::Obs => "obs",
            Factor::Policy => "pol",
            Factor::Dynamics => "dyn",
        }
    }

    /// Position of this factor in a mask or coordinate vector.
    pub fn index(self) -> usize {
        match self {
            Factor::Obs => 0,
            Factor::Policy => 1,
            Factor::Dynamics => 2,
        }
    }

    /// The single-factor mask of this factor.
    pub fn mask(self) -> Mask {
        let mut bits = [false; 3];
        bits[self.index()] = true;
        Mask::from_bits(bits)
    }
}

impl fmt::Display for Factor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.short_name())
    }
}

/// Which factors are active: `(obs, policy, dynamics)`.
///
/// Serialized as its name (`"obs+dyn"`), the form used in results files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Mask {
    pub obs: bool,
    pub policy: bool,
    pub dynamics: bool,
}

impl Mask {
    /// No factor active: the source deployment.
    pub const SOURCE: Mask = Mask::from_bits([false, false, false]);
    pub const OBS: Mask = Mask::from_bits([true, false, false]);
    pub const POLICY: Mask = Mask::from_bits([false, true, false]);
    pub const DYNAMICS: Mask = Mask::from_bits([false, false, true]);
    pub const OBS_POLICY: Mask = Mask::from_bits([true, true, false]);
    pub const OBS_DYNAMICS: Mask = Mask::from_bits([true, false, true]);
    pub const POLICY_DYNAMICS: Mask = Mask::from_bits([false, true, true]);
    pub const ALL: Mask = Mask::from_bits([true, true, true]);

    /// The eight masks in binary order (source first, triple last).
    pub const EVERY: [Mask; 8] = [
        Mask::SOURCE,
        Mask::OBS,
        Mask::POLICY,
        Mask::OBS_POLICY,
        Mask::DYNAMICS,
        Mask::OBS_DYNAMICS,
        Mask::POLICY_DYNAMICS,
        Mask::ALL,
    ];

    /// Builds a mask from `(obs, policy, dynamics)` bits.
    pub const fn from_bits(bits: [bool; 3]) -> Mask {
        Mask {
            obs: bits[0],
            policy: bits[1],
            dynamics: bits[2],
        }
    }

    /// The `(obs, policy, dynamics)` bits.
    pub fn bits(self) -> [bool; 3] {
        [self.obs, self.policy, self.dynamics]
    }

    /// The mask as generator coordinates `θ = m` (1.0 for active factors).
    pub fn coords(self) -> [f64; 3] {
        self.bits().map(|b| if b { 1.0 } else { 0.0 })
    }

    /// Whether `factor` is active.
    pub fn contains(self, factor: Factor) -> bool {
        self.bits()[factor.index()]
    }

    /// The active factors in canonical order.
    pub fn factors(self) -> impl Iterator<Item = Factor> {
        Factor::ALL.into_iter().filter(move |f| self.contains(*f))
    }

    /// Number of active factors.
    pub fn count(self) -> usize {
        self.bits().iter().filter(|b| **b).count()
    }

    /// Whether this is a held-out mix of the factor-family holdout.
    pub fn is_held_out(self) -> bool {
        Holdout::HELD_OUT.contains(&self)
    }

    /// The name used in configs and results: `source`, `obs`, `pol+dyn`, `obs+pol+dyn`.
    pub fn name(self) -> String {
        if self.count() == 0 {
            return "source".to_owned();
        }
        self.factors()
            .map(Factor::short_name)
            .collect::<Vec<_>>()
            .join("+")
    }
}

impl fmt::Display for Mask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

impl FromStr for Mask {
    type Err = CsaError;

    /// Accepts `source` (or `none`) and `+`-joined factor names in any order; `policy` and
    /// `dynamics` are accepted for `pol` and `dyn`.
    fn from_str(s: &str) -> Result<Mask> {
        let unknown = || CsaError::UnknownMask { name: s.to_owned() };
        let trimmed = s.trim();
        if trimmed == "source" || trimmed == "none" {
            return Ok(Mask::SOURCE);
        }
        let mut bits = [false; 3];
        for part in trimmed.split('+') {
            let factor = match part.trim() {
                "obs" | "observation" => Factor::Obs,
                "pol" | "policy" => Factor::Policy,
                "dyn" | "dynamics" => Factor::Dynamics,
                _ => return Err(unknown()),
            };
            if bits[factor.index()] {
                return Err(unknown());
            }
            bits[factor.index()] = true;
        }
        Ok(Mask::from_bits(bits))
    }
}

impl Serialize for Mask {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.name())
    }
}

impl<'de> Deserialize<'de> for Mask {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Mask, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// The factor-family holdout of the paper.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holdout {
    /// Masks whose probes may be used to fit and tune operators.
    pub train: Vec<Mask>,
    /// Mixes that are only ever evaluated.
    pub held_out: Vec<Mask>,
}

impl Holdout {
    /// The held-out mixes: obs∘dyn, policy∘dyn and the triple. Fixed, not configurable.
    pub const HELD_OUT: [Mask; 3] = [Mask::OBS_DYNAMICS, Mask::POLICY_DYNAMICS, Mask::ALL];

    /// Singles for training, plus obs∘policy as a consistency mix when `with_obs_policy`.
    pub fn factor_family(with_obs_policy: bool) -> Holdout {
        let mut train = vec![Mask::OBS, Mask::POLICY, Mask::DYNAMICS];
        if with_obs_policy {
            train.push(Mask::OBS_POLICY);
        }
        Holdout {
            train,
            held_out: Self::HELD_OUT.to_vec(),
        }
    }
}

/// A mask that is allowed to feed a fit: any mask except the held-out mixes.
///
/// The fitting entry points take this type, so fitting on a held-out mix does not compile
/// without going through [`TrainMask::new`], which refuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TrainMask(Mask);

impl TrainMask {
    /// Accepts `mask` unless it is held out.
    pub fn new(mask: Mask) -> Result<TrainMask> {
        if mask.is_held_out() {
            return Err(CsaError::HeldOutMask { mask: mask.name() });
        }
        Ok(TrainMask(mask))
    }

    /// The single-factor training mask of `factor` (always allowed).
    pub fn single(factor: Factor) -> TrainMask {
        TrainMask(factor.mask())
    }

    /// The underlying mask.
    pub fn mask(self) -> Mask {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_for_every_mask() {
        for mask in Mask::EVERY {
            let parsed: Mask = mask.name().parse().unwrap();
            assert_eq!(parsed, mask);
        }
        assert_eq!(Mask::OBS_DYNAMICS.name(), "obs+dyn");
        assert_eq!(Mask::ALL.name(), "obs+pol+dyn");
        assert_eq!("dyn+obs".parse::<Mask>().unwrap(), Mask::OBS_DYNAMICS);
    }

    #[test]
    fn unknown_or_repeated_mask_names_are_errors() {
        for bad in ["obs+cam", "obs+obs", "", "pol+"] {
            match bad.parse::<Mask>() {
                Err(CsaError::UnknownMask { name }) => assert_eq!(name, bad),
                other => panic!("{bad:?}: expected UnknownMask, got {other:?}"),
            }
        }
    }

    #[test]
    fn holdout_train_and_held_out_are_disjoint() {
        let holdout = Holdout::factor_family(true);
        for mask in &holdout.train {
            assert!(!holdout.held_out.contains(mask));
            assert!(TrainMask::new(*mask).is_ok());
        }
        assert_eq!(holdout.train.len(), 4);
        assert_eq!(Holdout::factor_family(false).train.len(), 3);
    }

    #[test]
    fn train_mask_refuses_every_held_out_mix() {
        for mask in Holdout::HELD_OUT {
            match TrainMask::new(mask) {
                Err(CsaError::HeldOutMask { mask: name }) => assert_eq!(name, mask.name()),
                other => panic!("{mask}: expected HeldOutMask, got {other:?}"),
            }
        }
    }

    #[test]
    fn mask_serializes_as_its_name() {
        let json = toml::to_string(&std::collections::BTreeMap::from([(
            "m",
            Mask::POLICY_DYNAMICS,
        )]))
        .unwrap();
        assert_eq!(json.trim(), "m = \"pol+dyn\"");
    }
}
