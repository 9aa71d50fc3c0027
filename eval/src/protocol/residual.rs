//! The residual kind (paper Table I, DESIGN §4–§7) on the state stack: per seed, sample the
//! ShiftSpec, collect exact-reset probes along source solver trajectories, fit the
//! single-factor operators, and run every arm in closed loop on each held-out mix.

use std::sync::Arc;

use csa_core::{ArmKind, Mask};

use super::config::ResidualConfig;
use super::doc_parts::section;
use super::pipeline::{residual_seed, residual_singles};
use super::probes::validate_probes;
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::deploy::{MakeController, Scripted};
use crate::rules::SinglesTable;
use crate::summary::{SeedResult, Summary};

/// The residual kind.
#[derive(Debug, Clone, Copy)]
pub struct Residual;

pub use super::pipeline::RESIDUAL_ARMS as ARMS;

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

    fn splits_factors(&self) -> bool {
        true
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
        residual_seed(protocol, seed, mixes, Arc::new(Scripted))
    }

    fn run_seed_by(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        Some(residual_seed(protocol, seed, mixes, controller))
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        residual_singles(protocol, seed)
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: "CSA_RESIDUAL.md",
            template: include_str!("../../../docs/src/CSA_RESIDUAL.md"),
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &ResidualConfig) -> String {
        section(summary, protocol)
    }
}
