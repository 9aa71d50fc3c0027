//! Ordered composition of stream operators, and commutators measured on a command stream.
//!
//! Additive generators commute by construction ([`crate::algebra`]). An action delay is a
//! queue, not a parameter offset, so it has no additive coordinate; whether it commutes with
//! another operator is measured here by running both orders on the same stream.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::arms::{Correction, ObsCorrection};
use crate::ident::policy::PolicyRemap;
use crate::mask::Factor;
use crate::probe::{Controller, DynamicsChart};

/// One control step of the stream an operator acts on: the perceived pixel of the tracked
/// point and the command.
#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    pub pixel: [f64; 2],
    pub command: Vec<f64>,
}

/// How a delay queue is filled before the first command arrives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DelayFill {
    /// Zero commands (for delta controllers, "hold still").
    Zero,
    /// Copies of the first command seen.
    HoldFirst,
}

/// An operator on the signal stream.
#[derive(Debug, Clone, PartialEq)]
pub enum StreamOp {
    /// Adds `(dx, dy)` to the pixel (observation).
    PixelShift([f64; 2]),
    /// `A u + b` on the arm part of the command (policy).
    Affine(PolicyRemap),
    /// Outputs the command received `steps` calls earlier (dynamics).
    Delay { steps: usize, fill: DelayFill },
}

impl StreamOp {
    /// The factor this operator belongs to.
    pub fn factor(&self) -> Factor {
        match self {
            StreamOp::PixelShift(_) => Factor::Obs,
            StreamOp::Affine(_) => Factor::Policy,
            StreamOp::Delay { .. } => Factor::Dynamics,
        }
    }

    /// Whether the operator has an additive coordinate (and so composes Abelianly).
    pub fn is_additive(&self) -> bool {
        !matches!(self, StreamOp::Delay { .. })
    }
}

/// Operators applied in a declared order: the first one in the list acts first.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderedComposition {
    ops: Vec<StreamOp>,
}

impl OrderedComposition {
    pub fn new(ops: Vec<StreamOp>) -> OrderedComposition {
        OrderedComposition { ops }
    }

    pub fn ops(&self) -> &[StreamOp] {
        &self.ops
    }

    /// Runs the stream through the operators from a fresh state (empty queues).
    pub fn run(&self, stream: &[Signal]) -> Vec<Signal> {
        let mut queues: Vec<VecDeque<Vec<f64>>> = vec![VecDeque::new(); self.ops.len()];
        stream
            .iter()
            .map(|signal| {
                let mut s = signal.clone();
                for (op, queue) in self.ops.iter().zip(queues.iter_mut()) {
                    s = apply(op, queue, s);
                }
                s
            })
            .collect()
    }
}

fn apply(op: &StreamOp, queue: &mut VecDeque<Vec<f64>>, mut s: Signal) -> Signal {
    match op {
        StreamOp::PixelShift(d) => {
            s.pixel[0] += d[0];
            s.pixel[1] += d[1];
        }
        StreamOp::Affine(remap) => s.command = remap.apply(&s.command),
        StreamOp::Delay { steps, fill } => {
            if *steps > 0 {
                if queue.is_empty() {
                    let first = match fill {
                        DelayFill::Zero => vec![0.0; s.command.len()],
                        DelayFill::HoldFirst => s.command.clone(),
                    };
                    queue.extend(std::iter::repeat_n(first, *steps));
                }
                queue.push_back(std::mem::take(&mut s.command));
                s.command = queue.pop_front().expect("queue holds `steps` entries");
            }
        }
    }
    s
}

/// The Abelian composition of `ops`: additive operators of the same factor are merged by
/// adding generator coordinates (`Σ δ_i` for pixels; `I + Σ (A_i − I)`, `Σ b_i` for remaps),
/// and the result is applied in the canonical factor order obs, policy, dynamics, whatever
/// order `ops` was declared in. Delays keep their relative order within the dynamics slot.
pub fn abelian_composition(ops: &[StreamOp]) -> OrderedComposition {
    let mut pixel: Option<[f64; 2]> = None;
    let mut remap: Option<PolicyRemap> = None;
    let mut delays = Vec::new();
    for op in ops {
        match op {
            StreamOp::PixelShift(d) => {
                let acc = pixel.get_or_insert([0.0, 0.0]);
                acc[0] += d[0];
                acc[1] += d[1];
            }
            StreamOp::Affine(r) => {
                remap = Some(match remap {
                    None => r.clone(),
                    Some(acc) => {
                        let identity = PolicyRemap::identity(r.dim());
                        PolicyRemap {
                            a: &acc.a + (&r.a - &identity.a),
                            b: &acc.b + &r.b,
                        }
                    }
                });
            }
            StreamOp::Delay { .. } => delays.push(op.clone()),
        }
    }
    let mut merged = Vec::new();
    if let Some(d) = pixel {
        merged.push(StreamOp::PixelShift(d));
    }
    if let Some(r) = remap {
        merged.push(StreamOp::Affine(r));
    }
    merged.extend(delays);
    OrderedComposition::new(merged)
}

