//! One seed's deployment of a held-out mix with some arms' corrections, fitted as the runs
//! fit them: what `csa rollout --config` records.

use csa_core::arms;
use csa_core::{ArmKind, Correction, Mask};
use tasks::ShiftedEnv;

use super::Protocol;
use super::pipeline::{Fitted, Perceive, fewshot_estimate};
use crate::EvalError;
use crate::perception::Perception;

/// One seed's deployment of a mix with the corrections of some arms, fitted exactly as the
/// protocol's runs fit them (what `csa rollout --config` records).
#[derive(Debug)]
pub struct DeployedArms {
    pub env: ShiftedEnv,
    pub corrections: Vec<(ArmKind, Correction)>,
    /// The seed's evaluation episodes.
    pub episodes: Vec<u64>,
    /// The perception of the protocol's closed loops.
    pub perception: Box<dyn Perception>,
}

/// The arms [`deployed_arms`] can build: those with one correction per mix.
pub const DEPLOYABLE: [ArmKind; 6] = [
    ArmKind::ZeroShot,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::VisionOracleObs,
    ArmKind::OracleMixed,
];

/// Fits seed `seed` of a protocol built on the residual probes and returns the deployment
/// of `mask` with each of `arms`' corrections. The mix must be one the protocol holds out.
pub fn deployed_arms(
    protocol: &Protocol,
    seed: u64,
    mask: Mask,
    arms_wanted: &[ArmKind],
) -> Result<DeployedArms, EvalError> {
    let kind = protocol.kind();
    if !protocol.held_out().contains(&mask) {
        return Err(protocol.bad(
            "mix",
            format!(
                "{mask} is not one of this protocol's held-out mixes ({})",
                protocol
                    .held_out()
                    .iter()
                    .map(Mask::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    for arm in arms_wanted {
        if !DEPLOYABLE.contains(arm) || !kind.arms().contains(arm) {
            return Err(protocol.bad(
                "arm",
                format!(
                    "{arm} cannot be recorded for this protocol; choose from {}",
                    DEPLOYABLE
                        .iter()
                        .filter(|a| kind.arms().contains(a))
                        .map(|a| a.key())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
    }
    let perceive = kind
        .sensing(protocol)
        .map_or(Perceive::State, Perceive::Vision);
    let mut fitted = Fitted::sensing(protocol, seed, perceive)?;
    let truth = fitted.true_pixel();
    let mut corrections = Vec::new();
    for &arm in arms_wanted {
        let correction = match arm {
            ArmKind::ZeroShot => Correction::identity(),
            ArmKind::ParamAverage => arms::param_average(&fitted.fits)?.correction,
            ArmKind::Compose => arms::compose(&fitted.fits, mask)?.correction,
            ArmKind::ComposeFewshot => {
                let estimate =
                    fewshot_estimate(&mut fitted.probes, &fitted.fits, protocol, seed, mask)?;
                arms::compose_fewshot(&fitted.fits, estimate.theta)?.correction
            }
            ArmKind::VisionOracleObs => {
                arms::vision_oracle_obs(&fitted.fits, mask, truth)?.correction
            }
            ArmKind::OracleMixed => {
                arms::oracle_mixed(&*fitted.oracle_fit(protocol, seed, mask)?)?.correction
            }
            _ => unreachable!("checked against DEPLOYABLE"),
        };
        corrections.push((arm, correction));
    }
    Ok(DeployedArms {
        env: fitted.deployment(protocol, mask)?,
        corrections,
        episodes: fitted.episodes.clone(),
        perception: fitted.perception,
    })
}
