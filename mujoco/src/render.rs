//! Headless rendering of a named camera to RGB, metric depth and per-pixel geom ids.
//!
//! Each [`Renderer`] owns its own EGL context (no X server) and MuJoCo render context, so it
//! is neither `Send` nor `Sync`: make one per thread that renders.

use std::ffi::{CStr, c_char};
use std::marker::PhantomData;
use std::ptr::NonNull;
use std::sync::Arc;

use mujoco_sys as sys;

use crate::ids::{CameraId, GeomId};
use crate::runtime::{check, ensure_init};
use crate::{CameraProjection, Data, MjError, Model, Result};

const EGL_ERROR_LEN: usize = 512;
/// Room in the scene beyond the model's own geoms, for decor geoms MuJoCo may add.
const EXTRA_SCENE_GEOMS: i32 = 100;

/// Which parts of the scene a render shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RenderOptions {
    /// Visible geom groups. The default shows groups 0–2, like MuJoCo's viewer, so that geoms
    /// in groups 3–5 (hidden goal markers, say) stay out of sensor images.
    pub geom_groups: [bool; 6],
    /// Whether to read colour. Without it the colour pass is skipped when the segmentation
    /// pass runs (which then also gives the depth), so a frame costs one pass: what a
    /// closed loop that localizes from depth and segmentation needs. `Frame::rgb` is then
    /// zero.
    pub rgb: bool,
    /// Whether to run the segmentation pass.
    pub segmentation: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            geom_groups: [true, true, true, false, false, false],
            rgb: true,
            segmentation: true,
        }
    }
}

/// How finely MuJoCo draws curved geoms: its `visual/quality` `numslices` and `numstacks`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tessellation {
    pub slices: i32,
    pub stacks: i32,
}

/// The tessellation of [`Renderer::sensor`].
pub const SENSOR_TESSELLATION: Tessellation = Tessellation {
    slices: 12,
    stacks: 6,
};

/// The depth of a pixel without a measurement: what an image shift leaves where nothing was
/// rendered (the uncovered border). A render never produces it: rendered depth is at least
/// the near clip plane, which is positive.
pub const MISSING_DEPTH: f32 = 0.0;

/// One rendered image set. Row 0 is the top of the image.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// `3 · width · height` bytes, RGB.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis in metres, `width · height` values.
    pub depth: Vec<f32>,
    /// Geom id per pixel, −1 for background and for non-geom decorations.
    pub segmentation: Vec<i32>,
}

impl Frame {
    /// A zeroed frame of the given size.
    pub fn new(width: usize, height: usize) -> Frame {
        let n = width * height;
        Frame {
            width,
            height,
            rgb: vec![0; 3 * n],
            depth: vec![0.0; n],
            segmentation: vec![-1; n],
        }
    }

