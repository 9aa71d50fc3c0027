//! IGA's learned gate: one logistic regression per module on the log residuals (every
//! reading: obs, pol, dynamics raw and cancelled), trained on
//! the training deployments' [`GateSample`]s only (csa-core makes them from a `TrainMask`,
//! so a held-out mix cannot reach this).

use csa_core::gate::{Gate, GateSample, Residuals};
use csa_core::{Factor, Mask};

use crate::ModelError;
use crate::logistic::LogisticRegression;

/// Residuals of exact simulators are exactly 0 where nothing changed; the log needs a floor.
const LOG_FLOOR: f64 = 1e-9;

/// L2 weight of each module's logistic regression, on standardized features.
pub const DEFAULT_L2: f64 = 1e-2;

/// A multi-label gate: module `i` is flagged when its regression gives it `P > 0.5`.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedGate {
    mean: [f64; 4],
    scale: [f64; 4],
    modules: [LogisticRegression; 3],
}

impl LearnedGate {
    /// Fits the three regressions; each needs samples with and without its module.
    pub fn fit(samples: &[GateSample], l2: f64) -> Result<LearnedGate, ModelError> {
        if samples.is_empty() {
            return Err(ModelError::BadTrainingData {
                model: "learned gate",
                reason: "no samples".into(),
            });
        }
        let logs: Vec<[f64; 4]> = samples
            .iter()
            .map(|s| log_residuals(&s.residuals()))
            .collect();
        let n = logs.len() as f64;
        let mean = [0, 1, 2, 3].map(|j| logs.iter().map(|l| l[j]).sum::<f64>() / n);
        let scale = [0, 1, 2, 3].map(|j| {
            let var = logs.iter().map(|l| (l[j] - mean[j]).powi(2)).sum::<f64>() / n;
            if var > 1e-24 { var.sqrt() } else { 1.0 }
        });
        let x: Vec<Vec<f64>> = logs
            .iter()
            .map(|l| (0..l.len()).map(|j| (l[j] - mean[j]) / scale[j]).collect())
            .collect();
        let fit = |factor: Factor| {
            let y: Vec<bool> = samples.iter().map(|s| s.mask().contains(factor)).collect();
            if y.iter().all(|&v| v) || y.iter().all(|&v| !v) {
                return Err(ModelError::BadTrainingData {
                    model: "learned gate",
                    reason: format!("every sample has the same {factor} label"),
                });
            }
            LogisticRegression::fit(&x, &y, l2)
        };
        Ok(LearnedGate {
            mean,
            scale,
            modules: [
                fit(Factor::Obs)?,
                fit(Factor::Policy)?,
                fit(Factor::Dynamics)?,
            ],
        })
    }

    /// `P(module changed)` per module, in factor order.
    pub fn probabilities(&self, residuals: &Residuals) -> [f64; 3] {
        let l = log_residuals(residuals);
        let x: Vec<f64> = (0..l.len())
            .map(|j| (l[j] - self.mean[j]) / self.scale[j])
            .collect();
        [0, 1, 2].map(|i| self.modules[i].probability(&x))
    }
}

fn log_residuals(r: &Residuals) -> [f64; 4] {
    r.all().map(|v| (v.max(0.0) + LOG_FLOOR).ln())
}

impl Gate for LearnedGate {
    fn infer(&self, residuals: &Residuals) -> Mask {
        Mask::from_bits(self.probabilities(residuals).map(|p| p > 0.5))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use csa_core::gate::{gate_samples, measure_residuals};
    use csa_core::identify::{IdentifyConfig, identify_singles};
    use csa_core::synthetic::{ObsMode, ReachWorld};
    use csa_core::{Deployment, Holdout, ShiftSpec, TrainMask};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Trained on the five training deployments of the synthetic world, the gate names the
    /// held-out mixes it never saw.
    #[test]
    fn the_learned_gate_trained_on_training_masks_names_the_held_out_mixes() {
        let spec = ShiftSpec::from_toml_str(
            "[observation.pixel]\ndx = 7.0\ndy = -4.0\n\
             [policy]\nmatrix = [[1.3, 0.2], [-0.1, 0.7]]\nbias = [0.1, -0.1]\n\
             [dynamics]\nactuator_gain = 0.6\n",
        )
        .unwrap();
        let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        let mut world = ReachWorld::new(resolved, ObsMode::Pixels, 0);
        let config = IdentifyConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let fits = identify_singles(&mut world, &config, &mut rng).unwrap();
        let source = fits.generators.source().dynamics.clone();
        let mut samples = Vec::new();
        for mask in [
            Mask::SOURCE,
            Mask::OBS,
            Mask::POLICY,
            Mask::DYNAMICS,
            Mask::OBS_POLICY,
        ] {
            let train = TrainMask::new(mask).unwrap();
            samples.extend(gate_samples(&mut world, train, &source, &config, 8, &mut rng).unwrap());
        }
        let gate = LearnedGate::fit(&samples, DEFAULT_L2).unwrap();
        for mask in Holdout::HELD_OUT {
            for _ in 0..4 {
                let r = measure_residuals(
                    &mut Deployment::new(&mut world, mask),
                    &source,
                    &config,
                    &mut rng,
                )
                .unwrap();
                assert_eq!(gate.infer(&r), mask, "{r:?}: {:?}", gate.probabilities(&r));
            }
        }
        // One label everywhere cannot be learned.
        let only_source: Vec<GateSample> = samples
            .iter()
            .copied()
            .filter(|s| s.mask() == Mask::SOURCE)
            .collect();
        assert!(LearnedGate::fit(&only_source, DEFAULT_L2).is_err());
    }
}
