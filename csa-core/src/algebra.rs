//! Parameter sets, additive generators and Abelian composition.
//!
//! A deployment's mechanism parameters `M` = (obs params, policy remap, dynamics model) are
//! flattened into one vector with a fixed [`Layout`]. Each single-factor fit gives a
//! generator `G_i = M_i − M_source` that is non-zero only in its own block, and
//! `Φ_θ(M) = M_source + Σ θ_i G_i`. Composition adds coordinates, so it is commutative by
//! construction: [`commutator`] measures exactly zero, which reports are expected to show as a
//! check. Order-sensitive factors (delay) are in [`crate::ordered`].

use std::ops::{Add, Mul, Neg, Range, Sub};

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};
use crate::ident::actuator::AxisCurves;
use crate::ident::appearance::Appearance;
use crate::ident::dynamics::DynamicsModel;
use crate::ident::policy::{InterfaceFit, PolicyInverse, PolicyRemap};
use crate::ident::view::Rigid;
use crate::mask::{Factor, Mask, Module};

/// Generator coordinates `θ`, one per factor ([`Factor`]; the paper's three are
/// `(θ_obs, θ_policy, θ_dyn)`). A factor a protocol does not use has coordinate 0.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Coords([f64; Factor::UNIVERSE.len()]);

impl Coords {
    pub const ZERO: Coords = Coords([0.0; Factor::UNIVERSE.len()]);

    /// Coordinates of the paper's three factors, `(θ_obs, θ_policy, θ_dyn)`.
    pub fn paper(theta: [f64; 3]) -> Coords {
        let mut c = Coords::ZERO;
        for (f, t) in Factor::ALL.into_iter().zip(theta) {
            c.set(f, t);
        }
        c
    }

    /// `θ = 1 / n` on each of `factors` (the parameter average of their singles).
    pub fn average(factors: &[Factor]) -> Coords {
        let mut c = Coords::ZERO;
        let share = 1.0 / factors.len() as f64;
        for &f in factors {
            c.set(f, share);
        }
        c
    }

    pub fn get(self, factor: Factor) -> f64 {
        self.0[factor as usize]
    }

    pub fn set(&mut self, factor: Factor, theta: f64) {
        self.0[factor as usize] = theta;
    }
}

impl From<Mask> for Coords {
    fn from(mask: Mask) -> Coords {
        let mut c = Coords::ZERO;
        for f in mask.factors() {
            c.set(f, 1.0);
        }
        c
    }
}

impl Add for Coords {
    type Output = Coords;
    fn add(self, rhs: Coords) -> Coords {
        Coords(std::array::from_fn(|i| self.0[i] + rhs.0[i]))
    }
}

impl Sub for Coords {
    type Output = Coords;
    fn sub(self, rhs: Coords) -> Coords {
        Coords(std::array::from_fn(|i| self.0[i] - rhs.0[i]))
    }
}

impl Neg for Coords {
    type Output = Coords;
    fn neg(self) -> Coords {
        Coords(self.0.map(|x| -x))
    }
}

impl Mul<f64> for Coords {
    type Output = Coords;
    fn mul(self, s: f64) -> Coords {
        Coords(self.0.map(|x| x * s))
    }
}

/// Perception parameters: content translation (pixels) and appearance.
///
/// An appearance with zero channels means appearance is not modelled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsParams {
    pub translation: [f64; 2],
    pub appearance: Appearance,
    /// The motion of perceived points after the translation (a moved camera;
    /// [`crate::ident::view`]); `None` when the class has none (the paper's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rigid: Option<Rigid>,
}

impl ObsParams {
    /// No shift, for `channels` appearance channels, without a motion.
    pub fn source(channels: usize) -> ObsParams {
        ObsParams {
            translation: [0.0, 0.0],
            appearance: Appearance::identity(channels),
            rigid: None,
        }
    }
}

/// Sizes that fix the flat parameter layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    /// Appearance channels (0 when appearance is not modelled).
    pub channels: usize,
    /// Command entries the policy remap acts on.
    pub arm_dim: usize,
    /// Knots of each arm entry's actuator curve (0: the paper's linear class alone).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub actuator_knots: usize,
    /// Whether the observation block holds a motion (six entries after the appearance).
    #[serde(default, skip_serializing_if = "is_false")]
    pub rigid: bool,
    /// Whether the policy block holds a frame weight (one entry after the curves).
    #[serde(default, skip_serializing_if = "is_false")]
    pub frame: bool,
    pub state_dim: usize,
    pub action_dim: usize,
}

impl Layout {
    fn obs_len(&self) -> usize {
        2 + 2 * self.channels + if self.rigid { 6 } else { 0 }
    }

