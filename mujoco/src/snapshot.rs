//! Exact save and restore of the physics state.

use crate::{Data, MjError, Result};

/// The full physics state of a [`Data`]: time, qpos, qvel, act, qacc_warmstart, ctrl, mocap
/// poses, qfrc_applied, xfrc_applied and userdata.
///
/// Restoring copies these few vectors, which costs microseconds rather than an `mj_copyData`
/// of megabytes, and stepping after a restore reproduces the original run bit for bit (the
/// solver warm start is part of the state). Derived quantities (poses, contacts) are stale
/// until the next `step` or `forward`.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    time: f64,
    /// Every vector, back to back, in the order of `fields`.
    values: Vec<f64>,
    sizes: [usize; 10],
}

/// Reads each state vector of `data` as a flat slice, in a fixed order.
fn fields(data: &Data) -> [&[f64]; 10] {
    [
        data.qpos(),
        data.qvel(),
        data.act(),
        data.qacc_warmstart(),
        data.ctrl(),
        data.mocap_pos().as_flattened(),
        data.mocap_quat().as_flattened(),
        data.qfrc_applied(),
        data.xfrc_applied().as_flattened(),
        data.userdata(),
    ]
}

impl Snapshot {
    /// Captures the state of `data`.
    pub fn capture(data: &Data) -> Snapshot {
        let fields = fields(data);
        let sizes = fields.map(<[f64]>::len);
        let mut values = Vec::with_capacity(sizes.iter().sum());
        for f in fields {
            values.extend_from_slice(f);
        }
        Snapshot {
            time: data.time(),
            values,
            sizes,
        }
    }

    /// Writes the captured state into `data`, which must belong to a model of the same sizes.
    /// Clears a failure from an earlier call.
    pub fn restore(&self, data: &mut Data) -> Result<()> {
        let sizes = fields(data).map(<[f64]>::len);
        if sizes != self.sizes {
            return Err(MjError::SizeMismatch {
                what: "snapshot state length",
                expected: self.sizes.iter().sum(),
                actual: sizes.iter().sum(),
            });
        }
        let mut rest = self.values.as_slice();
        let mut take = |n: usize| {
            let (head, tail) = rest.split_at(n);
            rest = tail;
            head
        };
        let s = &self.sizes;
        data.qpos_mut().copy_from_slice(take(s[0]));
        data.qvel_mut().copy_from_slice(take(s[1]));
        data.act_mut().copy_from_slice(take(s[2]));
        data.qacc_warmstart_mut().copy_from_slice(take(s[3]));
        data.ctrl_mut().copy_from_slice(take(s[4]));
        data.mocap_pos_mut()
            .as_flattened_mut()
            .copy_from_slice(take(s[5]));
        data.mocap_quat_mut()
            .as_flattened_mut()
            .copy_from_slice(take(s[6]));
        data.qfrc_applied_mut().copy_from_slice(take(s[7]));
        data.xfrc_applied_mut()
            .as_flattened_mut()
            .copy_from_slice(take(s[8]));
        data.userdata_mut().copy_from_slice(take(s[9]));
        data.set_time(self.time);
        // A failed call may have left MuJoCo's scratch stack marked in use; between calls it is
        // always empty.
        data.raw_mut().pstack = 0;
        for w in data.raw_mut().warning.iter_mut() {
            w.number = 0;
        }
        data.clear_poison();
        Ok(())
    }

    /// Simulation time at capture.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The captured qpos.
    pub fn qpos(&self) -> &[f64] {
        &self.values[..self.sizes[0]]
    }
}
