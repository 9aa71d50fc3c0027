//! The probe rules every kind built on the residual probes checks: its controller and
//! command space, and probe settings that give probe states.

use csa_core::{DynamicsCoords, Factor, Mask};
use tasks::ControlMode;

use super::Protocol;
use super::pipeline::settings;
use crate::EvalError;
use crate::deploy::CommandSpace;

/// The rules of every kind built on the residual probes: all three factors shifted, the
/// `pd_ee_delta_pose` controller, and probe settings (in the config's `table`) that give
/// probe states.
pub(super) fn validate_probes(protocol: &Protocol, table: &str) -> Result<(), EvalError> {
    if protocol.common.controller != ControlMode::PdEeDeltaPose {
        return Err(protocol.bad(
            "controller",
            "the state protocols remap TCP translations, so they need pd_ee_delta_pose",
        ));
    }
    validate_probes_in(protocol, table)
}

/// Why a protocol's dynamics `z` is the joint state, for the errors that follow from it.
fn joint_state_reason(protocol: &Protocol, table: &str) -> String {
    match CommandSpace::of(protocol.common.controller, DynamicsCoords::Command) {
        CommandSpace::Joint => format!("{} (joint-space commands)", protocol.common.controller),
        _ => format!("{table}.dynamics_coords = \"drive\" (the joint state)"),
    }
}