    fn policy_len(&self) -> usize {
        self.arm_dim * self.arm_dim
            + self.arm_dim
            + self.arm_dim * self.actuator_knots
            + usize::from(self.frame)
    }

    fn dynamics_len(&self) -> usize {
        self.state_dim * (self.state_dim + self.action_dim + 1)
    }

    /// Length of a flat parameter vector.
    pub fn len(&self) -> usize {
        self.obs_len() + self.policy_len() + self.dynamics_len()
    }

    /// Whether the layout holds no parameters at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Where `module`'s parameters live in a flat vector (every factor of a module shares
    /// its block).
    pub fn block(&self, module: Module) -> Range<usize> {
        let (o, p) = (self.obs_len(), self.policy_len());
        match module {
            Module::Obs => 0..o,
            Module::Policy => o..o + p,
            Module::Dynamics => o + p..self.len(),
        }
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// A full parameter set `M`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Params {
    pub obs: ObsParams,
    pub policy: PolicyRemap,
    /// The actuator curves after the remap, in the policy block (none in the linear class).
    pub actuator: AxisCurves,
    /// The weight of the frame the policy block's output is read in, after the curves
    /// ([`crate::ident::frame`]); `None` when the class has none (the paper's).
    pub frame: Option<f64>,
    pub dynamics: DynamicsModel,
}

impl Params {
    /// The source parameters: no observation or policy shift, the fitted source model.
    /// `actuator_knots` is 0 in the paper's linear class.
    pub fn source(
        channels: usize,
        arm_dim: usize,
        actuator_knots: usize,
        source_dynamics: DynamicsModel,
    ) -> Params {
        Params {
            obs: ObsParams::source(channels),
            policy: PolicyRemap::identity(arm_dim),
            actuator: AxisCurves::identity(arm_dim, actuator_knots),
            frame: None,
            dynamics: source_dynamics,
        }
    }

    /// The inverse of the policy block: the frame's inverse, then the curves', then the
    /// remap's.
    pub fn policy_inverse(&self, condition_limit: f64) -> Result<PolicyInverse> {
        self.policy.inverse(condition_limit).map(|inverse| {
            inverse
                .after_curves(&self.actuator)
                .after_frame(self.frame, condition_limit)
        })
    }

    /// Whether the policy block is the source interface.
    pub fn policy_is_identity(&self) -> bool {
        self.policy == PolicyRemap::identity(self.policy.dim())
            && self.actuator.is_identity()
            && self.frame.is_none_or(|w| w == 0.0)
    }

    pub fn layout(&self) -> Layout {
        Layout {
            channels: self.obs.appearance.channels(),
            arm_dim: self.policy.dim(),
            actuator_knots: self.actuator.knots(),
            rigid: self.obs.rigid.is_some(),
            frame: self.frame.is_some(),
            state_dim: self.dynamics.state_dim(),
            action_dim: self.dynamics.action_dim(),
        }
    }

    /// The flat vector: `[tx, ty, gain.., offset.., A (row-major).., b.., M (row-major)..]`.
    pub fn to_flat(&self) -> Vec<f64> {
        let mut flat = Vec::with_capacity(self.layout().len());
        flat.extend_from_slice(&self.obs.translation);
        flat.extend_from_slice(&self.obs.appearance.gain);
        flat.extend_from_slice(&self.obs.appearance.offset);
        if let Some(rigid) = self.obs.rigid {
            flat.extend_from_slice(&rigid.to_flat());
        }
        for row in self.policy.a.row_iter() {
            flat.extend(row.iter());
        }
        flat.extend(self.policy.b.iter());
        flat.extend(self.actuator.to_flat());
        flat.extend(self.frame);
        for row in self.dynamics.matrix().row_iter() {
            flat.extend(row.iter());
        }
        flat
    }

