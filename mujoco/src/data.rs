//! One simulation state on a model: stepping with errors instead of exits, and array views.

use std::ptr::NonNull;
use std::sync::Arc;

use mujoco_sys as sys;

use crate::ids::{BodyId, GeomId, SiteId};
use crate::model::{slice, slice_mut};
use crate::runtime::check;
use crate::{MjError, Model, Result};

/// Names of MuJoCo's warning counters (`mjtWarning`), in order.
const WARNING_NAMES: [&str; sys::mjtWarning__mjNWARNING as usize] = [
    "inertia matrix is too close to singular (mjWARN_INERTIA)",
    "contact buffer full: raise <size nconmax> (mjWARN_CONTACTFULL)",
    "constraint buffer full: raise <size njmax> (mjWARN_CNSTRFULL)",
    "visual geom buffer full (mjWARN_VGEOMFULL)",
    "bad qpos: NaN or huge value, MuJoCo reset the data (mjWARN_BADQPOS)",
    "bad qvel: NaN or huge value, MuJoCo reset the data (mjWARN_BADQVEL)",
    "bad qacc: NaN or huge value, MuJoCo reset the data (mjWARN_BADQACC)",
    "bad ctrl: NaN or huge value (mjWARN_BADCTRL)",
];

/// The simulation state of one [`Model`], with the derived quantities of the last step.
///
/// `Send` so that each thread can own its own; not `Sync`, because MuJoCo uses the data's
/// scratch stack even in calls that look read-only.
#[derive(Debug)]
pub struct Data {
    ptr: NonNull<sys::mjData>,
    model: Arc<Model>,
    /// Set when a call failed; the state is undefined until `reset` or a snapshot restore.
    poisoned: Option<String>,
    /// Scratch copies of the state `forward` must not change.
    saved: ForwardScratch,
}

/// What [`Data::forward`] saves and puts back.
#[derive(Debug, Default)]
struct ForwardScratch {
    warmstart: Vec<f64>,
    qpos: Vec<f64>,
}

// SAFETY: an mjData is a heap block used only through `&mut Data` (or `&Data` on the owning
// thread); moving it to another thread moves sole access with it. The model it points to is
// kept alive by the `Arc` and is `Sync`.
unsafe impl Send for Data {}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: allocated by mj_makeData and freed exactly once.
        unsafe { sys::mj_deleteData(self.ptr.as_ptr()) };
    }
}

/// One active contact, as MuJoCo reports it after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Index into the contact list, for [`Data::contact_force`].
    pub index: usize,
    pub geom1: GeomId,
    pub geom2: GeomId,
    /// Signed distance (negative is penetration).
    pub dist: f64,
    pub pos: [f64; 3],
    /// Contact frame, rows: normal first (pointing from geom1 to geom2).
    pub frame: [f64; 9],
}

