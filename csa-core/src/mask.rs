//! Factors, factor masks and the holdout.
//!
//! A factor is a shift mechanism with a single-factor deployment, an operator and a
//! generator of its own. The paper has three, one per module ([`Factor::Obs`],
//! [`Factor::Policy`], [`Factor::Dynamics`]: every shift of that module together); a protocol
//! may instead name the families of a module as separate factors (the pixel translation
//! apart from the appearance, the drive's gain apart from its damping), so that two factors
//! of one module can meet in a held-out mix. [`Factor`] is that fixed universe; a protocol's
//! [`FactorSet`] is the factors it uses, and a [`Mask`] is a set of active factors.
//!
//! The holdout is a property of the method, not of a config: a mix of two or more factors
//! is never fitted or tuned on (the paper's obs∘policy pair, its consistency check, is the one
//! trainable mix). [`TrainMask`] is the only way into the fitting entry points of
//! [`crate::identify`], and it cannot be built from a held-out mask.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{CsaError, Result};

/// The three modules of the stack, `z = E(o)`, `a = g(z, u)`, `z' = f(z, a)`: where a
/// factor's shift acts and where its parameters live.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Module {
    /// Perception `E`.
    Obs,
    /// Action interface `g`.
    Policy,
    /// Dynamics `f`.
    Dynamics,
}

impl Module {
    /// The modules in the canonical order obs, policy, dynamics.
    pub const ALL: [Module; 3] = [Module::Obs, Module::Policy, Module::Dynamics];

    /// Position of this module in a coordinate vector of the paper's three factors.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The ShiftSpec table the module's shifts are written in.
    pub fn table(self) -> &'static str {
        match self {
            Module::Obs => "observation",
            Module::Policy => "policy",
            Module::Dynamics => "dynamics",
        }
    }

    /// The factor that is the whole module.
    pub fn factor(self) -> Factor {
        match self {
            Module::Obs => Factor::Obs,
            Module::Policy => Factor::Policy,
            Module::Dynamics => Factor::Dynamics,
        }
    }
}

/// One shift factor: a whole module (the paper's three) or one family of a module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Factor {
    /// Perception `E`: pixel translation and appearance.
    Obs,
    /// Action interface `g`: remap of the commanded arm action, and its actuator family.
    Policy,
    /// Dynamics `f`: physics multipliers and action delay.
    Dynamics,
    /// `observation.pixel` alone.
    Pixel,
    /// `observation.appearance` alone.
    Appearance,
    /// The policy remap `A u + b` alone (`policy.scale`, `matrix`, `rotation_z_deg`, `bias`).
    Remap,
    /// `policy.deadzone` alone.
    Deadzone,
    /// `policy.saturation` alone.
    Saturation,
    /// `dynamics.actuator_gain` alone.
    Gain,
    /// `dynamics.joint_damping` alone.
    Damping,
    /// `dynamics.object_mass` alone.
    Mass,
    /// `dynamics.object_friction` alone.
    Friction,
    /// `dynamics.delay` alone.
    Delay,
    /// `observation.extrinsic` alone: the sensor camera moved and turned (declared last so
    /// every earlier factor keeps its bit).
    Extrinsic,
    /// `policy.frame` alone: the TCP translation commands read in the TCP's own frame
    /// instead of the robot root's (a state-dependent turn; declared after the camera, for
    /// the same reason).
    Frame,
}

impl Factor {
    /// The paper's three factors, one per module, in the canonical order obs, policy,
    /// dynamics: every protocol's factors unless its config names families.
    pub const ALL: [Factor; 3] = [Factor::Obs, Factor::Policy, Factor::Dynamics];

    /// Every factor there is, in mask-name order (by module, the whole module first).
    pub const UNIVERSE: [Factor; 15] = [
        Factor::Obs,
        Factor::Pixel,
        Factor::Appearance,
        Factor::Extrinsic,
        Factor::Policy,
        Factor::Remap,
        Factor::Deadzone,
        Factor::Saturation,
        Factor::Frame,
        Factor::Dynamics,
        Factor::Gain,
        Factor::Damping,
        Factor::Mass,
        Factor::Friction,
        Factor::Delay,
    ];

