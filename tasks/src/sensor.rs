//! A deployment's sensor camera (DESIGN §3, vision protocols): the base camera rendered, then
//! the deployment's observation shift applied to the rendered frames.
//!
//! The shift acts after rendering, on every channel together: the pixel translation moves
//! RGB, depth and segmentation, and the appearance map acts on RGB only. Resampling, one
//! scheme for every frame:
//! - RGB is bilinear in the source pixel `(x − dx, y − dy)` (pixel centres), so a sub-pixel
//!   shift blends neighbours, as a camera's pixels would;
//! - depth and segmentation take the nearest source pixel: they must stay one consistent
//!   measured surface, and a blend of a cube's depth with the table's behind it is a point on
//!   neither;
//! - a pixel is covered when its nearest source pixel exists. The rest, the border the shift
//!   uncovers, is filled with [`FILL_RGB`], [`mujoco::MISSING_DEPTH`] and segmentation −1,
//!   which localization treats as missing (`vision::ObjectMask::cut_pixels`).

use std::sync::Arc;

use csa_core::spec::{ResolvedAppearance, ResolvedObservation};
use mujoco::{CameraId, Frame, MISSING_DEPTH, Model, RenderOptions, Renderer};

use crate::TaskError;
use crate::shift::{PERCEPTION_CAMERA, PERCEPTION_SIZE, ShiftedEnv};
use crate::task::HIDDEN_MARKER_GROUP;

/// The colour of uncovered pixels.
pub const FILL_RGB: [u8; 3] = [0, 0, 0];