    /// Inverse of [`Params::to_flat`].
    pub fn from_flat(layout: Layout, flat: &[f64]) -> Result<Params> {
        if flat.len() != layout.len() {
            return Err(CsaError::ShapeMismatch {
                what: "flat parameter vector".into(),
                expected: layout.len(),
                found: flat.len(),
            });
        }
        let c = layout.channels;
        let obs = ObsParams {
            translation: [flat[0], flat[1]],
            appearance: Appearance {
                gain: flat[2..2 + c].to_vec(),
                offset: flat[2 + c..2 + 2 * c].to_vec(),
            },
            rigid: layout
                .rigid
                .then(|| Rigid::from_flat(&flat[2 + 2 * c..2 + 2 * c + 6])),
        };
        let p = &flat[layout.block(Module::Policy)];
        let n = layout.arm_dim;
        let policy = PolicyRemap {
            a: DMatrix::from_row_slice(n, n, &p[..n * n]),
            b: DVector::from_column_slice(&p[n * n..n * n + n]),
        };
        let curves_end = p.len() - usize::from(layout.frame);
        let actuator = AxisCurves::from_flat(n, layout.actuator_knots, &p[n * n + n..curves_end]);
        let frame = layout.frame.then(|| p[curves_end]);
        let d = &flat[layout.block(Module::Dynamics)];
        let cols = layout.state_dim + layout.action_dim + 1;
        let dynamics = DynamicsModel::from_matrix(
            DMatrix::from_row_slice(layout.state_dim, cols, d),
            layout.state_dim,
            layout.action_dim,
        )?;
        Ok(Params {
            obs,
            policy,
            actuator,
            frame,
            dynamics,
        })
    }
}

/// An additive operator on flat parameters: `M ↦ M + δ`.
#[derive(Debug, Clone, PartialEq)]
pub struct AdditiveOp {
    delta: Vec<f64>,
}

impl AdditiveOp {
    /// `M ↦ M`.
    pub fn identity(len: usize) -> AdditiveOp {
        AdditiveOp {
            delta: vec![0.0; len],
        }
    }

    pub fn from_delta(delta: Vec<f64>) -> AdditiveOp {
        AdditiveOp { delta }
    }

    pub fn delta(&self) -> &[f64] {
        &self.delta
    }

    /// `self ∘ other`: coordinates add.
    pub fn compose(&self, other: &AdditiveOp) -> Result<AdditiveOp> {
        self.check_len(other.delta.len())?;
        Ok(AdditiveOp {
            delta: self
                .delta
                .iter()
                .zip(&other.delta)
                .map(|(a, b)| a + b)
                .collect(),
        })
    }

    /// The operator that undoes this one.
    pub fn inverse(&self) -> AdditiveOp {
        AdditiveOp {
            delta: self.delta.iter().map(|x| -x).collect(),
        }
    }

    /// `θ · self`.
    pub fn scaled(&self, theta: f64) -> AdditiveOp {
        AdditiveOp {
            delta: self.delta.iter().map(|x| theta * x).collect(),
        }
    }

    /// `M + δ`.
    pub fn apply(&self, params: &[f64]) -> Result<Vec<f64>> {
        self.check_len(params.len())?;
        Ok(params.iter().zip(&self.delta).map(|(m, d)| m + d).collect())
    }

    fn check_len(&self, len: usize) -> Result<()> {
        if len != self.delta.len() {
            return Err(CsaError::ShapeMismatch {
                what: "additive operator length".into(),
                expected: self.delta.len(),
                found: len,
            });
        }
        Ok(())
    }
}

/// `max |(a ∘ b) − (b ∘ a)|` over coordinates. Exactly zero for additive operators, because
/// floating-point addition is commutative; reported as a check, not assumed.
pub fn commutator(a: &AdditiveOp, b: &AdditiveOp) -> Result<f64> {
    let ab = a.compose(b)?;
    let ba = b.compose(a)?;
    Ok(ab
        .delta
        .iter()
        .zip(&ba.delta)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max))
}

/// One single's fitted parameters: its module's block of a parameter set.
#[derive(Debug, Clone, PartialEq)]
pub enum SingleBlock {
    Obs(ObsParams),
    Policy(InterfaceFit),
    /// The single's shifted model and the source model fitted on the same probes (the
    /// generator is their difference, so the errors they share cancel).
    Dynamics {
        shifted: DynamicsModel,
        source: DynamicsModel,
    },
}

impl SingleBlock {
    fn module(&self) -> Module {
        match self {
            SingleBlock::Obs(_) => Module::Obs,
            SingleBlock::Policy(_) => Module::Policy,
            SingleBlock::Dynamics { .. } => Module::Dynamics,
        }
    }
}

/// The source parameters and one generator per factor.
#[derive(Debug, Clone, PartialEq)]
pub struct Generators {
    source: Params,
    source_flat: Vec<f64>,
    /// In the protocol's factor order.
    generators: Vec<(Factor, AdditiveOp)>,
}

impl Generators {
    /// Builds `G_i = M_i − M_source` from each single-factor fit of the paper's three
    /// factors, where `M_i` is the source with only factor `i`'s block replaced.
    pub fn new(
        source: Params,
        obs: ObsParams,
        policy: InterfaceFit,
        dynamics: DynamicsModel,
    ) -> Result<Generators> {
        let source_dynamics = source.dynamics.clone();
        Generators::of_singles(
            source,
            vec![
                (Factor::Obs, SingleBlock::Obs(obs)),
                (Factor::Policy, SingleBlock::Policy(policy)),
                (
                    Factor::Dynamics,
                    SingleBlock::Dynamics {
                        shifted: dynamics,
                        source: source_dynamics,
                    },
                ),
            ],
        )
    }

