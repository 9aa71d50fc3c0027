//! Intervention-Gated Adaptation's gate (paper §VI): which modules changed, read from probe
//! residuals of the deployment, so that only those modules' single corrections are deployed.
//!
//! The residuals are the same few probes the few-shot arm takes ([`IdentifyConfig`]'s
//! `n_fewshot_*` counts), each at a random probe state:
//!
//! - observation: the mean distance between the source's and the deployment's observation of
//!   the same restored state (pixels, or the mean absolute image difference);
//! - policy: the mean distance between the commands sent and the arm commands executed;
//! - dynamics: the mean distance between the deployment's next state and the source model's
//!   one-step prediction, read two ways on the same states and actions ([`DynamicsReading`]):
//!   *raw*, the same action in both (the paper's), and *cancelled*, the deployment's command
//!   sent through the inverse of the remap measured on the policy probes, as few-shot's are,
//!   so that a remapped command is not read as a dynamics change.
//!
//! A gate maps residuals to a mask. [`ThresholdGate`] flags a factor whose residual exceeds a
//! high quantile of its distribution on the source. A learned gate lives in `models`; it
//! trains on [`GateSample`]s, which only [`gate_samples`] makes, from a [`TrainMask`], so a
//! gate cannot be trained on a held-out mix.
//!
//! A delay is not modelled: the residual protocols have none, and a delayed deployment would
//! read as a dynamics change (its first probe step executes the queue's zero action).

use rand::{Rng, RngCore};

use crate::error::{CsaError, Result};
use crate::ident::dynamics::DynamicsModel;
use crate::ident::policy::PolicyRemap;
use crate::identify::IdentifyConfig;
use crate::mask::{Factor, Mask, TrainMask};
use crate::probe::{DeployedProbe, Deployment, ObsPair, ProbeSource};

/// How the dynamics residual is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DynamicsReading {
    /// The same action in source and deployment: the paper's residual. A policy remap changes
    /// the executed action, so it moves the next state too and reads as dynamics.
    Raw,
    /// The deployment's command sent through the inverse of the remap measured on the policy
    /// probes, as few-shot's are, so a remap does not read as dynamics.
    Cancelled,
}

/// One measurement of the probe residuals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residuals {
    pub obs: f64,
    pub pol: f64,
    /// The dynamics residual, [`DynamicsReading::Raw`].
    pub dyn_raw: f64,
    /// The dynamics residual, [`DynamicsReading::Cancelled`], on the same states and actions.
    pub dyn_cancelled: f64,
}

impl Residuals {
    /// The three residuals a gate reads, in factor order, with the dynamics one as `reading`.
    pub fn per_factor(&self, reading: DynamicsReading) -> [f64; 3] {
        let dynamics = match reading {
            DynamicsReading::Raw => self.dyn_raw,
            DynamicsReading::Cancelled => self.dyn_cancelled,
        };
        [self.obs, self.pol, dynamics]
    }

    /// Every reading: obs, pol, dynamics raw, dynamics cancelled.
    pub fn all(&self) -> [f64; 4] {
        [self.obs, self.pol, self.dyn_raw, self.dyn_cancelled]
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        0.0
    } else {
        values.iter().sum::<f64>() / values.len() as f64
    }
}

fn observation_residual(pair: &ObsPair) -> f64 {
    match pair {
        ObsPair::Pixels {
            source, shifted, ..
        } => mean(
            &source
                .iter()
                .zip(shifted)
                .map(|(s, t)| distance(s, t))
                .collect::<Vec<_>>(),
        ),
        ObsPair::Images {
            source, shifted, ..
        } => mean(
            &source
                .data()
                .iter()
                .zip(shifted.data())
                .map(|(s, t)| f64::from((s - t).abs()))
                .collect::<Vec<_>>(),
        ),
    }
}