    /// Short name used in mask names: `obs`, `pol`, `dyn` for the modules, the family's
    /// own word otherwise (`pixel`, `deadzone`, `gain`, ...).
    pub fn short_name(self) -> &'static str {
        match self {
            Factor::Obs => "obs",
            Factor::Policy => "pol",
            Factor::Dynamics => "dyn",
            Factor::Pixel => "pixel",
            Factor::Appearance => "appearance",
            Factor::Extrinsic => "extrinsic",
            Factor::Remap => "remap",
            Factor::Deadzone => "deadzone",
            Factor::Saturation => "saturation",
            Factor::Frame => "frame",
            Factor::Gain => "gain",
            Factor::Damping => "damping",
            Factor::Mass => "mass",
            Factor::Friction => "friction",
            Factor::Delay => "delay",
        }
    }

    /// The ShiftSpec path a factor is written at in a config's `factors` list:
    /// `observation`, `policy`, `dynamics` for the modules, `observation.pixel`,
    /// `dynamics.actuator_gain`, ... for the families.
    pub fn spec_path(self) -> &'static str {
        match self {
            Factor::Obs => "observation",
            Factor::Policy => "policy",
            Factor::Dynamics => "dynamics",
            Factor::Pixel => "observation.pixel",
            Factor::Appearance => "observation.appearance",
            Factor::Extrinsic => "observation.extrinsic",
            Factor::Remap => "policy.remap",
            Factor::Deadzone => "policy.deadzone",
            Factor::Saturation => "policy.saturation",
            Factor::Frame => "policy.frame",
            Factor::Gain => "dynamics.actuator_gain",
            Factor::Damping => "dynamics.joint_damping",
            Factor::Mass => "dynamics.object_mass",
            Factor::Friction => "dynamics.object_friction",
            Factor::Delay => "dynamics.delay",
        }
    }

    /// The factor written at `path` (its [`Factor::spec_path`]) in a config's `factors` list.
    pub fn from_spec_path(path: &str) -> Result<Factor> {
        if let Some(f) = Factor::UNIVERSE.into_iter().find(|f| f.spec_path() == path) {
            return Ok(f);
        }
        // Name the module a known family belongs to when it was written under another.
        let family = path.rsplit('.').next().unwrap_or(path);
        let reason = match Factor::UNIVERSE
            .into_iter()
            .find(|f| f.spec_path().rsplit('.').next() == Some(family) && f.is_family())
        {
            Some(f) => format!(
                "`{family}` is a family of the {} module; write `{}`",
                f.module().table(),
                f.spec_path()
            ),
            None => format!(
                "expected a module ({}) or one of its families ({})",
                Module::ALL.map(Module::table).join(", "),
                Factor::UNIVERSE
                    .iter()
                    .filter(|f| f.is_family())
                    .map(|f| f.spec_path())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        Err(CsaError::InvalidField {
            field: format!("factors: `{path}`"),
            reason,
        })
    }

    /// The module this factor's shift acts in.
    pub fn module(self) -> Module {
        match self {
            Factor::Obs | Factor::Pixel | Factor::Appearance | Factor::Extrinsic => Module::Obs,
            Factor::Policy
            | Factor::Remap
            | Factor::Deadzone
            | Factor::Saturation
            | Factor::Frame => Module::Policy,
            Factor::Dynamics
            | Factor::Gain
            | Factor::Damping
            | Factor::Mass
            | Factor::Friction
            | Factor::Delay => Module::Dynamics,
        }
    }

    /// Whether this is one family of a module rather than the whole module.
    pub fn is_family(self) -> bool {
        !Factor::ALL.contains(&self)
    }

    /// The factor's bit in a [`Mask`]: the paper's three keep bits 0, 1, 2 (so their masks'
    /// indices, and every random stream derived from them, are what they were).
    fn bit(self) -> u16 {
        1 << (self as u16)
    }

    /// Position of one of the paper's three factors in a coordinate vector: its module's.
    pub fn index(self) -> usize {
        self.module().index()
    }

    /// The single-factor mask of this factor.
    pub fn mask(self) -> Mask {
        Mask(self.bit())
    }
}

impl fmt::Display for Factor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.short_name())
    }
}

/// The factors a protocol uses, in the order its singles are fitted, scored and reported.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct FactorSet(Vec<Factor>);

impl Default for FactorSet {
    /// The paper's three factors.
    fn default() -> FactorSet {
        FactorSet(Factor::ALL.to_vec())
    }
}