    /// RGB at column `x`, row `y` (from the top).
    pub fn rgb_at(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Depth in metres at column `x`, row `y`.
    pub fn depth_at(&self, x: usize, y: usize) -> f32 {
        self.depth[y * self.width + x]
    }

    /// The geom seen at column `x`, row `y`, if any.
    pub fn geom_at(&self, x: usize, y: usize) -> Option<GeomId> {
        let id = self.segmentation[y * self.width + x];
        (id >= 0).then_some(GeomId(id as usize))
    }
}

/// A headless renderer for one model at one image size.
#[derive(Debug)]
pub struct Renderer {
    egl: NonNull<sys::csa_egl>,
    context: Box<sys::mjrContext>,
    scene: Box<sys::mjvScene>,
    camera: sys::mjvCamera,
    model: Arc<Model>,
    width: usize,
    height: usize,
    /// Scratch for the segmentation pass, read back as RGB.
    seg_rgb: Vec<u8>,
    /// GL contexts belong to the thread that made them.
    _not_send: PhantomData<*const ()>,
}

fn egl_error(buf: &[c_char]) -> MjError {
    // SAFETY: the shim NUL-terminates its message within the buffer.
    let message = unsafe { CStr::from_ptr(buf.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    MjError::Render { message }
}

impl Renderer {
    /// Creates a renderer for `width × height` images of `model`'s cameras.
    ///
    /// Sensor-camera settings are fixed here: shadows, reflections and skybox off, and no
    /// multisampling, which on a software renderer is the difference between ~10 and hundreds
    /// of frames per second. The size must fit the model's offscreen buffer.
    pub fn new(model: Arc<Model>, width: usize, height: usize) -> Result<Renderer> {
        Renderer::with_tessellation(model, width, height, None)
    }

    /// A renderer for sensor cameras: as [`Renderer::new`], with curved geoms (capsules,
    /// cylinders, spheres) drawn from [`SENSOR_TESSELLATION`]'s coarser mesh. On Mesa's
    /// software renderer the triangle count is what a small image costs (the StackCube
    /// scene's base camera: `cargo xtask bench`, `render_fps_task_128`). Boxes and planes,
    /// the cubes and the table, are drawn exactly either way.
    pub fn sensor(model: Arc<Model>, width: usize, height: usize) -> Result<Renderer> {
        Renderer::with_tessellation(model, width, height, Some(SENSOR_TESSELLATION))
    }

    fn with_tessellation(
        model: Arc<Model>,
        width: usize,
        height: usize,
        tessellation: Option<Tessellation>,
    ) -> Result<Renderer> {
        ensure_init()?;
        let (offwidth, offheight) = model.offscreen_size();
        if width == 0 || height == 0 || width > offwidth || height > offheight {
            return Err(MjError::RenderTooLarge {
                width,
                height,
                offwidth,
                offheight,
            });
        }
        let mut err = vec![0 as c_char; EGL_ERROR_LEN];
        // SAFETY: the buffer has the length passed; a null result carries a message.
        let egl = unsafe { sys::csa_egl_create(err.as_mut_ptr(), EGL_ERROR_LEN as i32) };
        let egl = NonNull::new(egl).ok_or_else(|| egl_error(&err))?;

        let mut context: Box<sys::mjrContext> = Box::default();
        let mut scene: Box<sys::mjvScene> = Box::default();
        let mut camera = sys::mjvCamera::default();
        // SAFETY: default-initialisers fill the structs they are given.
        unsafe {
            sys::mjr_defaultContext(&mut *context);
            sys::mjv_defaultScene(&mut *scene);
            sys::mjv_defaultCamera(&mut camera);
        }
        let mut renderer = Renderer {
            egl,
            context,
            scene,
            camera,
            model,
            width,
            height,
            seg_rgb: vec![0; 3 * width * height],
            _not_send: PhantomData,
        };
        renderer.make_current()?;

        // mjr_makeContext reads the multisample count from the model; a shallow copy of the
        // struct (arrays still shared, nothing written) lets us force it off for this context
        // without touching the shared model.
        // SAFETY: mjModel is plain data; the copy is only read, while the original is alive.
        let mut settings: sys::mjModel = unsafe { std::ptr::read(renderer.model.as_ptr()) };
        settings.vis.quality.offsamples = 0;
        if let Some(t) = tessellation {
            settings.vis.quality.numslices = t.slices;
            settings.vis.quality.numstacks = t.stacks;
        }
        // SAFETY: a GL context is current on this thread; the guard traps MuJoCo's GL checks.
        let rc = unsafe {
            sys::csa_mjr_makeContext(
                &settings,
                &mut *renderer.context,
                sys::mjtFontScale__mjFONTSCALE_50 as i32,
            )
        };
        check("mjr_makeContext", rc)?;
        // SAFETY: as above; the offscreen buffer exists after mjr_makeContext.
        let rc = unsafe {
            sys::csa_mjr_setBuffer(
                sys::mjtFramebuffer__mjFB_OFFSCREEN as i32,
                &mut *renderer.context,
            )
        };
        check("mjr_setBuffer", rc)?;
        let maxgeom = renderer.model.raw().ngeom + EXTRA_SCENE_GEOMS;
        // SAFETY: valid model and default-initialised scene.
        let rc = unsafe {
            sys::csa_mjv_makeScene(renderer.model.as_ptr(), &mut *renderer.scene, maxgeom)
        };
        check("mjv_makeScene", rc)?;
        for flag in [
            sys::mjtRndFlag__mjRND_SHADOW,
            sys::mjtRndFlag__mjRND_REFLECTION,
            sys::mjtRndFlag__mjRND_SKYBOX,
        ] {
            renderer.scene.flags[flag as usize] = 0;
        }
        Ok(renderer)
    }

    /// The OpenGL renderer string, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub fn gl_renderer(&mut self) -> Result<String> {
        self.make_current()?;
        // SAFETY: a context is current; the string is static in the GL driver.
        let s = unsafe { CStr::from_ptr(sys::csa_egl_renderer_string()) };
        Ok(s.to_string_lossy().into_owned())
    }

    /// Image width and height.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn make_current(&mut self) -> Result<()> {
        // SAFETY: the handle is valid until drop.
        if unsafe { sys::csa_egl_is_current(self.egl.as_ptr()) } != 0 {
            return Ok(());
        }
        let mut err = vec![0 as c_char; EGL_ERROR_LEN];
        // SAFETY: valid handle and buffer of the length passed.
        let rc = unsafe {
            sys::csa_egl_make_current(self.egl.as_ptr(), err.as_mut_ptr(), EGL_ERROR_LEN as i32)
        };
        if rc != 0 {
            Err(egl_error(&err))
        } else {
            Ok(())
        }
    }

    /// Renders `camera` as seen in `data` into `frame` (resized if needed). `data` may belong
    /// to an edited copy of the renderer's model, as long as the sizes agree.
    pub fn render(
        &mut self,
        data: &Data,
        camera: CameraId,
        options: &RenderOptions,
        frame: &mut Frame,
    ) -> Result<()> {
        self.render_from(data, camera, None, options, frame)
    }

    /// [`Renderer::render`] from `pose` instead of where `camera` is in `data` (its
    /// intrinsics and clip planes stay the camera's): a sensor camera moved and turned, while
    /// the scene and the data are left as they are.
    pub fn render_from(
        &mut self,
        data: &Data,
        camera: CameraId,
        pose: Option<&CameraProjection>,
        options: &RenderOptions,
        frame: &mut Frame,
    ) -> Result<()> {
        let model = data.model();
        // The scene was allocated for the renderer's model; MuJoCo fills it from the data's
        // model, so every size it indexes by must agree (an edited copy qualifies).
        let sizes = |m: &sys::mjModel| {
            [
                m.ngeom,
                m.nbody,
                m.ncam,
                m.nmat,
                m.ntex,
                m.nskin,
                m.nskinvert,
                m.nskinface,
                m.nmesh,
                m.nmeshvert,
                m.nhfield,
                m.nlight,
                m.nsite,
                m.njnt,
                m.ntendon,
            ]
        };
        if !Arc::ptr_eq(model, &self.model) && sizes(model.raw()) != sizes(self.model.raw()) {
            return Err(MjError::SizeMismatch {
                what: "renderer model structure",
                expected: self.model.ngeom(),
                actual: model.ngeom(),
            });
        }
        if camera.index() >= model.ncam() {
            return Err(MjError::SizeMismatch {
                what: "camera id",
                expected: model.ncam(),
                actual: camera.index(),
            });
        }
        // The buffers are public, so their lengths are re-established on every call: MuJoCo
        // writes exactly 3·w·h bytes and w·h floats into them.
        let n = self.width * self.height;
        (frame.width, frame.height) = (self.width, self.height);
        frame.rgb.resize(3 * n, 0);
        frame.depth.resize(n, 0.0);
        frame.segmentation.resize(n, -1);
        self.make_current()?;
        self.camera.type_ = sys::mjtCamera__mjCAMERA_FIXED as i32;
        self.camera.fixedcamid = camera.index() as i32;
        let mut opt = sys::mjvOption::default();
        // SAFETY: fills the struct it is given.
        unsafe { sys::mjv_defaultOption(&mut opt) };
        for (group, visible) in options.geom_groups.iter().enumerate() {
            opt.geomgroup[group] = u8::from(*visible);
        }
        // SAFETY: model and data belong together; the scene was made for a model of these
        // sizes; mjv_updateScene reads the data (and may use its scratch stack, which is why
        // Data is !Sync).
        let rc = unsafe {
            sys::csa_mjv_updateScene(
                model.as_ptr(),
                data.as_mut_ptr(),
                &opt,
                &mut self.camera,
                &mut *self.scene,
            )
        };
        check("mjv_updateScene", rc)?;
        if let Some(pose) = pose {
            // The OpenGL camera looks along the MuJoCo camera's −z with its y up.
            for gl in &mut self.scene.camera {
                for k in 0..3 {
                    gl.pos[k] = pose.pos[k] as f32;
                    gl.forward[k] = -pose.axes[(k, 2)] as f32;
                    gl.up[k] = pose.axes[(k, 1)] as f32;
                }
            }
        }
        let viewport = sys::mjrRect {
            left: 0,
            bottom: 0,
            width: self.width as i32,
            height: self.height as i32,
        };

        // The colour pass gives colour and depth; without colour, the segmentation pass gives
        // the depth (the same geometry, so the same depth buffer).
        let colour_pass = options.rgb || !options.segmentation;
        if colour_pass {
            // SAFETY: context current, viewport within the offscreen buffer (checked in
            // `new`), buffers sized 3·w·h bytes and w·h floats.
            unsafe {
                check(
                    "mjr_render",
                    sys::csa_mjr_render(viewport, &mut *self.scene, &*self.context),
                )?;
                check(
                    "mjr_readPixels",
                    sys::csa_mjr_readPixels(
                        if options.rgb {
                            frame.rgb.as_mut_ptr()
                        } else {
                            std::ptr::null_mut()
                        },
                        frame.depth.as_mut_ptr(),
                        viewport,
                        &*self.context,
                    ),
                )?;
            }
        }
        if options.rgb {
            flip_rows(&mut frame.rgb, 3 * self.width);
        } else {
            frame.rgb.fill(0);
        }

        if options.segmentation {
            self.scene.flags[sys::mjtRndFlag__mjRND_SEGMENT as usize] = 1;
            self.scene.flags[sys::mjtRndFlag__mjRND_IDCOLOR as usize] = 1;
            // SAFETY: as for the colour pass; the scratch buffer holds 3·w·h bytes.
            let result = unsafe {
                check(
                    "mjr_render",
                    sys::csa_mjr_render(viewport, &mut *self.scene, &*self.context),
                )
                .and_then(|()| {
                    check(
                        "mjr_readPixels",
                        sys::csa_mjr_readPixels(
                            self.seg_rgb.as_mut_ptr(),
                            if colour_pass {
                                std::ptr::null_mut()
                            } else {
                                frame.depth.as_mut_ptr()
                            },
                            viewport,
                            &*self.context,
                        ),
                    )
                })
            };
            self.scene.flags[sys::mjtRndFlag__mjRND_SEGMENT as usize] = 0;
            self.scene.flags[sys::mjtRndFlag__mjRND_IDCOLOR as usize] = 0;
            result?;
            flip_rows(&mut self.seg_rgb, 3 * self.width);
            let ngeom = self.scene.ngeom as usize;
            // SAFETY: the scene's geom array holds `ngeom` valid entries after the update.
            let geoms = unsafe { std::slice::from_raw_parts(self.scene.geoms, ngeom) };
            for (out, px) in frame
                .segmentation
                .iter_mut()
                .zip(self.seg_rgb.chunks_exact(3))
            {
                let segid =
                    i64::from(px[0]) + 256 * i64::from(px[1]) + 65536 * i64::from(px[2]) - 1;
                *out = match usize::try_from(segid).ok().and_then(|i| geoms.get(i)) {
                    Some(g) if g.objtype == sys::mjtObj__mjOBJ_GEOM as i32 => g.objid,
                    _ => -1,
                };
            }
        } else {
            frame.segmentation.fill(-1);
        }
        flip_rows(&mut frame.depth, self.width);
        let (near, far) = model.clip_planes();
        let (near, far) = (near as f32, far as f32);
        for z in &mut frame.depth {
            *z = near / (1.0 - *z * (1.0 - near / far));
        }
        Ok(())
    }
}

/// Flips an image of `row_len`-element rows top to bottom, because GL reads bottom-up.
fn flip_rows<T>(pixels: &mut [T], row_len: usize) {
    let rows = pixels.len() / row_len;
    for r in 0..rows / 2 {
        let (top, bottom) = pixels.split_at_mut((rows - 1 - r) * row_len);
        top[r * row_len..(r + 1) * row_len].swap_with_slice(&mut bottom[..row_len]);
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // The GL objects must be freed with their context current; if that fails there is
        // nothing safe left to do but leak them.
        if self.make_current().is_ok() {
            // SAFETY: context current on this thread; the context was made by MuJoCo.
            unsafe { sys::mjr_freeContext(&mut *self.context) };
        }
        // SAFETY: the scene is plain CPU memory made by mjv_makeScene and freed once.
        unsafe { sys::mjv_freeScene(&mut *self.scene) };
        // SAFETY: the handle came from csa_egl_create and is destroyed once.
        unsafe { sys::csa_egl_destroy(self.egl.as_ptr()) };
    }
}
