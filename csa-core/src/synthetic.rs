//! Synthetic systems for tests and benchmarks: textures, a known linear system, and a small
//! point-mass reaching world that implements both simulator traits from a [`ResolvedSpec`].
//!
//! These stand in for MuJoCo so the algebra can be checked end to end in milliseconds. They
//! are not a simulator and make no claim about any real task.

use std::collections::VecDeque;
use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::arms::ObsCorrection;
use crate::error::CsaError;
use crate::ident::appearance::Appearance;
use crate::ident::dynamics::{DynamicsModel, TransitionPair};
use crate::ident::frame::Frame;
use crate::ident::policy::PolicyRemap;
use crate::image::Image;
use crate::mask::Mask;
use crate::probe::{ClosedLoopPlant, Executed, ObsPair, PlantStatus, ProbeSource};
use crate::spec::ResolvedSpec;

/// A standard normal draw (Box–Muller), so tests need no extra distribution crate.
pub fn gaussian(rng: &mut dyn RngCore) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// `img` plus i.i.d. Gaussian noise of standard deviation `sigma`, seeded.
pub fn add_noise(img: &Image, sigma: f64, seed: u64) -> Image {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    img.map(|v, _| v + (sigma * gaussian(&mut rng)) as f32)
}

/// A broadband, non-periodic texture: a sum of random plane waves with a falling spectrum,
/// defined at every real position, so a shift by any amount can be sampled exactly.
#[derive(Debug, Clone)]
pub struct Texture {
    /// `(kx, ky, phase, amplitude)` per wave, wavenumbers in radians per pixel.
    waves: Vec<(f64, f64, f64, f64)>,
}

impl Texture {
    pub fn new(seed: u64) -> Texture {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let waves = (0..240)
            .map(|_| {
                let k: f64 = rng.random_range(0.05..2.5);
                let angle: f64 = rng.random_range(0.0..2.0 * PI);
                (
                    k * angle.cos(),
                    k * angle.sin(),
                    rng.random_range(0.0..2.0 * PI),
                    0.3 / (0.3 + k),
                )
            })
            .collect();
        Texture { waves }
    }

    /// Value at a real position; channels differ by a phase so colour carries information.
    pub fn at(&self, x: f64, y: f64, c: usize) -> f32 {
        let mut v = 0.0;
        for (i, (fx, fy, phase, amp)) in self.waves.iter().enumerate() {
            let channel_phase = (c * (i % 3)) as f64;
            v += amp * (fx * x + fy * y + phase + channel_phase).sin();
        }
        v as f32
    }

    /// The texture with its content moved by `(dx, dy)`.
    pub fn image(&self, width: usize, height: usize, channels: usize, dx: f64, dy: f64) -> Image {
        Image::from_fn(width, height, channels, |x, y, c| {
            self.at(x as f64 - dx, y as f64 - dy, c)
        })
        .expect("non-empty image")
    }
}

/// A known linear system `z' = M [z; a; 1]` (4 states, 2 actions) in a source and a shifted
/// version, for recovering generators.
#[derive(Debug, Clone)]
pub struct LinearSystem {
    pub source: DynamicsModel,
    pub shifted: DynamicsModel,
}