impl FactorSet {
    /// The set of `factors`, refused when a factor is named twice or when a module is named
    /// beside one of its own families (the module already contains it).
    pub fn new(factors: Vec<Factor>) -> Result<FactorSet> {
        if factors.is_empty() {
            return Err(CsaError::InvalidField {
                field: "factors".into(),
                reason: "a protocol needs at least one factor".into(),
            });
        }
        for (i, a) in factors.iter().enumerate() {
            for b in &factors[..i] {
                if a == b {
                    return Err(CsaError::InvalidField {
                        field: format!("factors: `{}`", a.spec_path()),
                        reason: "the factor is named twice".into(),
                    });
                }
                if a.module() == b.module() && (!a.is_family() || !b.is_family()) {
                    return Err(CsaError::InvalidField {
                        field: format!("factors: `{}`", a.spec_path()),
                        reason: format!(
                            "`{}` and `{}` overlap: a module is one factor or is split into \
                             families, not both",
                            b.spec_path(),
                            a.spec_path()
                        ),
                    });
                }
            }
        }
        Ok(FactorSet(factors))
    }

    /// The factors in their declared order.
    pub fn factors(&self) -> &[Factor] {
        &self.0
    }

    /// Whether these are the paper's three factors.
    pub fn is_paper(&self) -> bool {
        self.0 == Factor::ALL
    }

    /// The factors of `module`, in declared order.
    pub fn of_module(&self, module: Module) -> impl Iterator<Item = Factor> + '_ {
        self.0.iter().copied().filter(move |f| f.module() == module)
    }

    /// The mask with every factor of the set active.
    pub fn all(&self) -> Mask {
        Mask(self.0.iter().fold(0, |m, f| m | f.bit()))
    }

    /// Whether every factor of `mask` is in the set.
    pub fn covers(&self, mask: Mask) -> bool {
        mask.0 & !self.all().0 == 0
    }

    /// Every mix of two or more factors of the set, by size and then in binary order of
    /// the declared factors: the held-out mixes when a protocol lists none.
    pub fn mixes(&self) -> Vec<Mask> {
        let n = self.0.len();
        let mut out: Vec<Mask> = (0u32..1 << n)
            .map(|bits| {
                Mask(
                    (0..n)
                        .filter(|i| bits >> i & 1 == 1)
                        .fold(0, |m, i| m | self.0[i].bit()),
                )
            })
            .filter(|m| m.count() >= 2)
            .collect();
        out.sort_by_key(|m| m.count());
        out
    }
}

/// Which factors are active.
///
/// Serialized as its name (`"obs+dyn"`, `"pixel+gain"`), the form used in results files.
/// Ordered as the tuple of its factors' bits, the first factor's most significant (for the
/// paper's three, `(obs, policy, dynamics)`: the order results files list mixes in).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Mask(u16);

impl Ord for Mask {
    fn cmp(&self, other: &Mask) -> std::cmp::Ordering {
        self.0.reverse_bits().cmp(&other.0.reverse_bits())
    }
}

impl PartialOrd for Mask {
    fn partial_cmp(&self, other: &Mask) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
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

    /// The eight masks of the paper's three factors in binary order (source first, triple
    /// last).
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

    /// A mask of the paper's three factors from `(obs, policy, dynamics)` bits.
    pub const fn from_bits(bits: [bool; 3]) -> Mask {
        Mask(bits[0] as u16 | (bits[1] as u16) << 1 | (bits[2] as u16) << 2)
    }

    /// The mask of `factors`.
    pub fn of(factors: &[Factor]) -> Mask {
        Mask(factors.iter().fold(0, |m, f| m | f.bit()))
    }

    /// The mask as a number, one bit per factor (the paper's three at bits 0, 1, 2): what
    /// random streams are derived from.
    pub fn index(self) -> u64 {
        u64::from(self.0)
    }

    /// Whether `factor` is active.
    pub fn contains(self, factor: Factor) -> bool {
        self.0 & factor.bit() != 0
    }

    /// Whether any active factor shifts `module`.
    pub fn touches(self, module: Module) -> bool {
        self.factors().any(|f| f.module() == module)
    }

    /// The active factors in mask-name order.
    pub fn factors(self) -> impl Iterator<Item = Factor> {
        Factor::UNIVERSE
            .into_iter()
            .filter(move |f| self.contains(*f))
    }

