//! The residual kind (paper Table I, DESIGN §4–§7) on the state stack: per seed, sample the
//! ShiftSpec, collect exact-reset probes along source solver trajectories, fit the
//! single-factor operators, and run every arm in closed loop on each held-out mix.

use csa_core::{ArmKind, Mask};

use super::config::ResidualConfig;
use super::doc_parts::section;
use super::pipeline::Fitted;
use super::probes::validate_probes;
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::rules::SinglesTable;
use crate::summary::{SeedResult, Summary};

/// The residual kind.
#[derive(Debug, Clone, Copy)]
pub struct Residual;

pub const ARMS: [ArmKind; 6] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::OracleMixed,
];

impl KindSettings for ResidualConfig {
    fn residual(&self) -> &ResidualConfig {
        self
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        self
    }
}

impl Kind for Residual {
    const NAME: &'static str = "residual";
    type Config = ResidualConfig;

    fn validate(&self, protocol: &Protocol, _: &ResidualConfig) -> Result<(), EvalError> {
        validate_probes(protocol, "residual")
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        let mut fitted = Fitted::new(protocol, seed)?;
        let mut result = fitted.seed_result(protocol, seed)?;
        for &mask in mixes {
            fitted.run_mix(
                protocol,
                seed,
                mask,
                &mut result,
                &mut |_, _| Ok(Vec::new()),
            )?;
        }
        Ok(result)
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        Fitted::new(protocol, seed)?.singles(protocol, &mut Vec::new())
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: "CSA_RESIDUAL.md",
            template: include_str!("../../../docs/src/CSA_RESIDUAL.md"),
            parts: Vec::new(),
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &ResidualConfig) -> String {
        section(summary, protocol)
    }
}
