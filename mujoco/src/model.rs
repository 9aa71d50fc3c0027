//! Loading MJCF, typed ids by name, and the parameters that dynamics shifts edit.

use std::ffi::{CStr, CString, c_int};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;

use mujoco_sys as sys;

use crate::ids::{ActuatorId, BodyId, CameraId, GeomId, JointId, SensorId, SiteId};
use crate::runtime::{check, ensure_init};
use crate::{MjError, Result};

const ERROR_LEN: usize = 1024;
/// The name under which `from_xml_str` models are compiled inside MuJoCo's virtual file system.
const VFS_NAME: &str = "model.xml";

/// A compiled MuJoCo model. Read-only while shared (`Arc<Model>`); edit parameters on an owned
/// copy from [`Model::try_clone`].
#[derive(Debug)]
pub struct Model {
    ptr: NonNull<sys::mjModel>,
    /// Where it came from, for error messages: a file path or `<string>`.
    origin: PathBuf,
    warning: Option<String>,
}

// SAFETY: an mjModel is a plain heap block that MuJoCo only reads during simulation and
// rendering; every mutation goes through `&mut Model`, so shared references never race.
unsafe impl Send for Model {}
// SAFETY: as above: `&Model` only permits reads, which MuJoCo documents as thread-safe.
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: the pointer came from mj_loadXML or mj_copyModel and is freed exactly once.
        unsafe { sys::mj_deleteModel(self.ptr.as_ptr()) };
    }
}

impl Clone for Model {
    /// Deep copy; panics only when MuJoCo cannot allocate the copy.
    fn clone(&self) -> Self {
        self.try_clone()
            .expect("mj_copyModel failed to allocate a model copy")
    }
}

/// Builds a slice over a MuJoCo array of `len` elements; empty arrays may be null pointers.
///
/// # Safety
/// `ptr` must point to `len` initialised `T`s that stay valid and unaliased by writes for `'a`.
pub(crate) unsafe fn slice<'a, T>(ptr: *const T, len: usize) -> &'a [T] {
    if len == 0 || ptr.is_null() {
        &[]
    } else {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
}

/// Mutable version of [`slice`].
///
/// # Safety
/// As for [`slice`], and no other reference to the array may exist for `'a`.
pub(crate) unsafe fn slice_mut<'a, T>(ptr: *mut T, len: usize) -> &'a mut [T] {
    if len == 0 || ptr.is_null() {
        &mut []
    } else {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts_mut(ptr, len) }
    }
}