/// Read-write array views sized from the model: `name()` reads, `name_mut()` writes.
macro_rules! data_arrays {
    ($($(#[$doc:meta])* $name:ident, $name_mut:ident: $field:ident, $rows:ident, $ty:ty;)*) => {
        $(
            $(#[$doc])*
            pub fn $name(&self) -> &[$ty] {
                let rows = self.model.raw().$rows as usize;
                // SAFETY: mj_makeData allocates `$field` with `$rows` rows of this width;
                // `&self` keeps it alive and no `&mut` to it can coexist.
                unsafe { slice(self.raw().$field as *const $ty, rows) }
            }

            $(#[$doc])*
            pub fn $name_mut(&mut self) -> &mut [$ty] {
                let rows = self.model.raw().$rows as usize;
                // SAFETY: as above, and `&mut self` makes this the only reference.
                unsafe { slice_mut(self.raw().$field as *mut $ty, rows) }
            }
        )*
    };
}

/// Read-only array views of derived quantities, which the next step overwrites anyway.
macro_rules! data_arrays_ro {
    ($($(#[$doc:meta])* $name:ident: $field:ident, $rows:ident, $ty:ty;)*) => {
        $(
            $(#[$doc])*
            pub fn $name(&self) -> &[$ty] {
                let rows = self.model.raw().$rows as usize;
                // SAFETY: mj_makeData allocates `$field` with `$rows` rows of this width;
                // `&self` keeps it alive and no `&mut` to it can coexist.
                unsafe { slice(self.raw().$field as *const $ty, rows) }
            }
        )*
    };
}

impl Data {
    /// A fresh state at the model's default configuration.
    pub fn new(model: Arc<Model>) -> Result<Data> {
        let mut out: *mut sys::mjData = std::ptr::null_mut();
        // SAFETY: valid model; the guard traps allocation errors.
        check("mj_makeData", unsafe {
            sys::csa_mj_makeData(model.as_ptr(), &mut out)
        })?;
        let ptr = NonNull::new(out).ok_or(MjError::Mujoco {
            call: "mj_makeData",
            message: "returned null: the model's buffers are too large".into(),
        })?;
        let saved = ForwardScratch {
            warmstart: vec![0.0; model.nv()],
            qpos: vec![0.0; model.nq()],
        };
        Ok(Data {
            ptr,
            model,
            poisoned: None,
            saved,
        })
    }

    /// The model this state belongs to.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub(crate) fn raw(&self) -> &sys::mjData {
        // SAFETY: valid for the data's lifetime.
        unsafe { self.ptr.as_ref() }
    }

    pub(crate) fn raw_mut(&mut self) -> &mut sys::mjData {
        // SAFETY: valid for the data's lifetime; `&mut self` is unique.
        unsafe { self.ptr.as_mut() }
    }

    pub(crate) fn as_mut_ptr(&self) -> *mut sys::mjData {
        self.ptr.as_ptr()
    }

    pub(crate) fn clear_poison(&mut self) {
        self.poisoned = None;
    }

    fn ensure_usable(&self) -> Result<()> {
        match &self.poisoned {
            Some(reason) => Err(MjError::Poisoned {
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }

    fn warning_counts(&self) -> [i32; sys::mjtWarning__mjNWARNING as usize] {
        std::array::from_fn(|i| self.raw().warning[i].number)
    }

    /// Runs one guarded MuJoCo call and turns a raised error, a new warning or a non-finite
    /// state into an error that poisons this data.
    fn run(
        &mut self,
        call: &'static str,
        f: unsafe extern "C" fn(*const sys::mjModel, *mut sys::mjData) -> i32,
    ) -> Result<()> {
        self.ensure_usable()?;
        // MuJoCo zeroes every counter when it resets a diverged state and then sets the bad
        // one to 1, so a rise is only visible from zero: start each call there.
        for w in self.raw_mut().warning.iter_mut() {
            w.number = 0;
        }
        let before = self.warning_counts();
        // SAFETY: the model and data are valid and belong together (`Data::new`); the guard
        // returns non-zero instead of letting mju_error exit.
        let rc = unsafe { f(self.model.as_ptr(), self.ptr.as_ptr()) };
        let result = check(call, rc).and_then(|()| self.check_divergence(&before));
        if let Err(err) = &result {
            self.poisoned = Some(err.to_string());
        }
        result
    }

    fn check_divergence(&self, before: &[i32; sys::mjtWarning__mjNWARNING as usize]) -> Result<()> {
        let after = self.warning_counts();
        if let Some(i) = (0..after.len()).find(|&i| after[i] > before[i]) {
            return Err(MjError::Divergence {
                time: self.time(),
                reason: WARNING_NAMES[i].to_string(),
            });
        }
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        if !(finite(self.qpos()) && finite(self.qvel()) && finite(self.qacc())) {
            return Err(MjError::Divergence {
                time: self.time(),
                reason: "non-finite qpos, qvel or qacc".into(),
            });
        }
        Ok(())
    }

    /// Advances the simulation by one timestep.
    pub fn step(&mut self) -> Result<()> {
        self.run("mj_step", sys::csa_mj_step)
    }

    /// The first half of a step (positions, velocities, forces up to actuation). Set inputs
    /// that depend on them, such as gravity compensation in `qfrc_applied`, then call
    /// [`Data::step2`].
    pub fn step1(&mut self) -> Result<()> {
        self.run("mj_step1", sys::csa_mj_step1)
    }

    /// The second half of a step, after [`Data::step1`].
    pub fn step2(&mut self) -> Result<()> {
        self.run("mj_step2", sys::csa_mj_step2)
    }

    /// Recomputes every derived quantity (poses, contacts, sensors) for the current state
    /// without advancing time. `qacc_warmstart` and `qpos` are preserved, so calling it never
    /// changes a later trajectory: `mj_forward` rewrites the warm start, and it normalizes
    /// free-joint quaternions in `qpos` in place, which can move an already normalized one by
    /// an ulp (measured: a restored StackCube state diverged from its replay at the first step).
    pub fn forward(&mut self) -> Result<()> {
        let mut saved = std::mem::take(&mut self.saved);
        saved.warmstart.copy_from_slice(self.qacc_warmstart());
        saved.qpos.copy_from_slice(self.qpos());
        let result = self.run("mj_forward", sys::csa_mj_forward);
        self.qacc_warmstart_mut().copy_from_slice(&saved.warmstart);
        self.qpos_mut().copy_from_slice(&saved.qpos);
        self.saved = saved;
        result
    }

    /// Resets to the model's default state (qpos0, zero velocity) and clears a failure.
    pub fn reset(&mut self) -> Result<()> {
        // SAFETY: model and data belong together; the guard traps errors.
        let rc = unsafe { sys::csa_mj_resetData(self.model.as_ptr(), self.ptr.as_ptr()) };
        check("mj_resetData", rc)?;
        self.poisoned = None;
        Ok(())
    }

    /// Copies every buffer of `other` into this data with `mj_copyData`: the full, slow copy
    /// (megabytes) that [`crate::Snapshot`] avoids. Both must belong to models of equal sizes.
    pub fn copy_from(&mut self, other: &Data) -> Result<()> {
        let (a, b) = (self.raw(), other.raw());
        if (a.nbuffer, a.nstack) != (b.nbuffer, b.nstack) {
            return Err(MjError::SizeMismatch {
                what: "mjData buffer size",
                expected: a.nbuffer as usize,
                actual: b.nbuffer as usize,
            });
        }
        // SAFETY: sizes checked above (MuJoCo would raise otherwise, and the guard catches
        // that too); `other` is not aliased by `self` because `&mut self` is unique.
        let rc = unsafe {
            sys::csa_mj_copyData(self.ptr.as_ptr(), self.model.as_ptr(), other.ptr.as_ptr())
        };
        check("mj_copyData", rc)?;
        self.poisoned = other.poisoned.clone();
        Ok(())
    }

    /// Whether an earlier call failed and the state needs a reset or restore.
    pub fn is_poisoned(&self) -> bool {
        self.poisoned.is_some()
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.raw().time
    }

    pub fn set_time(&mut self, time: f64) {
        self.raw_mut().time = time;
    }

    /// How many contacts the last step found.
    pub fn ncon(&self) -> usize {
        self.raw().ncon as usize
    }

    /// The active contacts of the last step or forward.
    pub fn contacts(&self) -> impl Iterator<Item = Contact> + '_ {
        let d = self.raw();
        // SAFETY: `contact` has nconmax entries of which the first `ncon` are valid.
        let raw = unsafe { slice(d.contact as *const sys::mjContact, d.ncon as usize) };
        raw.iter().enumerate().map(|(index, c)| Contact {
            index,
            geom1: GeomId(c.geom1 as usize),
            geom2: GeomId(c.geom2 as usize),
            dist: c.dist,
            pos: c.pos,
            frame: c.frame,
        })
    }

    /// The 6-D force (normal, two tangential, three torques) of contact `index`, in the
    /// contact frame. Panics if `index >= ncon`.
    pub fn contact_force(&self, index: usize) -> [f64; 6] {
        assert!(
            index < self.ncon(),
            "contact index {index} out of range (ncon = {})",
            self.ncon()
        );
        let mut out = [0.0; 6];
        // SAFETY: index checked above; mj_contactForce only reads the data.
        unsafe {
            sys::mj_contactForce(
                self.model.as_ptr(),
                self.ptr.as_ptr(),
                index as i32,
                out.as_mut_ptr(),
            )
        };
        out
    }

    /// Translational and rotational Jacobians (3 × nv each, row-major) of a site, written into
    /// the given buffers (each resized to 3·nv).
    pub fn jac_site(&self, site: SiteId, jacp: &mut Vec<f64>, jacr: &mut Vec<f64>) {
        let n = 3 * self.model.nv();
        jacp.resize(n, 0.0);
        jacr.resize(n, 0.0);
        assert!(site.0 < self.model.nsite(), "site id out of range");
        // SAFETY: buffers hold 3·nv numbers; the site id is in range; mj_jacSite reads only
        // the model and the data's kinematics.
        unsafe {
            sys::mj_jacSite(
                self.model.as_ptr(),
                self.ptr.as_ptr(),
                jacp.as_mut_ptr(),
                jacr.as_mut_ptr(),
                site.0 as i32,
            )
        };
    }

    /// The dense joint-space inertia matrix (nv × nv, row-major) of the last `step1` or
    /// `forward`, written into `out` (resized to nv²).
    pub fn full_inertia(&self, out: &mut Vec<f64>) {
        let nv = self.model.nv();
        out.resize(nv * nv, 0.0);
        // SAFETY: `out` holds nv² numbers and `qM` holds the model's nM entries; mj_fullM only
        // reads the model's sparsity structure and cannot raise.
        unsafe { sys::mj_fullM(self.model.as_ptr(), out.as_mut_ptr(), self.raw().qM) };
    }

    /// World position of a body's frame.
    pub fn body_pos(&self, body: BodyId) -> [f64; 3] {
        self.xpos()[body.0]
    }

    /// World orientation (wxyz) of a body's frame.
    pub fn body_quat(&self, body: BodyId) -> [f64; 4] {
        self.xquat()[body.0]
    }

    /// World position of a site.
    pub fn site_pos(&self, site: SiteId) -> [f64; 3] {
        self.site_xpos()[site.0]
    }

    data_arrays! {
        /// Generalized positions.
        qpos, qpos_mut: qpos, nq, f64;
        /// Generalized velocities.
        qvel, qvel_mut: qvel, nv, f64;
        /// Actuator activations.
        act, act_mut: act, na, f64;
        /// Controls.
        ctrl, ctrl_mut: ctrl, nu, f64;
        /// Warm start of the constraint solver (part of the state for exact replay).
        qacc_warmstart, qacc_warmstart_mut: qacc_warmstart, nv, f64;
        /// Generalized forces applied by the user.
        qfrc_applied, qfrc_applied_mut: qfrc_applied, nv, f64;
        /// Cartesian forces and torques applied to bodies.
        xfrc_applied, xfrc_applied_mut: xfrc_applied, nbody, [f64; 6];
        /// Mocap body positions.
        mocap_pos, mocap_pos_mut: mocap_pos, nmocap, [f64; 3];
        /// Mocap body orientations.
        mocap_quat, mocap_quat_mut: mocap_quat, nmocap, [f64; 4];
        /// User data.
        userdata, userdata_mut: userdata, nuserdata, f64;
    }

    data_arrays_ro! {
        /// Generalized accelerations.
        qacc: qacc, nv, f64;
        /// Coriolis, centrifugal and gravity forces (`c(q, v)`).
        qfrc_bias: qfrc_bias, nv, f64;
        /// Actuator forces in joint space.
        qfrc_actuator: qfrc_actuator, nv, f64;
        /// Actuator forces.
        actuator_force: actuator_force, nu, f64;
        /// Sensor readings.
        sensordata: sensordata, nsensordata, f64;
        /// Body frame positions.
        xpos: xpos, nbody, [f64; 3];
        /// Body frame orientations (wxyz).
        xquat: xquat, nbody, [f64; 4];
        /// Body frame orientations as row-major 3×3 matrices.
        xmat: xmat, nbody, [f64; 9];
        /// Body centre-of-mass positions.
        xipos: xipos, nbody, [f64; 3];
        /// Geom positions.
        geom_xpos: geom_xpos, ngeom, [f64; 3];
        /// Geom orientations.
        geom_xmat: geom_xmat, ngeom, [f64; 9];
        /// Site positions.
        site_xpos: site_xpos, nsite, [f64; 3];
        /// Site orientations.
        site_xmat: site_xmat, nsite, [f64; 9];
        /// Camera positions.
        cam_xpos: cam_xpos, ncam, [f64; 3];
        /// Camera orientations (columns: camera x, y, z axes in world; it looks along −z).
        cam_xmat: cam_xmat, ncam, [f64; 9];
        /// World position of each joint's anchor.
        xanchor: xanchor, njnt, [f64; 3];
        /// World direction of each joint's axis.
        xaxis: xaxis, njnt, [f64; 3];
        /// Centre of mass of the subtree rooted at each body.
        subtree_com: subtree_com, nbody, [f64; 3];
    }
}
