//! The worked example of `docs/ADDING_A_KIND.md`, compiled by `cargo test` (examples build
//! with the tests) and run by `tests/tests/tidy.rs`'s check that the guide quotes it exactly.
//! The module `one_factor_first` is what a new kind's file under `eval/src/protocol/` holds;
//! `main` shows what the registry line gives it.
//!
//! `cargo run -p eval --example adding_a_kind`

#![allow(clippy::print_stdout)] // an example reports on the terminal

// example:start
mod one_factor_first {
    //! A kind that runs the residual pipeline unchanged but refuses a config whose dynamics
    //! single would not be calibrated first: its `[one_factor_first]` table carries the
    //! probe settings and one flag of its own.

    use csa_core::{ArmKind, Mask};
    use eval::EvalError;
    use eval::protocol::residual::{ARMS, Residual};
    use eval::protocol::{Kind, KindDoc, KindSettings, Protocol, ResidualConfig};
    use eval::rules::SinglesTable;
    use eval::summary::{SeedResult, Summary};
    use serde::{Deserialize, Serialize};

    /// The kind: a unit struct; its settings are its `Config`.
    #[derive(Debug, Clone, Copy)]
    pub struct OneFactorFirst;

    /// The config's `[one_factor_first]` table.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct OneFactorFirstConfig {
        /// Probes and fits, as in a residual protocol's `[residual]` table.
        pub residual: ResidualConfig,
        /// Whether the config says its dynamics single was calibrated on singles only.
        pub calibrated_on_singles: bool,
    }

    impl KindSettings for OneFactorFirstConfig {
        fn residual(&self) -> &ResidualConfig {
            &self.residual
        }
        fn residual_mut(&mut self) -> &mut ResidualConfig {
            &mut self.residual
        }
    }

    impl Kind for OneFactorFirst {
        const NAME: &'static str = "one_factor_first";
        type Config = OneFactorFirstConfig;

        fn validate(&self, protocol: &Protocol, c: &Self::Config) -> Result<(), EvalError> {
            if !c.calibrated_on_singles {
                return Err(protocol.bad(
                    "one_factor_first.calibrated_on_singles",
                    "calibrate on the singles first (csa calibrate), then set this to true",
                ));
            }
            Residual.validate(protocol, &c.residual)
        }

        fn arms(&self) -> &'static [ArmKind] {
            &ARMS
        }

        fn run_seed(
            &self,
            protocol: &Protocol,
            c: &Self::Config,
            seed: u64,
            mixes: &[Mask],
        ) -> Result<SeedResult, EvalError> {
            Residual.run_seed(protocol, &c.residual, seed, mixes)
        }

        fn singles(
            &self,
            protocol: &Protocol,
            c: &Self::Config,
            seed: u64,
        ) -> Result<SinglesTable, EvalError> {
            Residual.singles(protocol, &c.residual, seed)
        }

        fn doc(&self) -> KindDoc {
            KindDoc {
                file: "CSA_ONE_FACTOR_FIRST.md",
                template: "# One factor first\n\n{{@at_a_glance}}{{@protocols}}",
            }
        }

        fn doc_section(&self, summary: &Summary, protocol: &Protocol, c: &Self::Config) -> String {
            Residual.doc_section(summary, protocol, &c.residual)
        }
    }
}
// example:end

use eval::protocol::{ProtocolKind, Registered};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // What `registry::KINDS` holds for it: `&Registered(one_factor_first::OneFactorFirst),`.
    let kind: &dyn ProtocolKind = &Registered(one_factor_first::OneFactorFirst);
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/push-residual.toml"),
    )?;
    let config: toml::Table = toml::from_str(&text)?;
    let mut table = toml::Table::new();
    table.insert("residual".into(), config["residual"].clone());
    table.insert("calibrated_on_singles".into(), true.into());
    let settings = kind.parse_settings(toml::Value::Table(table))?;
    println!(
        "{}: {} arms on {} held-out mixes; {} transition probes",
        kind.name(),
        kind.arms().len(),
        kind.held_out().len(),
        settings.residual().identify.n_transition_probes
    );
    Ok(())
}