/// Measures the residuals on a deployment whose mask is not given. `source_dynamics` is the
/// source model of the singles' fit.
pub fn measure_residuals(
    deployed: &mut dyn DeployedProbe,
    source_dynamics: &DynamicsModel,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<Residuals> {
    let n_states = deployed.n_states();
    if n_states == 0 {
        return Err(CsaError::NotEnoughData {
            what: "gate probe states".into(),
            needed: 1,
            found: 0,
        });
    }
    for (name, n) in [
        ("n_fewshot_obs", config.n_fewshot_obs),
        ("n_fewshot_sequences", config.n_fewshot_sequences),
        ("n_fewshot_transitions", config.n_fewshot_transitions),
    ] {
        if n == 0 {
            return Err(CsaError::InvalidArgument {
                name: name.into(),
                reason: "the gate reads one residual per factor; it needs at least 1 probe".into(),
            });
        }
    }
    let mut obs = Vec::new();
    for _ in 0..config.n_fewshot_obs {
        let state = rng.random_range(0..n_states);
        obs.push(observation_residual(&deployed.observe_pair(state)?));
    }
    let arm = deployed.arm_dim();
    let (mut pol, mut commanded_all, mut executed_all) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..config.n_fewshot_sequences {
        let state = rng.random_range(0..n_states);
        let commanded: Vec<Vec<f64>> = (0..config.sequence_len)
            .map(|_| deployed.probe_action(state, rng))
            .collect();
        let executed = deployed.execute_sequence(state, &commanded)?.commands;
        for (c, e) in commanded.iter().zip(&executed) {
            pol.push(distance(&c[..arm], &e[..arm]));
        }
        commanded_all.extend(commanded);
        executed_all.extend(executed);
    }
    let cancel =
        PolicyRemap::fit(&commanded_all, &executed_all, arm)?.inverse(config.condition_limit)?;
    let (mut raw, mut cancelled) = (Vec::new(), Vec::new());
    for _ in 0..config.n_fewshot_transitions {
        let state = rng.random_range(0..n_states);
        let action = deployed.probe_action(state, rng);
        // Both readings compare with the same prediction; only the deployment is stepped again.
        let pair = deployed.step_pair_commanded(state, &action, &action, 0)?;
        let predicted = source_dynamics.predict(&pair.z, &pair.action);
        raw.push(distance(&pair.z_next_shifted, &predicted));
        let next = deployed.step_shifted(
            state,
            &cancel.apply(&action, &deployed.command_frame(state)),
            0,
        )?;
        cancelled.push(distance(&next, &predicted));
    }
    Ok(Residuals {
        obs: mean(&obs),
        pol: mean(&pol),
        dyn_raw: mean(&raw),
        dyn_cancelled: mean(&cancelled),
    })
}

/// Residuals measured on a training deployment, labelled with its mask. Only
/// [`gate_samples`] makes them, so whatever trains on them never saw a held-out mix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateSample {
    residuals: Residuals,
    mask: Mask,
}

impl GateSample {
    pub fn residuals(&self) -> Residuals {
        self.residuals
    }

    /// The deployment's true mask: the label.
    pub fn mask(&self) -> Mask {
        self.mask
    }
}

/// `n` residual measurements of the training deployment `mask`, each with its own probes.
pub fn gate_samples<P: ProbeSource>(
    probe: &mut P,
    mask: TrainMask,
    source_dynamics: &DynamicsModel,
    config: &IdentifyConfig,
    n: usize,
    rng: &mut dyn RngCore,
) -> Result<Vec<GateSample>> {
    let mut deployed = Deployment::new(probe, mask.mask());
    (0..n)
        .map(|_| {
            Ok(GateSample {
                residuals: measure_residuals(&mut deployed, source_dynamics, config, rng)?,
                mask: mask.mask(),
            })
        })
        .collect()
}

/// Maps residuals to the mask of the modules it thinks changed.
pub trait Gate {
    fn infer(&self, residuals: &Residuals) -> Mask;
}

/// Flags a factor when its residual exceeds the `quantile` of its values on the source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThresholdGate {
    pub thresholds: [f64; 3],
    pub quantile: f64,
    pub reading: DynamicsReading,
}