/// Generates read and write accessors for model arrays of `rows × COLS` numbers.
macro_rules! model_arrays {
    ($($(#[$doc:meta])* $name:ident, $name_mut:ident: $field:ident, $rows:ident, $ty:ty;)*) => {
        $(
            $(#[$doc])*
            pub fn $name(&self) -> &[$ty] {
                let m = self.raw();
                // SAFETY: MuJoCo allocates `$field` with `$rows` rows of the element type's
                // width; `&self` keeps the model alive and unmodified for the borrow.
                unsafe { slice(m.$field as *const $ty, m.$rows as usize) }
            }

            $(#[$doc])*
            ///
            /// Editing needs an owned model: clone a shared one first.
            pub fn $name_mut(&mut self) -> &mut [$ty] {
                let m = self.raw();
                // SAFETY: as above, and `&mut self` makes this the only reference.
                unsafe { slice_mut(m.$field as *mut $ty, m.$rows as usize) }
            }
        )*
    };
}

/// Read-only accessors for model arrays whose entries MuJoCo uses as indices.
macro_rules! model_arrays_ro {
    ($($(#[$doc:meta])* $name:ident: $field:ident, $rows:ident, $ty:ty;)*) => {
        $(
            $(#[$doc])*
            pub fn $name(&self) -> &[$ty] {
                let m = self.raw();
                // SAFETY: MuJoCo allocates `$field` with `$rows` rows of the element type;
                // `&self` keeps the model alive and unmodified for the borrow.
                unsafe { slice(m.$field as *const $ty, m.$rows as usize) }
            }
        )*
    };
}

/// The `<option>` settings that decide a step's cost: timestep (s), constraint-solver
/// iterations and tolerance, and noslip iterations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    pub timestep: f64,
    pub iterations: usize,
    pub tolerance: f64,
    pub noslip_iterations: usize,
}

/// A camera's pinhole intrinsics at a given image size (MuJoCo cameras have square pixels and
/// a vertical field of view).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsics {
    pub width: usize,
    pub height: usize,
    /// Vertical field of view in degrees.
    pub fovy_deg: f64,
    /// Focal length in pixels (the same on both axes).
    pub focal_px: f64,
    /// Principal point in pixels, from the top-left corner.
    pub cx: f64,
    pub cy: f64,
}

impl Model {
    /// Loads and compiles an MJCF file. A compiler warning is kept in [`Model::compile_warning`].
    pub fn from_xml_file(path: impl AsRef<Path>) -> Result<Model> {
        ensure_init()?;
        let path = path.as_ref();
        let c_path = CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| MjError::NulByte { what: "model path" })?;
        Self::load(&c_path, std::ptr::null(), path.to_path_buf())
    }

    /// Compiles MJCF text. Relative `file=` references resolve against the working directory.
    pub fn from_xml_str(xml: &str) -> Result<Model> {
        ensure_init()?;
        let name = CString::new(VFS_NAME).expect("constant has no NUL");
        // The VFS holds its 2000-entry name table inline (about 2 MB), so it lives on the heap.
        let mut vfs: Box<std::mem::MaybeUninit<sys::mjVFS>> = Box::new_uninit();
        // SAFETY: mj_defaultVFS initialises every field of the struct it is given.
        unsafe { sys::mj_defaultVFS(vfs.as_mut_ptr()) };
        // SAFETY: initialised just above.
        let mut vfs = unsafe { vfs.assume_init() };
        let bytes = xml.as_bytes();
        if bytes.is_empty() {
            // mj_makeEmptyFileVFS raises on a zero-size file.
            return Err(MjError::Load {
                file: "<string>".into(),
                message: "the MJCF string is empty".into(),
            });
        }
        let size = c_int::try_from(bytes.len()).map_err(|_| MjError::SizeMismatch {
            what: "MJCF string length",
            expected: i32::MAX as usize,
            actual: bytes.len(),
        })?;
        let mut rc = 0;
        // SAFETY: `vfs` is initialised; the name is a valid C string; the guard traps an
        // allocation error.
        check("mj_makeEmptyFileVFS", unsafe {
            sys::csa_mj_makeEmptyFileVFS(&mut *vfs, name.as_ptr(), size, &mut rc)
        })?;
        if rc != 0 {
            return Err(MjError::Load {
                file: "<string>".into(),
                message: format!("mj_makeEmptyFileVFS returned {rc}"),
            });
        }
        // SAFETY: the file just added is the last one and has `size` bytes of storage.
        unsafe {
            let index = (vfs.nfile - 1) as usize;
            std::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                vfs.filedata[index] as *mut u8,
                bytes.len(),
            );
        }
        let model = Self::load(&name, &*vfs, "<string>".into());
        // SAFETY: frees the file buffers the VFS allocated; the model holds its own copy.
        unsafe { sys::mj_deleteVFS(&mut *vfs) };
        model
    }

    fn load(name: &CStr, vfs: *const sys::mjVFS, origin: PathBuf) -> Result<Model> {
        // The XML parser and compiler go through one process-wide user model: one load at a
        // time, whichever thread asks (a poisoned lock only means another load panicked).
        static LOAD: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _one_at_a_time = LOAD
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut error = vec![0 as std::ffi::c_char; ERROR_LEN];
        let mut out: *mut sys::mjModel = std::ptr::null_mut();
        // SAFETY: valid C string, a null or initialised VFS, and an error buffer of the size
        // passed. The guard returns non-zero if MuJoCo raised instead of returning.
        let rc = unsafe {
            sys::csa_mj_loadXML(
                name.as_ptr(),
                vfs,
                error.as_mut_ptr(),
                ERROR_LEN as c_int,
                &mut out,
            )
        };
        // SAFETY: MuJoCo NUL-terminates what it writes, and the buffer started zeroed.
        let text = unsafe { CStr::from_ptr(error.as_ptr()) }
            .to_string_lossy()
            .trim()
            .to_string();
        check("mj_loadXML", rc).map_err(|err| MjError::Load {
            file: origin.clone(),
            message: err.to_string(),
        })?;
        // 2.2.2 returns a model *and* writes a compiler warning into the buffer: success is
        // decided by the pointer alone.
        match NonNull::new(out) {
            Some(ptr) => Ok(Model {
                ptr,
                origin,
                warning: (!text.is_empty()).then_some(text),
            }),
            None => Err(MjError::Load {
                file: origin,
                message: if text.is_empty() {
                    "unknown error".into()
                } else {
                    text
                },
            }),
        }
    }

    /// A deep copy whose parameters can be edited without touching this model.
    pub fn try_clone(&self) -> Result<Model> {
        let mut out: *mut sys::mjModel = std::ptr::null_mut();
        // SAFETY: the source model is valid; the guard traps an allocation error.
        let rc = unsafe { sys::csa_mj_copyModel(self.ptr.as_ptr(), &mut out) };
        check("mj_copyModel", rc)?;
        let ptr = NonNull::new(out).ok_or(MjError::Mujoco {
            call: "mj_copyModel",
            message: "returned null".into(),
        })?;
        Ok(Model {
            ptr,
            origin: self.origin.clone(),
            warning: self.warning.clone(),
        })
    }

    /// The compiler warning MuJoCo reported while loading, if any.
    pub fn compile_warning(&self) -> Option<&str> {
        self.warning.as_deref()
    }

    /// The file the model came from, or `<string>`.
    pub fn origin(&self) -> &Path {
        &self.origin
    }

    pub(crate) fn raw(&self) -> &sys::mjModel {
        // SAFETY: the pointer is valid for the model's lifetime.
        unsafe { self.ptr.as_ref() }
    }

    pub(crate) fn as_ptr(&self) -> *const sys::mjModel {
        self.ptr.as_ptr()
    }

    pub(crate) fn as_mut_ptr(&mut self) -> *mut sys::mjModel {
        self.ptr.as_ptr()
    }

    fn id(&self, obj: sys::mjtObj, kind: &'static str, name: &str, count: i32) -> Result<usize> {
        let unknown = || MjError::UnknownName {
            kind,
            name: name.to_string(),
            model: self.origin.display().to_string(),
        };
        let c_name = CString::new(name).map_err(|_| unknown())?;
        // SAFETY: valid model and C string; mj_name2id only reads.
        let id = unsafe { sys::mj_name2id(self.as_ptr(), obj as c_int, c_name.as_ptr()) };
        if id < 0 || id >= count {
            Err(unknown())
        } else {
            Ok(id as usize)
        }
    }

    /// The name of object `index` of a kind, or `None` if it is unnamed or out of range.
    fn name(&self, obj: sys::mjtObj, index: usize) -> Option<String> {
        let index = c_int::try_from(index).ok()?;
        // SAFETY: mj_id2name returns null for out-of-range ids and a pointer into the model's
        // name table otherwise.
        let ptr = unsafe { sys::mj_id2name(self.as_ptr(), obj as c_int, index) };
        if ptr.is_null() {
            return None;
        }
        // SAFETY: the name table holds NUL-terminated strings living as long as the model.
        let name = unsafe { CStr::from_ptr(ptr) }
            .to_string_lossy()
            .into_owned();
        (!name.is_empty()).then_some(name)
    }

    pub fn body_id(&self, name: &str) -> Result<BodyId> {
        self.id(BodyId::OBJ, BodyId::KIND, name, self.raw().nbody)
            .map(BodyId)
    }
    pub fn joint_id(&self, name: &str) -> Result<JointId> {
        self.id(JointId::OBJ, JointId::KIND, name, self.raw().njnt)
            .map(JointId)
    }
    pub fn geom_id(&self, name: &str) -> Result<GeomId> {
        self.id(GeomId::OBJ, GeomId::KIND, name, self.raw().ngeom)
            .map(GeomId)
    }
    pub fn site_id(&self, name: &str) -> Result<SiteId> {
        self.id(SiteId::OBJ, SiteId::KIND, name, self.raw().nsite)
            .map(SiteId)
    }
    pub fn camera_id(&self, name: &str) -> Result<CameraId> {
        self.id(CameraId::OBJ, CameraId::KIND, name, self.raw().ncam)
            .map(CameraId)
    }
    pub fn actuator_id(&self, name: &str) -> Result<ActuatorId> {
        self.id(ActuatorId::OBJ, ActuatorId::KIND, name, self.raw().nu)
            .map(ActuatorId)
    }
    pub fn sensor_id(&self, name: &str) -> Result<SensorId> {
        self.id(SensorId::OBJ, SensorId::KIND, name, self.raw().nsensor)
            .map(SensorId)
    }

    pub fn body_name(&self, id: BodyId) -> Option<String> {
        self.name(BodyId::OBJ, id.0)
    }
    pub fn geom_name(&self, id: GeomId) -> Option<String> {
        self.name(GeomId::OBJ, id.0)
    }
    pub fn joint_name(&self, id: JointId) -> Option<String> {
        self.name(JointId::OBJ, id.0)
    }

    /// Every geom id in model order.
    pub fn geoms(&self) -> impl Iterator<Item = GeomId> + use<> {
        (0..self.ngeom()).map(GeomId)
    }

    /// The body a geom belongs to.
    pub fn geom_body(&self, geom: GeomId) -> BodyId {
        BodyId(self.geom_bodyid()[geom.0] as usize)
    }

    /// The geoms of one body, in model order.
    pub fn body_geoms(&self, body: BodyId) -> Vec<GeomId> {
        self.geoms()
            .filter(|g| self.geom_body(*g) == body)
            .collect()
    }

    /// Index of a joint's first coordinate in `qpos`.
    pub fn joint_qpos_adr(&self, joint: JointId) -> usize {
        self.jnt_qposadr()[joint.0] as usize
    }

    /// Index of a joint's first degree of freedom in `qvel`.
    pub fn joint_dof_adr(&self, joint: JointId) -> usize {
        self.jnt_dofadr()[joint.0] as usize
    }

    /// Index of a sensor's first value in `sensordata`, and its dimension.
    pub fn sensor_range(&self, sensor: SensorId) -> std::ops::Range<usize> {
        let m = self.raw();
        let n = m.nsensor as usize;
        // SAFETY: both arrays have nsensor entries; indexing the slices bounds-checks ids
        // that came from another model.
        let (adr, dim) = unsafe {
            (
                slice(m.sensor_adr as *const i32, n),
                slice(m.sensor_dim as *const i32, n),
            )
        };
        adr[sensor.0] as usize..(adr[sensor.0] + dim[sensor.0]) as usize
    }

    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    pub fn na(&self) -> usize {
        self.raw().na as usize
    }
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    pub fn njnt(&self) -> usize {
        self.raw().njnt as usize
    }
    pub fn ngeom(&self) -> usize {
        self.raw().ngeom as usize
    }
    pub fn nsite(&self) -> usize {
        self.raw().nsite as usize
    }
    pub fn ncam(&self) -> usize {
        self.raw().ncam as usize
    }
    pub fn nmocap(&self) -> usize {
        self.raw().nmocap as usize
    }
    pub fn nuserdata(&self) -> usize {
        self.raw().nuserdata as usize
    }
    pub fn nsensordata(&self) -> usize {
        self.raw().nsensordata as usize
    }

    /// The physics timestep in seconds (`<option timestep>`).
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }

    /// The integration and constraint-solver settings of `<option>`.
    pub fn solver_options(&self) -> SolverOptions {
        let o = &self.raw().opt;
        SolverOptions {
            timestep: o.timestep,
            iterations: o.iterations as usize,
            tolerance: o.tolerance,
            noslip_iterations: o.noslip_iterations as usize,
        }
    }

    /// Changes the settings of `<option>` that [`SolverOptions`] holds, on an owned model
    /// (for measuring cheaper physics settings without editing the scene files).
    pub fn set_solver_options(&mut self, options: &SolverOptions) -> Result<()> {
        let to_int = |what: &'static str, n: usize| {
            i32::try_from(n).map_err(|_| MjError::SizeMismatch {
                what,
                expected: i32::MAX as usize,
                actual: n,
            })
        };
        let iterations = to_int("solver iterations", options.iterations)?;
        let noslip = to_int("noslip iterations", options.noslip_iterations)?;
        // SAFETY: `&mut self` is the only reference to this owned model.
        let o = unsafe { &mut (*self.ptr.as_ptr()).opt };
        o.timestep = options.timestep;
        o.iterations = iterations;
        o.tolerance = options.tolerance;
        o.noslip_iterations = noslip;
        Ok(())
    }

    /// Whether contacts use elliptic friction cones (`<option cone="elliptic">`); `false` is
    /// MuJoCo's default, pyramidal cones.
    pub fn elliptic_cones(&self) -> bool {
        self.raw().opt.cone == sys::mjtCone__mjCONE_ELLIPTIC as i32
    }

    /// Switches `<option cone>` between pyramidal (`false`) and elliptic (`true`) friction
    /// cones, on an owned model. MuJoCo reads the cone type at every step (no derived
    /// constants depend on it, so no [`Model::recompute_constants`] is needed).
    pub fn set_elliptic_cones(&mut self, elliptic: bool) {
        let cone = if elliptic {
            sys::mjtCone__mjCONE_ELLIPTIC
        } else {
            sys::mjtCone__mjCONE_PYRAMIDAL
        };
        // SAFETY: `&mut self` is the only reference to this owned model.
        unsafe { (*self.as_mut_ptr()).opt.cone = cone as i32 };
    }

    /// The ratio of frictional to normal constraint impedance (`<option impratio>`; MuJoCo's
    /// default is 1). MuJoCo documents it for elliptic friction cones; 2.2.2 applies it to
    /// pyramidal ones too (a pyramidal scene steps differently with another value).
    pub fn impratio(&self) -> f64 {
        self.raw().opt.impratio
    }

    /// Sets `<option impratio>` on an owned model: values above 1 make the frictional
    /// constraints stiffer than the normal one (less slip in a grasp). Read at every step.
    ///
    /// # Panics
    /// If `impratio` is not finite and positive.
    pub fn set_impratio(&mut self, impratio: f64) {
        assert!(
            impratio.is_finite() && impratio > 0.0,
            "impratio must be finite and positive, got {impratio}"
        );
        // SAFETY: `&mut self` is the only reference to this owned model.
        unsafe { (*self.as_mut_ptr()).opt.impratio = impratio };
    }

    /// The noslip solver's tolerance (`<option noslip_tolerance>`; MuJoCo's default 1e-6).
    pub fn noslip_tolerance(&self) -> f64 {
        self.raw().opt.noslip_tolerance
    }

    /// Sets `<option noslip_tolerance>` on an owned model: the noslip iterations
    /// ([`SolverOptions::noslip_iterations`]) stop early once the relative improvement falls
    /// below it. Read at every step.
    ///
    /// # Panics
    /// If `tolerance` is negative or not finite.
    pub fn set_noslip_tolerance(&mut self, tolerance: f64) {
        assert!(
            tolerance.is_finite() && tolerance >= 0.0,
            "noslip tolerance must be finite and non-negative, got {tolerance}"
        );
        // SAFETY: `&mut self` is the only reference to this owned model.
        unsafe { (*self.as_mut_ptr()).opt.noslip_tolerance = tolerance };
    }

    /// A geom's contact dimensionality (`condim`: 1 frictionless, 3 sliding friction, 4 adds
    /// torsional, 6 adds rolling friction).
    pub fn geom_condim(&self, geom: GeomId) -> usize {
        let m = self.raw();
        // SAFETY: `geom_condim` has ngeom entries; indexing the slice bounds-checks the id.
        let condim = unsafe { slice(m.geom_condim as *const i32, m.ngeom as usize) };
        condim[geom.0] as usize
    }

    /// Sets a geom's `condim` on an owned model. A contact takes the larger condim of its two
    /// geoms (of equal priority), and MuJoCo sizes each contact's constraint rows from it at
    /// every step, within the model's `njmax`; nothing derived needs recomputing.
    ///
    /// # Panics
    /// If `condim` is not 1, 3, 4 or 6 (the only values MuJoCo accepts), or the id is out of
    /// range.
    pub fn set_geom_condim(&mut self, geom: GeomId, condim: usize) {
        assert!(
            matches!(condim, 1 | 3 | 4 | 6),
            "condim must be 1, 3, 4 or 6, got {condim}"
        );
        let m = self.raw();
        // SAFETY: `geom_condim` has ngeom entries and `&mut self` makes this the only
        // reference; indexing the slice bounds-checks the id.
        let all = unsafe { slice_mut(m.geom_condim, m.ngeom as usize) };
        all[geom.0] = condim as i32;
    }

    /// A geom's contact `solref` (time constant and damping ratio, or with negative values
    /// stiffness and damping).
    pub fn geom_solref(&self, geom: GeomId) -> [f64; 2] {
        let m = self.raw();
        // SAFETY: `geom_solref` has ngeom rows of mjNREF = 2 numbers.
        let all = unsafe { slice(m.geom_solref as *const [f64; 2], m.ngeom as usize) };
        all[geom.0]
    }

    /// Sets a geom's contact `solref` on an owned model. A contact mixes its two geoms'
    /// values by their `solmix` weights ([`Model::geom_solmix`]; equal weights average them).
    /// MuJoCo reads it at every step and (with its default `refsafe` flag) raises a time
    /// constant below twice the timestep to that.
    ///
    /// # Panics
    /// If a value is not finite, or the id is out of range.
    pub fn set_geom_solref(&mut self, geom: GeomId, solref: [f64; 2]) {
        assert!(
            solref.iter().all(|v| v.is_finite()),
            "solref must be finite, got {solref:?}"
        );
        let m = self.raw();
        // SAFETY: as in `geom_solref`, and `&mut self` makes this the only reference.
        let all = unsafe { slice_mut(m.geom_solref as *mut [f64; 2], m.ngeom as usize) };
        all[geom.0] = solref;
    }

    /// A geom's contact `solimp` (d0, dwidth, width, midpoint, power).
    pub fn geom_solimp(&self, geom: GeomId) -> [f64; 5] {
        let m = self.raw();
        // SAFETY: `geom_solimp` has ngeom rows of mjNIMP = 5 numbers.
        let all = unsafe { slice(m.geom_solimp as *const [f64; 5], m.ngeom as usize) };
        all[geom.0]
    }

    /// Sets a geom's contact `solimp` on an owned model; mixed per contact like
    /// [`Model::set_geom_solref`], read at every step (MuJoCo clamps d0 and dwidth into
    /// (0, 1)).
    ///
    /// # Panics
    /// If a value is not finite, or the id is out of range.
    pub fn set_geom_solimp(&mut self, geom: GeomId, solimp: [f64; 5]) {
        assert!(
            solimp.iter().all(|v| v.is_finite()),
            "solimp must be finite, got {solimp:?}"
        );
        let m = self.raw();
        // SAFETY: as in `geom_solimp`, and `&mut self` makes this the only reference.
        let all = unsafe { slice_mut(m.geom_solimp as *mut [f64; 5], m.ngeom as usize) };
        all[geom.0] = solimp;
    }

    /// The gravity vector (`<option gravity>`, m/s²).
    pub fn gravity(&self) -> [f64; 3] {
        self.raw().opt.gravity
    }

    /// Whether joint `joint` is a slide joint (otherwise hinge, ball or free).
    pub fn joint_is_slide(&self, joint: JointId) -> bool {
        // SAFETY: `jnt_type` has njnt entries; the id came from this model.
        let kind = unsafe { *self.raw().jnt_type.add(joint.index()) };
        kind == sys::mjtJoint__mjJNT_SLIDE as i32
    }

    /// The offscreen framebuffer size that a renderer gets (`<visual><global offwidth offheight>`).
    pub fn offscreen_size(&self) -> (usize, usize) {
        let g = &self.raw().vis.global;
        (g.offwidth as usize, g.offheight as usize)
    }

    /// Near and far clipping distances in metres (`znear`, `zfar` times the model extent).
    pub fn clip_planes(&self) -> (f64, f64) {
        let m = self.raw();
        let extent = m.stat.extent;
        (
            f64::from(m.vis.map.znear) * extent,
            f64::from(m.vis.map.zfar) * extent,
        )
    }

    /// Pinhole intrinsics of a camera rendered at `width × height`.
    pub fn camera_intrinsics(
        &self,
        camera: CameraId,
        width: usize,
        height: usize,
    ) -> CameraIntrinsics {
        let fovy_deg = self.cam_fovy()[camera.0];
        let focal_px = 0.5 * height as f64 / (0.5 * fovy_deg.to_radians()).tan();
        CameraIntrinsics {
            width,
            height,
            fovy_deg,
            focal_px,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
        }
    }

    /// Recomputes the constants MuJoCo derives from the parameters (subtree masses, inverse
    /// weights, ...) after an edit such as a mass change.
    ///
    /// `mj_setConst` also recomputes the model's statistics from its geometry, and the
    /// extent scales the render clip planes ([`Model::clip_planes`]): the scene's own extent
    /// and centre (what its `<statistic>` set) are kept, so that an edited copy renders as
    /// the original does. The mean inertia, which the solver reads, is recomputed.
    pub fn recompute_constants(&mut self) -> Result<()> {
        let (extent, center) = (self.raw().stat.extent, self.raw().stat.center);
        self.set_constants()?;
        // SAFETY: `&mut self` is the only reference to the model.
        let stat = unsafe { &mut (*self.as_mut_ptr()).stat };
        stat.extent = extent;
        stat.center = center;
        Ok(())
    }

    fn set_constants(&mut self) -> Result<()> {
        let mut data: *mut sys::mjData = std::ptr::null_mut();
        // SAFETY: valid model; the guard traps allocation errors.
        check("mj_makeData", unsafe {
            sys::csa_mj_makeData(self.as_ptr(), &mut data)
        })?;
        if data.is_null() {
            return Err(MjError::Mujoco {
                call: "mj_makeData",
                message: "returned null".into(),
            });
        }
        // SAFETY: `&mut self` is the only reference to the model; `data` was made for it.
        let rc = unsafe { sys::csa_mj_setConst(self.as_mut_ptr(), data) };
        // SAFETY: `data` was allocated above and is freed once.
        unsafe { sys::mj_deleteData(data) };
        check("mj_setConst", rc)
    }

    model_arrays! {
        /// Body masses (kg), one per body.
        body_mass, body_mass_mut: body_mass, nbody, f64;
        /// Diagonal inertia in the body's inertial frame, one per body.
        body_inertia, body_inertia_mut: body_inertia, nbody, [f64; 3];
        /// Orientation (wxyz) of each body's inertial frame in the body frame: the compiler
        /// puts the principal axes there, sorted by moment, so an edit of `body_inertia`
        /// must say which axes it means.
        body_iquat, body_iquat_mut: body_iquat, nbody, [f64; 4];
        /// Sliding, torsional and rolling friction, one per geom.
        geom_friction, geom_friction_mut: geom_friction, ngeom, [f64; 3];
        /// Geom sizes, one per geom.
        geom_size, geom_size_mut: geom_size, ngeom, [f64; 3];
        /// Geom positions in their body's frame, one per geom.
        geom_pos, geom_pos_mut: geom_pos, ngeom, [f64; 3];
        /// Radius of each geom's bounding sphere, which the broad phase tests: the compiler
        /// sets it from the size, so a size edit must set it too.
        geom_rbound, geom_rbound_mut: geom_rbound, ngeom, f64;
        /// Each geom's weight when a contact mixes its two geoms' `solref` and `solimp`
        /// (geom 1's share is solmix1 / (solmix1 + solmix2); MuJoCo's default 1 averages).
        geom_solmix, geom_solmix_mut: geom_solmix, ngeom, f64;
        /// Geom colours, one per geom.
        geom_rgba, geom_rgba_mut: geom_rgba, ngeom, [f32; 4];
        /// Damping per degree of freedom.
        dof_damping, dof_damping_mut: dof_damping, nv, f64;
        /// Rotor armature (added inertia) per degree of freedom.
        dof_armature, dof_armature_mut: dof_armature, nv, f64;
        /// Actuator gain parameters (`mjNGAIN` = 10 per actuator).
        actuator_gainprm, actuator_gainprm_mut: actuator_gainprm, nu, [f64; 10];
        /// Actuator bias parameters (`mjNBIAS` = 10 per actuator).
        actuator_biasprm, actuator_biasprm_mut: actuator_biasprm, nu, [f64; 10];
        /// Actuator control ranges.
        actuator_ctrlrange, actuator_ctrlrange_mut: actuator_ctrlrange, nu, [f64; 2];
        /// Actuator force ranges.
        actuator_forcerange, actuator_forcerange_mut: actuator_forcerange, nu, [f64; 2];
        /// Joint limits.
        jnt_range, jnt_range_mut: jnt_range, njnt, [f64; 2];
        /// Default configuration.
        qpos0, qpos0_mut: qpos0, nq, f64;
        /// Camera vertical field of view in degrees.
        cam_fovy, cam_fovy_mut: cam_fovy, ncam, f64;
        /// Camera position in the parent body frame.
        cam_pos, cam_pos_mut: cam_pos, ncam, [f64; 3];
        /// Camera orientation in the parent body frame (wxyz).
        cam_quat, cam_quat_mut: cam_quat, ncam, [f64; 4];
        /// Body positions in the parent frame.
        body_pos, body_pos_mut: body_pos, nbody, [f64; 3];
    }

    model_arrays! {
        /// Geom group (0..5), used for visibility in rendering.
        geom_group, geom_group_mut: geom_group, ngeom, i32;
        /// Geom contact type bits.
        geom_contype, geom_contype_mut: geom_contype, ngeom, i32;
        /// Geom contact affinity bits.
        geom_conaffinity, geom_conaffinity_mut: geom_conaffinity, ngeom, i32;
    }

    // Index arrays are read-only: MuJoCo trusts them when it writes into its buffers.
    model_arrays_ro! {
        /// Body that owns each geom.
        geom_bodyid: geom_bodyid, ngeom, i32;
        /// Each body's mocap index, −1 for a body that is not a mocap body.
        body_mocapid: body_mocapid, nbody, i32;
        /// First `qpos` index of each joint.
        jnt_qposadr: jnt_qposadr, njnt, i32;
        /// First `qvel` index of each joint.
        jnt_dofadr: jnt_dofadr, njnt, i32;
        /// Parent of each body (0 for the world's children).
        body_parentid: body_parentid, nbody, i32;
        /// Body that owns each joint.
        jnt_bodyid: jnt_bodyid, njnt, i32;
    }

    model_arrays_ro! {
        /// Mass of the subtree rooted at each body (`mj_setConst` keeps it current).
        body_subtreemass: body_subtreemass, nbody, f64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = r#"<mujoco><worldbody>
        <geom name="floor" type="plane" size="1 1 0.1"/>
        <body pos="0 0 0.1"><freejoint/><geom name="box" type="box" size="0.02 0.02 0.02"/></body>
        </worldbody></mujoco>"#;

    #[test]
    fn contact_option_and_geom_setters_round_trip() {
        let mut m = Model::from_xml_str(XML).unwrap();
        assert!(!m.elliptic_cones());
        assert_eq!(m.impratio(), 1.0);
        assert_eq!(m.noslip_tolerance(), 1e-6);
        m.set_elliptic_cones(true);
        m.set_impratio(10.0);
        m.set_noslip_tolerance(1e-4);
        assert!(m.elliptic_cones());
        assert_eq!((m.impratio(), m.noslip_tolerance()), (10.0, 1e-4));
        m.set_elliptic_cones(false);
        assert!(!m.elliptic_cones());

        let g = m.geom_id("box").unwrap();
        assert_eq!(m.geom_condim(g), 3);
        assert_eq!(m.geom_solref(g), [0.02, 1.0]);
        m.set_geom_condim(g, 6);
        m.set_geom_solref(g, [0.03, 0.9]);
        m.set_geom_solimp(g, [0.99, 0.999, 0.001, 0.5, 2.0]);
        m.geom_solmix_mut()[g.0] = 10.0;
        assert_eq!(m.geom_condim(g), 6);
        assert_eq!(m.geom_solref(g), [0.03, 0.9]);
        assert_eq!(m.geom_solimp(g), [0.99, 0.999, 0.001, 0.5, 2.0]);
        assert_eq!(m.geom_solmix()[g.0], 10.0);
        // The other geom is untouched.
        let floor = m.geom_id("floor").unwrap();
        assert_eq!(m.geom_condim(floor), 3);
    }

    #[test]
    #[should_panic(expected = "condim must be 1, 3, 4 or 6")]
    fn an_invalid_condim_is_refused() {
        let mut m = Model::from_xml_str(XML).unwrap();
        let g = m.geom_id("box").unwrap();
        m.set_geom_condim(g, 5);
    }
}