impl LinearSystem {
    /// A fixed example with coupled states and a shifted action block of full column rank.
    pub fn example() -> LinearSystem {
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.95, 0.05, 0.0, 0.0, -0.02, 0.9, 0.1, 0.0, 0.0, 0.0, 1.0, 0.03, 0.01, 0.0, 0.0,
                0.97,
            ],
        );
        let b = DMatrix::from_row_slice(4, 2, &[0.2, 0.0, 0.0, 0.15, 0.05, 0.0, 0.0, 0.02]);
        let c = DVector::from_vec(vec![0.0, 0.01, 0.0, -0.005]);
        let b_shift =
            DMatrix::from_row_slice(4, 2, &[0.12, 0.02, -0.01, 0.1, 0.03, 0.0, 0.0, 0.01]);
        let a_shift = &a + DMatrix::from_fn(4, 4, |i, j| if i == j { -0.02 } else { 0.0 });
        let c_shift = DVector::from_vec(vec![0.01, 0.0, -0.01, 0.0]);
        LinearSystem {
            source: DynamicsModel::from_blocks(&a, &b, &c).expect("consistent blocks"),
            shifted: DynamicsModel::from_blocks(&a_shift, &b_shift, &c_shift)
                .expect("consistent blocks"),
        }
    }

    /// `n` paired transitions from random states and actions, with optional Gaussian noise.
    pub fn random_pairs(&self, n: usize, noise: f64, rng: &mut dyn RngCore) -> Vec<TransitionPair> {
        (0..n)
            .map(|i| {
                let z: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
                let action: Vec<f64> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
                let mut z_next_source = self.source.predict(&z, &action);
                let mut z_next_shifted = self.shifted.predict(&z, &action);
                for v in z_next_source.iter_mut().chain(z_next_shifted.iter_mut()) {
                    *v += noise * gaussian(rng);
                }
                TransitionPair {
                    state: i,
                    z,
                    action,
                    z_next_source,
                    z_next_shifted,
                }
            })
            .collect()
    }
}

/// How the reaching world exposes observation probes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsMode {
    /// Rendered texture images that move with the goal.
    Images,
    /// The goal's projected pixel only.
    Pixels,
}

/// Error type of the synthetic world (it never fails, but the traits want one).
#[derive(Debug, thiserror::Error)]
#[error("synthetic world error: {0}")]
pub struct SyntheticError(String);

/// A point mass reaching a goal in the plane: `z = [px, py, gx, gy]`, action = planar
/// velocity command, `p' = p + dt · gain · a + drift`.
///
/// The spec maps onto it as a stand-in for `tasks`: pixel translation moves the perceived
/// goal (`pixels_per_unit` pixels per unit), appearance changes rendered images, the policy
/// remap acts on the command, `actuator_gain / object_mass` scales the action effect,
/// `object_friction − 1` adds a drift, and `delay` queues executed commands (zero fill).
#[derive(Debug, Clone)]
pub struct ReachWorld {
    spec: ResolvedSpec,
    pub obs_mode: ObsMode,
    pub pixels_per_unit: f64,
    pub dt: f64,
    pub tolerance: f64,
    pub horizon: usize,
    /// Standard deviation of Gaussian noise on what the deployment's probes read (its
    /// observed pixels, executed commands and next states); 0 by default.
    pub probe_noise: f64,
    noise_rng: ChaCha8Rng,
    texture: Texture,
    probe_states: Vec<Vec<f64>>,
    // Closed-loop state.
    plant_mask: Mask,
    z: Vec<f64>,
    queue: VecDeque<Vec<f64>>,
    t: usize,
}

impl ReachWorld {
    /// A world shifted by `spec` (per mask), with probe states along source reaches.
    pub fn new(spec: ResolvedSpec, obs_mode: ObsMode, seed: u64) -> ReachWorld {
        let mut world = ReachWorld {
            spec,
            obs_mode,
            pixels_per_unit: 100.0,
            dt: 0.2,
            tolerance: 0.02,
            horizon: 40,
            probe_noise: 0.0,
            noise_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x006e_6f69_7365),
            texture: Texture::new(seed),
            probe_states: Vec::new(),
            plant_mask: Mask::SOURCE,
            z: vec![0.0; 4],
            queue: VecDeque::new(),
            t: 0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..6 {
            let mut z = world.initial_state(&mut rng);
            for _ in 0..6 {
                world.probe_states.push(z.clone());
                let a = Self::controller(&z);
                z = world.physics(Mask::SOURCE, &z, &a);
            }
        }
        world
    }

    /// The same world with noise of standard deviation `sigma` on the deployment's probe
    /// readings (for tests that drown a shift).
    pub fn with_probe_noise(mut self, sigma: f64) -> ReachWorld {
        self.probe_noise = sigma;
        self
    }