/// Moves `src`'s content by `shift = (dx, dy)` pixels (x right, y down) into `out`.
pub fn translate(src: &Frame, shift: [f64; 2], out: &mut Frame) {
    let (w, h) = (src.width, src.height);
    if out.width != w || out.height != h {
        *out = Frame::new(w, h);
    }
    let [dx, dy] = shift;
    for y in 0..h {
        let sy = y as f64 - dy;
        let ny = (sy + 0.5).floor();
        for x in 0..w {
            let i = y * w + x;
            let sx = x as f64 - dx;
            let nx = (sx + 0.5).floor();
            if nx < 0.0 || ny < 0.0 || nx >= w as f64 || ny >= h as f64 {
                out.rgb[3 * i..3 * i + 3].copy_from_slice(&FILL_RGB);
                out.depth[i] = MISSING_DEPTH;
                out.segmentation[i] = -1;
                continue;
            }
            let j = ny as usize * w + nx as usize;
            out.depth[i] = src.depth[j];
            out.segmentation[i] = src.segmentation[j];
            // Bilinear taps, clamped at the image edge.
            let (x0, y0) = (sx.floor(), sy.floor());
            let (fx, fy) = (sx - x0, sy - y0);
            let clamp = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64) as usize;
            let (xa, xb) = (clamp(x0, w), clamp(x0 + 1.0, w));
            let (ya, yb) = (clamp(y0, h), clamp(y0 + 1.0, h));
            for c in 0..3 {
                let at = |xx: usize, yy: usize| f64::from(src.rgb[3 * (yy * w + xx) + c]);
                let v = (1.0 - fy) * ((1.0 - fx) * at(xa, ya) + fx * at(xb, ya))
                    + fy * ((1.0 - fx) * at(xa, yb) + fx * at(xb, yb));
                out.rgb[3 * i + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Applies an appearance map to RGB in place: with values in `[0, 1]` (a byte over 255),
/// `out_c = contrast · colour_gain_c · in_c + brightness`, clipped to `[0, 1]` as a camera
/// saturates. Depth and segmentation are untouched.
pub fn apply_appearance(frame: &mut Frame, appearance: &ResolvedAppearance) {
    let gains: [f64; 3] = std::array::from_fn(|c| appearance.gain(c));
    for px in frame.rgb.chunks_exact_mut(3) {
        for (c, v) in px.iter_mut().enumerate() {
            let x = gains[c] * f64::from(*v) / 255.0 + appearance.brightness;
            *v = (255.0 * x.clamp(0.0, 1.0)).round() as u8;
        }
    }
}

/// `raw` under an observation shift into `out`: the appearance map on RGB, then the
/// translation of every channel. The uncovered border keeps the fill values.
pub fn shift_frame(raw: &Frame, observation: Option<&ResolvedObservation>, out: &mut Frame) {
    let Some(obs) = observation else {
        out.clone_from(raw);
        return;
    };
    match &obs.appearance {
        Some(appearance) => {
            let mut changed = raw.clone();
            apply_appearance(&mut changed, appearance);
            translate(&changed, obs.pixel, out);
        }
        None => translate(raw, obs.pixel, out),
    }
}

/// A deployment's sensor camera at [`PERCEPTION_SIZE`] (the base camera,
/// [`PERCEPTION_CAMERA`], unless named otherwise): renders it and applies the deployment's
/// observation shift, which moves every sensor camera's frames alike. It owns a sensor
/// renderer (its own GL context), so it lives on the thread that made it.
#[derive(Debug)]
pub struct SensorCamera {
    renderer: Renderer,
    camera: CameraId,
    /// Whether `camera` is the perception camera, the one an extrinsic shift moves.
    perception: bool,
    options: RenderOptions,
    raw: Frame,
    shifted: Frame,
}

impl SensorCamera {
    /// A camera for deployments of `scene` (or of edited copies of it). With `rgb` false a
    /// frame is one render pass, depth and segmentation only (what localization reads).
    pub fn new(scene: Arc<Model>, rgb: bool) -> Result<SensorCamera, TaskError> {
        SensorCamera::named(scene, PERCEPTION_CAMERA, rgb, false)
    }

    /// The scene's camera `camera` (the base camera, the workspace `render_camera` or the
    /// wrist's `hand_camera`) as a sensor camera. With `show_markers` the goal markers that
    /// ManiSkill hides from sensor images ([`HIDDEN_MARKER_GROUP`]) are rendered, as a
    /// protocol that makes the goal visible needs.
    pub fn named(
        scene: Arc<Model>,
        camera: &str,
        rgb: bool,
        show_markers: bool,
    ) -> Result<SensorCamera, TaskError> {
        let camera = scene.camera_id(camera)?;
        let perception = scene.camera_id(PERCEPTION_CAMERA).ok() == Some(camera);
        let renderer = Renderer::sensor(scene, PERCEPTION_SIZE, PERCEPTION_SIZE)?;
        let mut options = RenderOptions {
            rgb,
            ..RenderOptions::default()
        };
        options.geom_groups[HIDDEN_MARKER_GROUP] = show_markers;
        Ok(SensorCamera {
            renderer,
            camera,
            perception,
            options,
            raw: Frame::new(PERCEPTION_SIZE, PERCEPTION_SIZE),
            shifted: Frame::new(PERCEPTION_SIZE, PERCEPTION_SIZE),
        })
    }

    /// What the deployment's camera delivers now: its render under its observation shift,
    /// from where the camera is (the perception camera moved by an extrinsic shift).
    pub fn capture(&mut self, env: &ShiftedEnv) -> Result<&Frame, TaskError> {
        let moved = self.perception
            && env
                .spec()
                .observation
                .as_ref()
                .is_some_and(|o| o.extrinsic.is_some());
        self.renderer.render_from(
            env.env().sim().data(),
            self.camera,
            moved.then(|| env.sensor()),
            &self.options,
            &mut self.raw,
        )?;
        shift_frame(
            &self.raw,
            env.spec().observation.as_ref(),
            &mut self.shifted,
        );
        Ok(&self.shifted)
    }

    /// The scene camera it renders.
    pub fn camera(&self) -> CameraId {
        self.camera
    }

    /// Whether it is the perception camera ([`PERCEPTION_CAMERA`]), which an extrinsic shift
    /// moves.
    pub fn is_perception_camera(&self) -> bool {
        self.perception
    }

    /// The last render before the observation shift (what the source would have seen).
    pub fn unshifted(&self) -> &Frame {
        &self.raw
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Frame {
        let mut f = Frame::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                f.rgb[3 * i] = (10 * x) as u8;
                f.rgb[3 * i + 1] = (10 * y) as u8;
                f.rgb[3 * i + 2] = 7;
                f.depth[i] = 1.0 + 0.01 * x as f32 + 0.1 * y as f32;
                f.segmentation[i] = (x % 3) as i32;
            }
        }
        f
    }

    /// An integer shift moves every channel exactly and fills what it uncovers; the fill
    /// is the named one.
    #[test]
    fn an_integer_shift_moves_every_channel_and_fills_the_uncovered_border() {
        let src = ramp(8, 6);
        let mut out = Frame::new(8, 6);
        translate(&src, [2.0, -1.0], &mut out);
        for y in 0..6 {
            for x in 0..8 {
                let i = y * 8 + x;
                let (sx, sy) = (x as i64 - 2, y as i64 + 1);
                if sx < 0 || sy >= 6 {
                    assert_eq!(out.depth[i], MISSING_DEPTH);
                    assert_eq!(out.segmentation[i], -1);
                    assert_eq!(out.rgb_at(x, y), FILL_RGB);
                } else {
                    let j = sy as usize * 8 + sx as usize;
                    assert_eq!(out.depth[i], src.depth[j]);
                    assert_eq!(out.segmentation[i], src.segmentation[j]);
                    assert_eq!(out.rgb_at(x, y), src.rgb_at(sx as usize, sy as usize));
                }
            }
        }
    }

    /// A sub-pixel shift blends RGB linearly, and depth and segmentation move together to
    /// the nearest source pixel.
    #[test]
    fn a_sub_pixel_shift_blends_colour_and_keeps_depth_and_segmentation_together() {
        let src = ramp(8, 6);
        let mut out = Frame::new(8, 6);
        translate(&src, [0.4, 0.0], &mut out);
        // Pixel 3 samples source x = 2.6: colour 0.4 · 20 + 0.6 · 30.
        assert_eq!(out.rgb_at(3, 2)[0], 26);
        let i = 2 * 8 + 3;
        let j = (0..src.depth.len())
            .find(|&j| src.depth[j] == out.depth[i])
            .unwrap();
        assert_eq!(out.segmentation[i], src.segmentation[j]);
        // Shift and back is the identity for depth and segmentation away from the border.
        let mut back = Frame::new(8, 6);
        translate(&out, [-0.4, 0.0], &mut back);
        assert_eq!(back.depth[i], src.depth[i]);
        assert_eq!(back.segmentation[i], src.segmentation[i]);
    }

    #[test]
    fn appearance_acts_on_colour_only_and_saturates() {
        let mut f = ramp(4, 4);
        let before = f.clone();
        apply_appearance(
            &mut f,
            &ResolvedAppearance {
                brightness: 0.1,
                contrast: 2.0,
                colour_gain: vec![1.0],
            },
        );
        assert_eq!(f.depth, before.depth);
        assert_eq!(f.segmentation, before.segmentation);
        // 7/255 · 2 + 0.1 → 0.155 → 40.
        assert_eq!(f.rgb[2], 40);
        let mut bright = ramp(4, 4);
        apply_appearance(
            &mut bright,
            &ResolvedAppearance {
                brightness: 2.0,
                contrast: 1.0,
                colour_gain: vec![1.0],
            },
        );
        assert!(bright.rgb.iter().all(|&v| v == 255));
    }
}