impl ThresholdGate {
    /// Thresholds from samples of the source deployment; refuses samples of any other.
    pub fn calibrate(
        source: &[GateSample],
        quantile: f64,
        reading: DynamicsReading,
    ) -> Result<ThresholdGate> {
        if !(0.0..=1.0).contains(&quantile) {
            return Err(CsaError::InvalidArgument {
                name: "quantile".into(),
                reason: format!("must be in [0, 1], got {quantile}"),
            });
        }
        if source.is_empty() {
            return Err(CsaError::NotEnoughData {
                what: "source residuals for the gate's thresholds".into(),
                needed: 1,
                found: 0,
            });
        }
        if let Some(other) = source.iter().find(|s| s.mask != Mask::SOURCE) {
            return Err(CsaError::InvalidArgument {
                name: "source samples".into(),
                reason: format!(
                    "thresholds are calibrated on the source, got a sample of {}",
                    other.mask
                ),
            });
        }
        let thresholds = Factor::ALL.map(|f| {
            let mut values: Vec<f64> = source
                .iter()
                .map(|s| s.residuals.per_factor(reading)[f.index()])
                .collect();
            values.sort_by(f64::total_cmp);
            // The empirical quantile: the smallest value with at least `quantile` of the
            // samples at or below it.
            let k = ((quantile * values.len() as f64).ceil() as usize).clamp(1, values.len());
            values[k - 1]
        });
        Ok(ThresholdGate {
            thresholds,
            quantile,
            reading,
        })
    }
}

impl Gate for ThresholdGate {
    fn infer(&self, residuals: &Residuals) -> Mask {
        let r = residuals.per_factor(self.reading);
        Mask::from_bits(Factor::ALL.map(|f| r[f.index()] > self.thresholds[f.index()]))
    }
}

/// Per factor, how a gate's masks compare with the true ones.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Confusion {
    pub true_positive: usize,
    pub false_positive: usize,
    pub true_negative: usize,
    pub false_negative: usize,
}

impl Confusion {
    pub fn add(&mut self, truth: bool, flagged: bool) {
        match (truth, flagged) {
            (true, true) => self.true_positive += 1,
            (false, true) => self.false_positive += 1,
            (false, false) => self.true_negative += 1,
            (true, false) => self.false_negative += 1,
        }
    }

    pub fn total(&self) -> usize {
        self.true_positive + self.false_positive + self.true_negative + self.false_negative
    }