    fn noisy(&mut self, mut v: Vec<f64>) -> Vec<f64> {
        if self.probe_noise > 0.0 {
            for x in &mut v {
                *x += self.probe_noise * gaussian(&mut self.noise_rng);
            }
        }
        v
    }

    /// The source controller: proportional reach toward the perceived goal.
    pub fn controller(z: &[f64]) -> Vec<f64> {
        vec![2.5 * (z[2] - z[0]), 2.5 * (z[3] - z[1])]
    }

    /// Which factors the closed-loop plant shifts.
    pub fn set_plant_mask(&mut self, mask: Mask) {
        self.plant_mask = mask;
    }

    fn initial_state(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        vec![
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
        ]
    }

    fn pixel_shift(&self, mask: Mask) -> [f64; 2] {
        self.spec
            .masked(mask)
            .observation
            .map_or([0.0, 0.0], |obs| obs.pixel)
    }

    fn remap(&self, mask: Mask, u: &[f64]) -> Vec<f64> {
        match self.spec.masked(mask).policy {
            Some(remap) => remap.apply(u),
            None => u.to_vec(),
        }
    }

    fn delay(&self, mask: Mask) -> usize {
        self.spec.masked(mask).dynamics.map_or(0, |d| d.delay)
    }

    /// One physics step with an executed action.
    fn physics(&self, mask: Mask, z: &[f64], executed: &[f64]) -> Vec<f64> {
        let (gain, drift) = match self.spec.masked(mask).dynamics {
            Some(d) => (
                d.actuator_gain / d.object_mass,
                [
                    0.05 * (d.object_friction - 1.0),
                    -0.03 * (d.object_friction - 1.0),
                ],
            ),
            _ => (1.0, [0.0, 0.0]),
        };
        vec![
            z[0] + self.dt * gain * executed[0] + drift[0],
            z[1] + self.dt * gain * executed[1] + drift[1],
            z[2],
            z[3],
        ]
    }

    fn render(&self, z: &[f64], mask: Mask) -> Image {
        let d = self.pixel_shift(mask);
        let img = self.texture.image(
            48,
            48,
            3,
            z[2] * self.pixels_per_unit + d[0],
            z[3] * self.pixels_per_unit + d[1],
        );
        match self.spec.masked(mask).observation {
            Some(obs) => match &obs.appearance {
                Some(app) => Appearance {
                    gain: (0..3).map(|c| app.gain(c)).collect(),
                    offset: vec![app.brightness; 3],
                }
                .apply(&img)
                .expect("three channels"),
                None => img,
            },
            _ => img,
        }
    }

    /// The true policy remap (identity when the spec has none), for test assertions.
    pub fn true_remap(&self) -> PolicyRemap {
        self.spec
            .policy
            .clone()
            .unwrap_or_else(|| PolicyRemap::identity(2))
    }
}

impl ProbeSource for ReachWorld {
    type Error = SyntheticError;

    fn n_states(&self) -> usize {
        self.probe_states.len()
    }
    fn state_dim(&self) -> usize {
        4
    }
    fn action_dim(&self) -> usize {
        2
    }
    fn arm_dim(&self) -> usize {
        2
    }

