//! One random stream per purpose (ARCHITECTURE, invariants): each is derived from the
//! protocol seed and what it is for, never continued from another. So a mix's few-shot
//! estimate or oracle does not depend on which mixes ran before it, a single's fit does not
//! depend on how many draws another single made, and no stream depends on which other seeds
//! run or on the thread count.

use csa_core::{Factor, Mask};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a stream is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Purpose {
    /// Sampling the ShiftSpec's ranges.
    Spec,
    /// The source solver episodes whose states become probe states.
    ProbeEpisodes,
    /// A single's fit (its probe commands and transition draws).
    Fit(Factor),
    /// The closed-loop episodes every arm is evaluated on.
    Episodes,
    /// The few-shot coordinate estimate on one deployed mix.
    FewShot(Mask),
    /// The oracle's fit on one deployed mix.
    Oracle(Mask),
    /// The gate's training draws on one training deployment (IGA).
    GateTrain(Mask),
    /// The gate's residuals on one deployment, which it is scored and routed on (IGA).
    Gate(Mask),
    /// The source solver episodes a behaviour-cloning policy is trained on (seeded by the
    /// training seed, not a protocol seed: one policy serves every seed).
    BcDemos,
    /// The source episodes a trained policy's own success is measured on.
    BcSourceEval,
    /// The scripted episodes one deployment's adaptation demonstrations come from (BC adapt).
    BcAdaptDemos(Mask),
    /// A protocol seed's own source policy: the training seed it is trained with (its
    /// initial weights and shuffles; its demonstrations and source evaluation then follow
    /// from that training seed as for a shared policy).
    BcTraining,
}

/// A per-mix purpose's tag: `base` plus the mask's index for the masks of the paper's three
/// factors (their tags as they were), and past every such tag, one slot per mask and base,
/// for masks that name families.
fn mask_tag(base: u64, mask: Mask) -> u64 {
    let index = mask.index();
    if index < 8 {
        base + index
    } else {
        (1 << 20) + (index << 4) + base / 16
    }
}

impl Purpose {
    /// The purpose's tag. Spec, probe episodes, the policy fit and the episodes keep the tags
    /// of method revision 3 (1, 2, 3, 4; the policy fit made the first draws of revision 3's
    /// one fit stream), so the sampled spec, the probe and episode states, and the policy
    /// fit are unchanged by the move to one stream per purpose.
    pub fn tag(self) -> u64 {
        match self {
            Purpose::Spec => 1,
            Purpose::ProbeEpisodes => 2,
            Purpose::Fit(Factor::Policy) => 3,
            Purpose::Episodes => 4,
            Purpose::Fit(Factor::Obs) => 5,
            Purpose::Fit(Factor::Dynamics) => 6,
            // A family's single: past the fixed tags, below the per-mask ones.
            Purpose::Fit(family) => 200 + family as u64,
            Purpose::FewShot(mask) => mask_tag(16, mask),
            Purpose::Oracle(mask) => mask_tag(32, mask),
            Purpose::GateTrain(mask) => mask_tag(48, mask),
            Purpose::Gate(mask) => mask_tag(64, mask),
            Purpose::BcDemos => 80,
            Purpose::BcSourceEval => 81,
            Purpose::BcAdaptDemos(mask) => mask_tag(96, mask),
            Purpose::BcTraining => 82,
        }
    }

    /// Every purpose, for tests.
    pub fn all() -> Vec<Purpose> {
        let mut out = vec![Purpose::Spec, Purpose::ProbeEpisodes, Purpose::Episodes];
        out.extend(Factor::UNIVERSE.map(Purpose::Fit));
        out.extend(Mask::EVERY.map(Purpose::FewShot));
        out.extend(Mask::EVERY.map(Purpose::Oracle));
        out.extend(Mask::EVERY.map(Purpose::GateTrain));
        out.extend(Mask::EVERY.map(Purpose::Gate));
        out.extend([Purpose::BcDemos, Purpose::BcSourceEval, Purpose::BcTraining]);
        out.extend(Mask::EVERY.map(Purpose::BcAdaptDemos));
        let families = csa_core::FactorSet::new(vec![
            Factor::Pixel,
            Factor::Deadzone,
            Factor::Gain,
            Factor::Damping,
        ])
        .expect("distinct families");
        for mask in families.mixes() {
            out.extend([
                Purpose::FewShot(mask),
                Purpose::Oracle(mask),
                Purpose::GateTrain(mask),
                Purpose::Gate(mask),
                Purpose::BcAdaptDemos(mask),
            ]);
        }
        out
    }
}

/// The 64-bit seed of a stream. `seed_from_u64` expands it through PCG, so distinct values
/// give unrelated ChaCha streams; the odd multipliers keep (seed, tag) pairs distinct.
pub fn stream_seed(seed: u64, purpose: Purpose) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(purpose.tag().wrapping_mul(0xBF58_476D_1CE4_E5B9))
}

/// The random stream of `purpose` for protocol seed `seed`.
pub fn rng(seed: u64, purpose: Purpose) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(stream_seed(seed, purpose))
}

/// `n` consecutive episode seeds for `purpose` (probe or evaluation episodes).
pub fn episode_seeds(seed: u64, purpose: Purpose, n: usize) -> Vec<u64> {
    let first = stream_seed(seed, purpose) % 1_000_000_007;
    (0..n as u64).map(|k| first + k).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn every_purpose_of_every_seed_gets_its_own_stream() {
        let purposes = Purpose::all();
        let tags: HashSet<u64> = purposes.iter().map(|p| p.tag()).collect();
        assert_eq!(tags.len(), purposes.len(), "two purposes share a tag");
        let mut seen = HashSet::new();
        for seed in 0..2000 {
            for &p in &purposes {
                assert!(
                    seen.insert(stream_seed(seed, p)),
                    "seed {seed} {p:?} collides"
                );
            }
        }
    }

    #[test]
    fn a_stream_depends_only_on_its_seed_and_purpose() {
        use rand::RngCore;
        let a = rng(7, Purpose::Oracle(Mask::OBS_DYNAMICS)).next_u64();
        // Drawing from other streams in between changes nothing.
        let _ = rng(7, Purpose::FewShot(Mask::OBS_DYNAMICS)).next_u64();
        let _ = rng(7, Purpose::Oracle(Mask::ALL)).next_u64();
        assert_eq!(rng(7, Purpose::Oracle(Mask::OBS_DYNAMICS)).next_u64(), a);
        assert_ne!(rng(7, Purpose::Oracle(Mask::ALL)).next_u64(), a);
    }

    /// Revision 3's derivation, kept for the spec, probe and episode streams.
    #[test]
    fn the_carried_over_streams_keep_revision_3s_seeds() {
        let old = |seed: u64, purpose: u64| {
            seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(purpose.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        };
        for seed in [0, 1, 9] {
            assert_eq!(stream_seed(seed, Purpose::Spec), old(seed, 1));
            assert_eq!(stream_seed(seed, Purpose::ProbeEpisodes), old(seed, 2));
            assert_eq!(
                stream_seed(seed, Purpose::Fit(Factor::Policy)),
                old(seed, 3)
            );
            assert_eq!(
                episode_seeds(seed, Purpose::Episodes, 2),
                [
                    old(seed, 4) % 1_000_000_007,
                    old(seed, 4) % 1_000_000_007 + 1
                ]
            );
        }
    }
}