/// L2 differences between two command (and pixel) streams of the same length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StreamDistance {
    /// Mean over steps of `‖Δcommand‖₂`.
    pub mean_command_l2: f64,
    /// Largest per-step `‖Δcommand‖₂`.
    pub max_command_l2: f64,
    /// Mean over steps of `‖Δpixel‖₂`.
    pub mean_pixel_l2: f64,
    pub steps: usize,
}

impl StreamDistance {
    /// Whether the streams are bit-for-bit equal.
    pub fn is_zero(&self) -> bool {
        self.max_command_l2 == 0.0 && self.mean_pixel_l2 == 0.0
    }
}

/// Per-step L2 distance between `x` and `y`.
pub fn stream_distance(x: &[Signal], y: &[Signal]) -> StreamDistance {
    let steps = x.len().min(y.len());
    let (mut sum, mut max, mut pix) = (0.0, 0.0f64, 0.0);
    for (a, b) in x.iter().zip(y) {
        let d = a
            .command
            .iter()
            .zip(&b.command)
            .map(|(p, q)| (p - q).powi(2))
            .sum::<f64>()
            .sqrt();
        sum += d;
        max = max.max(d);
        pix += ((a.pixel[0] - b.pixel[0]).powi(2) + (a.pixel[1] - b.pixel[1]).powi(2)).sqrt();
    }
    let n = steps.max(1) as f64;
    StreamDistance {
        mean_command_l2: sum / n,
        max_command_l2: max,
        mean_pixel_l2: pix / n,
        steps,
    }
}

/// The measured commutator of two operators: `a` then `b` versus `b` then `a` on `stream`.
pub fn stream_commutator(a: &StreamOp, b: &StreamOp, stream: &[Signal]) -> StreamDistance {
    let ab = OrderedComposition::new(vec![a.clone(), b.clone()]).run(stream);
    let ba = OrderedComposition::new(vec![b.clone(), a.clone()]).run(stream);
    stream_distance(&ab, &ba)
}

/// Per-step distance between two command streams (the pixel part is zero).
pub fn command_distance(x: &[Vec<f64>], y: &[Vec<f64>]) -> StreamDistance {
    let signals = |stream: &[Vec<f64>]| -> Vec<Signal> {
        stream
            .iter()
            .map(|command| Signal {
                pixel: [0.0, 0.0],
                command: command.clone(),
            })
            .collect()
    };
    stream_distance(&signals(x), &signals(y))
}

/// What a deployment's perception shows of recorded state `t` through an observation
/// correction: the flat `z` and the plant's own form.
pub type RecordedPerception<'a, S, E> =
    dyn FnMut(usize, &ObsCorrection) -> std::result::Result<(Vec<f64>, S), E> + 'a;

/// A simulator lead along a recording: at recorded step `t`, the source simulator restored
/// there with what was perceived and stepped through the commands in flight
/// ([`crate::probe::ClosedLoopPlant::simulate_lead`]); `None` where there is none.
pub type RecordedLead<'a, S, E> =
    dyn FnMut(usize, &S, &[Vec<f64>]) -> std::result::Result<Option<crate::probe::Led<S>>, E> + 'a;

/// The commands `correction` sends along a recorded trajectory, in open loop: at each of
/// `steps` recorded steps, `perceive(t, obs)` gives what the deployment's perception shows
/// of recorded state `t` through the correction's observation part, the controller acts on
/// it (led through the correction's in-flight actions, as in closed loop; a simulator lead
/// by `lead`), and the correction turns its command into the one sent. Nothing is stepped
/// on the deployment, so two corrections replayed on the same recording see the same
/// states, and their command streams differ only by what the corrections do: the
/// open-loop half of the commutator stress (give each replay a fresh controller).
pub fn open_loop_commands<S, E: From<crate::CsaError>>(
    steps: usize,
    perceive: &mut RecordedPerception<'_, S, E>,
    lead: &mut RecordedLead<'_, S, E>,
    controller: &mut Controller<'_, S>,
    correction: &Correction,
    chart: &dyn DynamicsChart,
) -> std::result::Result<Vec<Vec<f64>>, E> {
    let mut episode = correction.start_episode();
    (0..steps)
        .map(|t| {
            let (z, perceived) = perceive(t, &correction.obs)?;
            let corrected = if correction.simulates_lead() {
                let (led, seen) = lead(t, &perceived, episode.in_flight())?
                    .ok_or_else(crate::probe::no_lead_simulator)?;
                correction.act_on(&mut episode, &led, &seen, controller, chart)
            } else {
                correction.act(&mut episode, &z, &perceived, controller, chart)?
            };
            Ok(corrected.command)
        })
        .collect()
}