    fn probe_action(&mut self, _state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]
    }

    fn nominal_action(&self, state: usize) -> Vec<f64> {
        Self::controller(&self.probe_states[state])
    }

    fn observe_pair(&mut self, state: usize, mask: Mask) -> Result<ObsPair, SyntheticError> {
        let z = self.probe_states[state].clone();
        Ok(match self.obs_mode {
            ObsMode::Images => ObsPair::Images {
                source: self.render(&z, Mask::SOURCE),
                shifted: self.render(&z, mask),
                points: Vec::new(),
            },
            ObsMode::Pixels => {
                let px = [z[2] * self.pixels_per_unit, z[3] * self.pixels_per_unit];
                let d = self.pixel_shift(mask);
                let shifted = self.noisy(vec![px[0] + d[0], px[1] + d[1]]);
                ObsPair::Pixels {
                    source: vec![px],
                    shifted: vec![[shifted[0], shifted[1]]],
                    // The synthetic worlds perceive no camera.
                    points: Vec::new(),
                }
            }
        })
    }

    fn execute_sequence(
        &mut self,
        _state: usize,
        commands: &[Vec<f64>],
        mask: Mask,
    ) -> Result<Executed, SyntheticError> {
        let k = self.delay(mask);
        let mut queue: VecDeque<Vec<f64>> = std::iter::repeat_n(vec![0.0; 2], k).collect();
        let mut executed = Vec::with_capacity(commands.len());
        for u in commands {
            queue.push_back(self.remap(mask, u));
            let e = queue.pop_front().expect("queue is non-empty");
            executed.push(self.noisy(e));
        }
        // The synthetic worlds read every command in one frame.
        Ok(Executed {
            frames: vec![Frame::identity(); executed.len()],
            commands: executed,
        })
    }

    fn step_pair_commanded(
        &mut self,
        state: usize,
        action: &[f64],
        command: &[f64],
        lag: usize,
        mask: Mask,
    ) -> Result<TransitionPair, SyntheticError> {
        // The restored queue holds zero actions (probe states carry no history); `command`
        // is sent on the `lag` steps before the paired one too.
        let mut queue: VecDeque<Vec<f64>> =
            std::iter::repeat_n(vec![0.0; 2], self.delay(mask)).collect();
        let mut z = self.probe_states[state].clone();
        let send = |queue: &mut VecDeque<Vec<f64>>| {
            queue.push_back(self.remap(mask, command));
            queue.pop_front().expect("queue is non-empty")
        };
        for _ in 0..lag {
            let executed = send(&mut queue);
            z = self.physics(mask, &z, &executed);
        }
        let executed = send(&mut queue);
        let z_next_shifted = self.physics(mask, &z, &executed);
        Ok(TransitionPair {
            state,
            z_next_source: self.physics(Mask::SOURCE, &z, action),
            z_next_shifted: self.noisy(z_next_shifted),
            z,
            action: action.to_vec(),
        })
    }
}

impl ClosedLoopPlant for ReachWorld {
    type Error = SyntheticError;
    type State = ();

    fn reset(&mut self, episode_seed: u64) -> Result<(), SyntheticError> {
        let mut rng = ChaCha8Rng::seed_from_u64(episode_seed);
        self.z = self.initial_state(&mut rng);
        // Start away from the goal so reaching is a real task.
        self.z[0] -= 0.2;
        self.queue = std::iter::repeat_n(vec![0.0; 2], self.delay(self.plant_mask)).collect();
        self.t = 0;
        Ok(())
    }

    fn perceive(&mut self, correction: &ObsCorrection) -> Result<(Vec<f64>, ()), SyntheticError> {
        let d = self.pixel_shift(self.plant_mask);
        let px = [
            self.z[2] * self.pixels_per_unit + d[0],
            self.z[3] * self.pixels_per_unit + d[1],
        ];
        let corrected = correction.correct_pixel(px);
        let z = vec![
            self.z[0],
            self.z[1],
            corrected[0] / self.pixels_per_unit,
            corrected[1] / self.pixels_per_unit,
        ];
        Ok((z, ()))
    }

    fn step(&mut self, command: &[f64]) -> Result<PlantStatus, SyntheticError> {
        if command.len() != 2 || command.iter().any(|c| !c.is_finite()) {
            return Err(SyntheticError(format!("bad command {command:?}")));
        }
        let mask = self.plant_mask;
        self.queue.push_back(self.remap(mask, command));
        let executed = self.queue.pop_front().expect("queue is non-empty");
        self.z = self.physics(mask, &self.z, &executed);
        self.t += 1;
        let done = self.t >= self.horizon;
        let error = ((self.z[0] - self.z[2]).powi(2) + (self.z[1] - self.z[3]).powi(2)).sqrt();
        Ok(PlantStatus {
            done,
            success: done && error < self.tolerance,
        })
    }
}

impl From<SyntheticError> for CsaError {
    fn from(e: SyntheticError) -> CsaError {
        CsaError::probe("synthetic world", e)
    }
}