/// [`validate_probes`] for a kind whose operators work in whichever space its controller
/// commands ([`CommandSpace::of`]; the peg kind): the policy remap must cover that space's
/// arm entries; the joint space and the drive's coordinates (`dynamics_coords = "drive"`,
/// for `pd_ee_delta_pose` only) have no delay, configured or estimated, unless the lead is
/// the simulator (their `z` is the joint state, over which no lead model is fitted, and a
/// delay needs a lead); and each command sequence
/// is long enough to fit the remap at every lag the delay estimate tries.
pub(super) fn validate_probes_in(protocol: &Protocol, table: &str) -> Result<(), EvalError> {
    let c = settings(protocol);
    if c.dynamics_coords == DynamicsCoords::Drive
        && protocol.common.controller != ControlMode::PdEeDeltaPose
    {
        return Err(protocol.bad(
            &format!("{table}.dynamics_coords"),
            format!(
                "\"drive\" needs pd_ee_delta_pose commands: {} commands are the drive's \
                 setpoints already, so the dynamics works in them as it is",
                protocol.common.controller
            ),
        ));
    }
    let space = CommandSpace::of(protocol.common.controller, c.dynamics_coords);
    let turns_frame = protocol
        .spec
        .policy
        .as_ref()
        .is_some_and(|p| p.turns_frame());
    if turns_frame && protocol.common.controller != ControlMode::PdEeDeltaPose {
        return Err(protocol.bad(
            "shift.policy.frame",
            format!(
                "a TCP frame turns the TCP translation of pd_ee_delta_pose commands; {} \
                 commands have none",
                protocol.common.controller
            ),
        ));
    }
    if c.identify.command_frame && !protocol.factors().factors().contains(&Factor::Frame) {
        return Err(protocol.bad(
            &format!("{table}.identify.command_frame"),
            "the frame class fits the frame family's weight on its own single, so it needs \
             \"policy.frame\" among the factors (and shift.policy.frame = \"tcp\")",
        ));
    }
    let delayed = protocol
        .spec
        .dynamics
        .as_ref()
        .is_some_and(|d| d.delay.is_some());
    if c.identify.direct_lead && !delayed {
        return Err(protocol.bad(
            &format!("{table}.identify.direct_lead"),
            "the direct lead predicts through the commands a delay keeps in flight, so it \
             needs shift.dynamics.delay",
        ));
    }
    if c.identify.simulator_lead && !delayed {
        return Err(protocol.bad(
            &format!("{table}.identify.simulator_lead"),
            "the simulator lead steps the source simulator through the commands a delay \
             keeps in flight, so it needs shift.dynamics.delay",
        ));
    }
    if c.identify.simulator_lead && c.identify.direct_lead {
        return Err(protocol.bad(
            &format!("{table}.identify.simulator_lead"),
            "the lead is either the source simulator or a fitted direct model: set one of \
             simulator_lead and direct_lead, not both",
        ));
    }
    let horizons = &c.identify.horizons;
    if horizons.is_empty() || horizons.contains(&0) {
        return Err(protocol.bad(
            &format!("{table}.identify.horizons"),
            format!(
                "a horizon is the steps a correction plans ahead, at least 1 (1 is the one-step \
                 operator); got {horizons:?}"
            ),
        ));
    }
    if horizons.as_slice() != [1] {
        if delayed {
            return Err(protocol.bad(
                &format!("{table}.identify.horizons"),
                "a horizon correction with a delay lead is not built (its plan would start at \
                 the led state, which its tracking probes do not lead): list only 1, or drop \
                 shift.dynamics.delay",
            ));
        }
        let longest = horizons.iter().copied().max().unwrap_or(1);
        if longest > crate::deploy::TRACKED_COMMANDS {
            return Err(protocol.bad(
                &format!("{table}.identify.horizons"),
                format!(
                    "a horizon is chosen on tracking probes as long as the longest candidate, \
                     and the probes keep {} of the source's commands after each state; got {longest}",
                    crate::deploy::TRACKED_COMMANDS
                ),
            ));
        }
        if space == CommandSpace::Joint {
            return Err(protocol.bad(
                &format!("{table}.identify.horizons"),
                format!(
                    "a horizon correction plans within the command's bound, and {} commands \
                     have none it knows (a pd_joint_pos command is an absolute target): list \
                     only 1",
                    protocol.common.controller
                ),
            ));
        }
    }
    if let Some(policy) = &protocol.spec.policy {
        let dim = policy.dim();
        if dim != space.arm_dim() {
            let what = match space {
                CommandSpace::Tcp | CommandSpace::TcpDrive => "the TCP translation's 3 entries",
                CommandSpace::Joint => "the arm's 7 joint entries",
            };
            return Err(protocol.bad(
                "shift.policy",
                format!(
                    "the remap covers {dim} command entries, but {} commands remap {what}",
                    protocol.common.controller
                ),
            ));
        }
    }
    if turns_frame && c.identify.command_frame && !space.reads_frames() {
        return Err(protocol.bad(
            "shift.policy.frame",
            format!(
                "the frame class undoes a TCP frame at the TCP's rotation when each command is \
                 sent, which only the drive's coordinates carry exactly (their z holds the \
                 joints): set {table}.dynamics_coords = \"drive\""
            ),
        ));
    }
    let identify = &c.identify;
    // Outside the TCP space `z` is the joint state, which no lead model is fitted over; the
    // simulator lead steps the commands themselves, so it leads there as well.
    if space != CommandSpace::Tcp && !identify.simulator_lead {
        let delayed = protocol
            .spec
            .dynamics
            .as_ref()
            .and_then(|d| d.delay.as_ref())
            .is_some_and(|delay| delay.bounds().1 > 0);
        if delayed {
            return Err(protocol.bad(
                "shift.dynamics.delay",
                format!(
                    "a fitted delay lead needs a model of the TCP state, and {} has none: \
                     set {table}.identify.simulator_lead = true",
                    joint_state_reason(protocol, table)
                ),
            ));
        }
        // A delay estimated where none is configured would fit a lead model too; and 7
        // remap entries leave few sequence steps per candidate lag for the estimate to
        // tell them apart.
        if identify.max_delay != 0 {
            return Err(protocol.bad(
                &format!("{table}.identify.max_delay"),
                format!(
                    "must be 0 because {} has no fitted delay lead, so no delay may be \
                     estimated either (it is {}; or set {table}.identify.simulator_lead = true)",
                    joint_state_reason(protocol, table),
                    identify.max_delay
                ),
            ));
        }
    }
    // The actuator class's curves live on the normalized command range [-1, 1], which only
    // the delta controllers' commands are in; and a curve needs knots at both ends.
    if identify.actuator_knots > 0 {
        if identify.actuator_knots < 2 {
            return Err(protocol.bad(
                &format!("{table}.identify.actuator_knots"),
                "is 1, but a curve needs at least 2 knots (0 keeps the linear class alone)",
            ));
        }
        if space == CommandSpace::Joint {
            return Err(protocol.bad(
                &format!("{table}.identify.actuator_knots"),
                format!(
                    "the actuator curves span the normalized command range [-1, 1], and {} \
                     commands are not normalized",
                    protocol.common.controller
                ),
            ));
        }
    }
    if let Some(noise) = c.command_probe_noise
        && !(noise.is_finite() && noise > 0.0)
    {
        return Err(protocol.bad(
            &format!("{table}.command_probe_noise"),
            format!("must be a positive standard deviation, got {noise}"),
        ));
    }
    let needed = identify.max_delay + space.arm_dim() + 1;
    if identify.sequence_len < needed {
        return Err(protocol.bad(
            &format!("{table}.identify.sequence_len"),
            format!(
                "is {}, but fitting a {}-entry remap at every lag up to max_delay {} needs at \
                 least {needed} steps",
                identify.sequence_len,
                space.arm_dim(),
                identify.max_delay
            ),
        ));
    }
    if protocol.spec.mask() != Mask::ALL {
        return Err(protocol.bad(
            "shift",
            format!(
                "a residual protocol shifts all three factors, this one only {}",
                protocol.spec.mask()
            ),
        ));
    }
    for (field, value) in [
        (format!("{table}.probe_episodes"), c.probe_episodes),
        (format!("{table}.probe_every"), c.probe_every),
    ] {
        if value == 0 {
            return Err(protocol.bad(&field, "must be at least 1"));
        }
    }
    Ok(())
}