    /// Share of correct calls; `None` with no calls.
    pub fn accuracy(&self) -> Option<f64> {
        let n = self.total();
        (n > 0).then(|| (self.true_positive + self.true_negative) as f64 / n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::identify_singles;
    use crate::mask::Holdout;
    use crate::spec::ShiftSpec;
    use crate::synthetic::{ObsMode, ReachWorld};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn world(spec: &str, noise: f64) -> ReachWorld {
        let spec = ShiftSpec::from_toml_str(spec).unwrap();
        let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        ReachWorld::new(resolved, ObsMode::Pixels, 0).with_probe_noise(noise)
    }

    const LARGE: &str = "[observation.pixel]\ndx = 7.0\ndy = -4.0\n\
                         [policy]\nmatrix = [[1.3, 0.2], [-0.1, 0.7]]\nbias = [0.1, -0.1]\n\
                         [dynamics]\nactuator_gain = 0.6\n";
    const SMALL: &str = "[observation.pixel]\ndx = 0.05\ndy = 0.0\n\
                         [policy]\nscale = [1.01, 1.0]\n\
                         [dynamics]\nactuator_gain = 0.99\n";

    /// Per-factor confusion of a threshold gate calibrated on 32 source draws, over `draws`
    /// draws of every mask.
    fn confusion(world: &mut ReachWorld, draws: usize) -> [Confusion; 3] {
        let config = IdentifyConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let fits = identify_singles(world, &config, &mut rng).unwrap();
        let source = fits.generators.source().dynamics.clone();
        let samples = gate_samples(
            world,
            TrainMask::new(Mask::SOURCE).unwrap(),
            &source,
            &config,
            32,
            &mut rng,
        )
        .unwrap();
        let gate = ThresholdGate::calibrate(&samples, 0.95, DynamicsReading::Cancelled).unwrap();
        let mut out = [Confusion::default(); 3];
        for mask in Mask::EVERY {
            for _ in 0..draws {
                let r = measure_residuals(
                    &mut Deployment::new(world, mask),
                    &source,
                    &config,
                    &mut rng,
                )
                .unwrap();
                let flagged = gate.infer(&r);
                for f in Factor::ALL {
                    out[f.index()].add(mask.contains(f), flagged.contains(f));
                }
            }
        }
        out
    }

    #[test]
    fn the_threshold_gate_recovers_every_mask_when_the_residuals_are_large() {
        let out = confusion(&mut world(LARGE, 0.0), 4);
        for f in Factor::ALL {
            let c = out[f.index()];
            // Every shift is caught. The source-calibrated 95% quantile still flags about 5%
            // of unshifted draws (16 per factor here: 0.8 expected; this seed has 1 on dyn,
            // 0 on the others); 3 of 16 would be 19%.
            assert_eq!(c.false_negative, 0, "{f}: {c:?}");
            assert!(c.false_positive <= 3, "{f}: {c:?}");
        }
    }

    #[test]
    fn the_threshold_gate_is_near_chance_when_the_residuals_are_drowned_in_noise() {
        let out = confusion(&mut world(SMALL, 5.0), 16);
        for f in Factor::ALL {
            let acc = out[f.index()].accuracy().unwrap();
            // Half the masks have each factor and a 95% quantile flags about 5% of draws:
            // chance is about 0.5. 128 draws put a 0.15 band at over 3 standard errors.
            assert!(
                (0.35..=0.65).contains(&acc),
                "{f}: accuracy {acc}, {:?}",
                out[f.index()]
            );
        }
    }

    #[test]
    fn the_raw_dynamics_reading_takes_a_remap_for_dynamics_and_the_cancelled_one_does_not() {
        let mut w = world(LARGE, 0.0);
        let config = IdentifyConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let fits = identify_singles(&mut w, &config, &mut rng).unwrap();
        let source = fits.generators.source().dynamics.clone();
        let train = TrainMask::new(Mask::SOURCE).unwrap();
        let samples = gate_samples(&mut w, train, &source, &config, 32, &mut rng).unwrap();
        let raw = ThresholdGate::calibrate(&samples, 0.95, DynamicsReading::Raw).unwrap();
        let cancelled =
            ThresholdGate::calibrate(&samples, 0.95, DynamicsReading::Cancelled).unwrap();
        for _ in 0..4 {
            let r = measure_residuals(
                &mut Deployment::new(&mut w, Mask::POLICY),
                &source,
                &config,
                &mut rng,
            )
            .unwrap();
            assert_eq!(raw.infer(&r), Mask::POLICY_DYNAMICS, "{r:?}");
            assert_eq!(cancelled.infer(&r), Mask::POLICY, "{r:?}");
        }
    }

    #[test]
    fn a_gate_cannot_be_calibrated_or_trained_on_a_held_out_mix() {
        for mask in Holdout::HELD_OUT {
            assert!(
                matches!(TrainMask::new(mask), Err(CsaError::HeldOutMask { .. })),
                "{mask}"
            );
        }
        let mut w = world(LARGE, 0.0);
        let config = IdentifyConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let fits = identify_singles(&mut w, &config, &mut rng).unwrap();
        let source = fits.generators.source().dynamics.clone();
        let obs = gate_samples(
            &mut w,
            TrainMask::single(Factor::Obs),
            &source,
            &config,
            2,
            &mut rng,
        )
        .unwrap();
        assert!(obs.iter().all(|s| s.mask() == Mask::OBS));
        let err = ThresholdGate::calibrate(&obs, 0.95, DynamicsReading::Raw).unwrap_err();
        assert!(err.to_string().contains("source"), "{err}");
    }
}
