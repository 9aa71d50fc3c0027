//! The Compositional Shift Algebra: ShiftSpecs, masks and holdouts, identification fits,
//! additive generators with Abelian composition, ordered composition and commutators, and
//! the deployable arms.
//!
//! What it does:
//!
//! - [`spec`]: the ShiftSpec (serde + TOML), validated with errors that name the field, and
//!   sampled per seed into a [`ResolvedSpec`].
//! - [`mask`]: masks `m ∈ {0,1}^3` (`"obs+dyn"`), the factor-family holdout, and
//!   [`TrainMask`], which cannot hold a held-out mix.
//! - [`ident`]: fits on plain data: phase-correlation pixel translation with sub-pixel
//!   refinement, appearance gain/offset, the policy remap `A u + b` and its conditioned
//!   inverse, the ridge dynamics model `z' ≈ M [z; a; 1]` and the closed-loop action
//!   correction with `(ridge, mix)` selection, and the action delay.
//! - [`algebra`]: parameter sets, generators `G_i`, `Φ_θ = M_source + Σ θ_i G_i`, Abelian
//!   composition and its (zero) commutator.
//! - [`ordered`]: operators applied in a declared order and commutators measured on a
//!   command stream (a policy remap against a delay queue).
//! - [`identify`]: exact-reset probing through [`ProbeSource`] to fit the singles, the
//!   oracle and few-shot coordinates.
//! - [`arms`]: [`Correction`] (pixel offset, corrected command, action correction) and the
//!   arm builders `zero_shot`, `best_single`, `param_average`, `compose`, `compose_fewshot`,
//!   `ordered_compose`, `gated` (IGA's routing and the full update), `oracle_mixed`.
//! - [`gate`]: IGA's probe residuals per module, the source-calibrated threshold gate, and
//!   the training samples a learned gate (in `models`) may use.
//! - [`probe`]: the traits `eval` implements over `tasks` ([`ProbeSource`], [`ClosedLoopPlant`]) and
//!   [`probe::run_episode`].
//! - [`synthetic`]: textures and linear stand-in worlds for tests and benchmarks.
//!
//! What it does not do: no FFI, no MuJoCo, no rendering, no file IO (it parses TOML text;
//! reading the file is the caller's job), no statistics or reporting (that is `eval`), and no
//! threads of its own.
//!
//! A ShiftSpec, as `tasks` and `eval` read it:
//!
//! ```
//! use csa_core::{Mask, ShiftSpec};
//! use rand::SeedableRng;
//!
//! let spec = ShiftSpec::from_toml_str(r#"
//!     name = "stack-default"
//!
//!     [observation.pixel]             # content moves by (dx, dy) pixels
//!     dx = 6.0
//!     dy = { min = -4.0, max = -2.0 } # sampled per seed
//!
//!     [policy]                        # executed = A u + b on the arm part
//!     scale = [1.3, 0.8, 1.0]
//!     bias = [0.01, 0.0, -0.01]
//!
//!     [dynamics]                      # multipliers, and a delay in control steps
//!     object_mass = 2.0
//!     joint_damping = { min = 2.0, max = 3.0 }
//!     delay = 0
//! "#)?;
//! assert_eq!(spec.mask(), Mask::ALL);
//! let seed_7 = spec.sample(&mut rand_chacha::ChaCha8Rng::seed_from_u64(7))?;
//! let only_dyn = seed_7.masked("dyn".parse()?);
//! assert!(only_dyn.policy.is_none());
//! # Ok::<(), csa_core::CsaError>(())
//! ```

pub mod algebra;
pub mod arms;
pub mod coords;
mod error;
pub mod gate;
pub mod ident;
pub mod identify;
pub mod image;
pub mod mask;
pub mod ordered;
pub mod probe;
pub mod profile;
pub mod spec;
pub mod synthetic;

pub use algebra::{AdditiveOp, Coords, Generators, Layout, ObsParams, Params, SingleBlock};
pub use arms::{Arm, ArmKind, CommandOrder, Corrected, Correction, ObsCorrection, SingleFits};
pub use error::{CsaError, Result};
pub use image::Image;
pub use mask::{Factor, FactorSet, Holdout, Mask, Module, TrainMask};
pub use probe::{
    ClosedLoopPlant, CommandChart, DeployedProbe, Deployment, DynamicsChart, DynamicsCoords,
    ObsPair, ProbeSource,
};
pub use spec::{ResolvedSpec, ShiftSpec};
