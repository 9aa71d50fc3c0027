//! Constant action delay: the lag that best explains executed commands from commanded ones.

use serde::{Deserialize, Serialize};

use super::policy::PolicyRemap;
use crate::error::{CsaError, Result};

/// One open-loop probe: commands sent on consecutive control steps from one restored state,
/// and what the actuators executed on each of those steps.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandSequence {
    pub commanded: Vec<Vec<f64>>,
    pub executed: Vec<Vec<f64>>,
}

/// The chosen delay and the fit residual at every candidate lag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DelayEstimate {
    /// Control steps between a command and its execution.
    pub delay: usize,
    /// Mean squared residual of the best affine fit `executed_t ≈ A u_{t−k} + b`, per lag.
    pub residuals: Vec<f64>,
}

/// Finds the lag `k ≤ max_delay` whose affine fit `executed_t ≈ A u_{t−k} + b` has the
/// smallest residual, on the first `dim` command entries.
///
/// Fitting an affine map per lag (rather than comparing raw values) keeps the estimate right
/// when a policy remap is active at the same time. Steps `t < k` are skipped: they execute
/// whatever was queued before the probe started.
pub fn estimate_delay(
    sequences: &[CommandSequence],
    dim: usize,
    max_delay: usize,
) -> Result<DelayEstimate> {
    let mut residuals = Vec::with_capacity(max_delay + 1);
    for k in 0..=max_delay {
        let mut commanded = Vec::new();
        let mut executed = Vec::new();
        for (i, seq) in sequences.iter().enumerate() {
            if seq.commanded.len() != seq.executed.len() {
                return Err(CsaError::ShapeMismatch {
                    what: format!("delay probe {i}: executed steps"),
                    expected: seq.commanded.len(),
                    found: seq.executed.len(),
                });
            }
            for t in k..seq.commanded.len() {
                commanded.push(seq.commanded[t - k].clone());
                executed.push(seq.executed[t].clone());
            }
        }
        let remap = PolicyRemap::fit(&commanded, &executed, dim)?;
        let residual = commanded
            .iter()
            .zip(&executed)
            .map(|(u, e)| {
                let p = remap.apply(u);
                (0..dim).map(|j| (p[j] - e[j]).powi(2)).sum::<f64>()
            })
            .sum::<f64>()
            / commanded.len() as f64;
        residuals.push(residual);
    }
    let mut delay = 0;
    for (k, r) in residuals.iter().enumerate() {
        // Prefer the shorter lag unless a longer one is clearly better.
        if *r < residuals[delay] * 0.5 {
            delay = k;
        }
    }
    Ok(DelayEstimate { delay, residuals })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn delayed(k: usize, n_seq: usize, len: usize, seed: u64) -> Vec<CommandSequence> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n_seq)
            .map(|_| {
                let commanded: Vec<Vec<f64>> = (0..len)
                    .map(|_| (0..2).map(|_| rng.random_range(-1.0..1.0)).collect())
                    .collect();
                let executed = (0..len)
                    .map(|t| {
                        if t >= k {
                            vec![1.5 * commanded[t - k][0] + 0.1, commanded[t - k][1]]
                        } else {
                            vec![0.0, 0.0]
                        }
                    })
                    .collect();
                CommandSequence {
                    commanded,
                    executed,
                }
            })
            .collect()
    }

    #[test]
    fn finds_the_delay_under_a_remap() {
        for k in [0, 1, 2, 3] {
            let est = estimate_delay(&delayed(k, 6, 10, k as u64), 2, 4).unwrap();
            assert_eq!(est.delay, k, "{est:?}");
            assert!(est.residuals[k] < 1e-20);
        }
    }
}