    /// Builds one generator per single, in the given order: `G_i = M_i − M_source`, where
    /// `M_i` is the source with factor `i`'s block replaced by its fit. A dynamics single's
    /// generator is its shifted model less the source model fitted beside it.
    pub fn of_singles(source: Params, singles: Vec<(Factor, SingleBlock)>) -> Result<Generators> {
        let layout = source.layout();
        let source_flat = source.to_flat();
        let mut generators = Vec::with_capacity(singles.len());
        for (factor, block) in singles {
            if block.module() != factor.module() {
                return Err(CsaError::InvalidArgument {
                    name: format!("single `{factor}`"),
                    reason: format!("its fit is of the {} block", block.module().table()),
                });
            }
            let (params, base) = match block {
                SingleBlock::Obs(obs) => (
                    Params {
                        obs,
                        ..source.clone()
                    },
                    None,
                ),
                SingleBlock::Policy(policy) => (
                    Params {
                        policy: policy.remap,
                        actuator: policy.curves,
                        frame: policy.frame,
                        ..source.clone()
                    },
                    None,
                ),
                SingleBlock::Dynamics {
                    shifted,
                    source: own,
                } => {
                    let base = (own != source.dynamics).then(|| {
                        Params {
                            dynamics: own,
                            ..source.clone()
                        }
                        .to_flat()
                    });
                    (
                        Params {
                            dynamics: shifted,
                            ..source.clone()
                        },
                        base,
                    )
                }
            };
            if params.layout() != layout {
                return Err(CsaError::ShapeMismatch {
                    what: "single-factor parameters".into(),
                    expected: layout.len(),
                    found: params.layout().len(),
                });
            }
            let flat = params.to_flat();
            let base = base.as_ref().unwrap_or(&source_flat);
            generators.push((
                factor,
                AdditiveOp::from_delta(flat.iter().zip(base).map(|(m, s)| m - s).collect()),
            ));
        }
        Ok(Generators {
            source,
            source_flat,
            generators,
        })
    }

    pub fn source(&self) -> &Params {
        &self.source
    }

    pub fn layout(&self) -> Layout {
        self.source.layout()
    }

    /// The factors with a generator, in the protocol's order.
    pub fn factors(&self) -> Vec<Factor> {
        self.generators.iter().map(|(f, _)| *f).collect()
    }

    /// `G_factor`; a factor the protocol does not use has none.
    pub fn generator(&self, factor: Factor) -> Option<&AdditiveOp> {
        self.generators
            .iter()
            .find(|(f, _)| *f == factor)
            .map(|(_, g)| g)
    }

    /// `Σ θ_i G_i` as one operator.
    pub fn operator(&self, theta: Coords) -> AdditiveOp {
        let mut op = AdditiveOp::identity(self.source_flat.len());
        for (factor, generator) in &self.generators {
            let term = generator.scaled(theta.get(*factor));
            op = op.compose(&term).expect("generators share the layout");
        }
        op
    }

    /// `Φ_θ = M_source + Σ θ_i G_i`.
    pub fn phi(&self, theta: Coords) -> Params {
        let flat = self
            .operator(theta)
            .apply(&self.source_flat)
            .expect("generators share the layout");
        Params::from_flat(self.layout(), &flat).expect("layout is consistent")
    }

    /// The single-factor parameter set `M_source + G_factor`.
    pub fn single(&self, factor: Factor) -> Params {
        self.phi(factor.mask().into())
    }

    /// The average of the single-factor parameter sets, whatever the deployment.
    pub fn param_average(&self) -> Params {
        self.phi(Coords::average(&self.factors()))
    }

    /// Relative distance between parameters fitted directly on a training mix (obs∘policy)
    /// and the composition `Φ_mask`: a consistency check of additivity.
    pub fn consistency(&self, mask: Mask, fitted: &Params) -> Result<f64> {
        let composed = self.phi(mask.into()).to_flat();
        let direct = fitted.to_flat();
        if direct.len() != composed.len() {
            return Err(CsaError::ShapeMismatch {
                what: "consistency parameters".into(),
                expected: composed.len(),
                found: direct.len(),
            });
        }
        let mut num = 0.0;
        let mut den = 0.0;
        for ((d, c), s) in direct.iter().zip(&composed).zip(&self.source_flat) {
            num += (d - c).powi(2);
            den += (d - s).powi(2);
        }
        Ok(if den > 0.0 {
            (num / den).sqrt()
        } else {
            num.sqrt()
        })
    }
}