    /// The mask with `factor` active too.
    pub fn with(self, factor: Factor) -> Mask {
        Mask(self.0 | factor.bit())
    }

    /// Number of active factors.
    pub fn count(self) -> usize {
        self.0.count_ones() as usize
    }

    /// Whether this is a held-out mix: two or more factors, other than the paper's obs∘policy
    /// consistency pair.
    pub fn is_held_out(self) -> bool {
        self.count() >= 2 && self != Mask::OBS_POLICY
    }

    /// The name used in configs and results: `source`, `obs`, `pol+dyn`, `obs+pol+dyn`,
    /// `pixel+gain+damping`.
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
    /// `dynamics` are accepted for `pol` and `dyn`, `observation` for `obs`.
    fn from_str(s: &str) -> Result<Mask> {
        let unknown = || CsaError::UnknownMask { name: s.to_owned() };
        let trimmed = s.trim();
        if trimmed == "source" || trimmed == "none" {
            return Ok(Mask::SOURCE);
        }
        let mut mask = Mask::SOURCE;
        for part in trimmed.split('+') {
            let factor = match part.trim() {
                "observation" => Factor::Obs,
                "policy" => Factor::Policy,
                "dynamics" => Factor::Dynamics,
                name => Factor::UNIVERSE
                    .into_iter()
                    .find(|f| f.short_name() == name)
                    .ok_or_else(unknown)?,
            };
            if mask.contains(factor) {
                return Err(unknown());
            }
            mask = mask.with(factor);
        }
        Ok(mask)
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
    /// The held-out mixes of the paper's three factors: obs∘dyn, policy∘dyn and the triple.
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

    #[test]
    fn masks_order_as_their_factor_bits_obs_first() {
        let mut masks = Mask::EVERY.to_vec();
        masks.sort();
        let names: Vec<String> = masks.iter().map(|m| m.name()).collect();
        assert_eq!(
            names,
            [
                "source",
                "dyn",
                "pol",
                "pol+dyn",
                "obs",
                "obs+dyn",
                "obs+pol",
                "obs+pol+dyn"
            ]
        );
    }

    #[test]
    fn family_masks_are_named_by_module_then_family() {
        let m = Mask::of(&[Factor::Damping, Factor::Pixel, Factor::Gain]);
        assert_eq!(m.name(), "pixel+gain+damping");
        assert_eq!("gain+pixel+damping".parse::<Mask>().unwrap(), m);
        assert!(m.is_held_out() && TrainMask::new(m).is_err());
        assert!(m.touches(Module::Dynamics) && !m.touches(Module::Policy));
        // The paper's three keep their indices, so the streams derived from them do too.
        assert_eq!(Mask::OBS.index(), 1);
        assert_eq!(Mask::ALL.index(), 7);
    }

    #[test]
    fn a_factor_set_refuses_a_repeat_and_a_module_beside_its_family() {
        let twice = FactorSet::new(vec![Factor::Gain, Factor::Pixel, Factor::Gain]);
        assert!(
            matches!(twice, Err(CsaError::InvalidField { reason, .. }) if reason.contains("twice"))
        );
        let overlap = FactorSet::new(vec![Factor::Dynamics, Factor::Gain]);
        assert!(
            matches!(overlap, Err(CsaError::InvalidField { reason, .. }) if reason.contains("overlap"))
        );
        let set = FactorSet::new(vec![Factor::Pixel, Factor::Gain, Factor::Damping]).unwrap();
        let mixes: Vec<String> = set.mixes().iter().map(|m| m.name()).collect();
        assert_eq!(
            mixes,
            [
                "pixel+gain",
                "pixel+damping",
                "gain+damping",
                "pixel+gain+damping"
            ]
        );
        assert_eq!(FactorSet::default().mixes().len(), 4);
    }

    #[test]
    fn a_family_under_the_wrong_module_is_refused_by_name() {
        match Factor::from_spec_path("observation.actuator_gain") {
            Err(CsaError::InvalidField { field, reason }) => {
                assert!(field.contains("observation.actuator_gain"), "{field}");
                assert!(reason.contains("dynamics.actuator_gain"), "{reason}");
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
        assert_eq!(
            Factor::from_spec_path("dynamics.joint_damping").unwrap(),
            Factor::Damping
        );
    }
}
