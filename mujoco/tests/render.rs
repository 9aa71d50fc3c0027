//! Headless rendering: metric depth and segmentation at known pixels of a known scene.

#![cfg(feature = "render")]

mod common;

use std::sync::Arc;

use common::asset;
use mujoco::{Data, Frame, MjError, Model, RenderOptions, Renderer};

const SIZE: usize = 128;

fn probe() -> (Arc<Model>, Data) {
    let model = Arc::new(Model::from_xml_file(asset("depth_probe.xml")).unwrap());
    let mut data = Data::new(model.clone()).unwrap();
    data.forward().unwrap();
    (model, data)
}

/// Where a world point lands in the image of the downward-looking `top` camera at z = 1.
fn project(model: &Model, world: [f64; 3]) -> (usize, usize, f64) {
    let k = model.camera_intrinsics(model.camera_id("top").unwrap(), SIZE, SIZE);
    let depth = 1.0 - world[2];
    let u = k.cx + k.focal_px * world[0] / depth;
    let v = k.cy - k.focal_px * world[1] / depth;
    (u as usize, v as usize, depth)
}

#[test]
fn depth_matches_the_geometry_within_2mm() {
    let (model, data) = probe();
    let mut renderer = Renderer::new(model.clone(), SIZE, SIZE).unwrap();
    let mut frame = Frame::new(SIZE, SIZE);
    renderer
        .render(
            &data,
            model.camera_id("top").unwrap(),
            &RenderOptions::default(),
            &mut frame,
        )
        .unwrap();

    // The box top (z = 0.2) under the image centre, and the floor (z = 0) near a corner.
    let (u, v, expected) = project(&model, [0.0, 0.0, 0.2]);
    let got = f64::from(frame.depth_at(u, v));
    assert!(
        (got - expected).abs() < 0.002,
        "box top: depth {got} at ({u}, {v}), expected {expected}"
    );
    let (u, v, expected) = project(&model, [-0.4, 0.4, 0.0]);
    let got = f64::from(frame.depth_at(u, v));
    assert!(
        (got - expected).abs() < 0.002,
        "floor: depth {got} at ({u}, {v}), expected {expected}"
    );
}

#[test]
fn segmentation_names_the_right_geoms() {
    let (model, data) = probe();
    let top = model.camera_id("top").unwrap();
    let mut renderer = Renderer::new(model.clone(), SIZE, SIZE).unwrap();
    let mut frame = Frame::new(SIZE, SIZE);
    renderer
        .render(&data, top, &RenderOptions::default(), &mut frame)
        .unwrap();

    let (box_id, floor_id, marker_id) = (
        model.geom_id("box").unwrap(),
        model.geom_id("floor").unwrap(),
        model.geom_id("marker").unwrap(),
    );
    let (u, v, _) = project(&model, [0.0, 0.0, 0.2]);
    assert_eq!(frame.geom_at(u, v), Some(box_id));
    let [r, g, b] = frame.rgb_at(u, v);
    assert!(
        r > 200 && r > g + 80 && r > b + 80,
        "the box is red, got {:?}",
        [r, g, b]
    );
    let (u, v, _) = project(&model, [-0.4, 0.4, 0.0]);
    assert_eq!(frame.geom_at(u, v), Some(floor_id));

    // The marker is in group 5, hidden from sensor renders unless asked for.
    let (u, v, _) = project(&model, [0.3, 0.3, 0.08]);
    assert_eq!(
        frame.geom_at(u, v),
        Some(floor_id),
        "hidden marker must not appear"
    );
    let mut options = RenderOptions::default();
    options.geom_groups[5] = true;
    renderer.render(&data, top, &options, &mut frame).unwrap();
    assert_eq!(frame.geom_at(u, v), Some(marker_id));
}

#[test]
fn image_rows_start_at_the_top() {
    // A geom at +y world (= camera up) must appear in the upper half of the image.
    let (model, data) = probe();
    let mut renderer = Renderer::new(model.clone(), SIZE, SIZE).unwrap();
    let mut frame = Frame::new(SIZE, SIZE);
    let mut options = RenderOptions::default();
    options.geom_groups[5] = true;
    renderer
        .render(&data, model.camera_id("top").unwrap(), &options, &mut frame)
        .unwrap();
    let marker = model.geom_id("marker").unwrap().index() as i32;
    let rows: Vec<usize> = frame
        .segmentation
        .iter()
        .enumerate()
        .filter(|(_, g)| **g == marker)
        .map(|(i, _)| i / SIZE)
        .collect();
    assert!(!rows.is_empty());
    assert!(
        rows.iter().all(|&r| r < SIZE / 2),
        "marker rows {rows:?} should be in the top half"
    );
}

#[test]
fn too_large_request_names_the_mjcf_attribute() {
    let (model, _) = probe();
    let err = Renderer::new(model, 512, 512).unwrap_err();
    assert!(
        matches!(
            err,
            MjError::RenderTooLarge {
                offwidth: 256,
                offheight: 256,
                ..
            }
        ),
        "{err}"
    );
    let text = err.to_string();
    assert!(
        text.contains("offwidth") && text.contains("offheight") && text.contains("<visual>"),
        "{text}"
    );
}

#[test]
fn runs_headless_on_an_egl_context() {
    let (model, _) = probe();
    let mut renderer = Renderer::new(model, SIZE, SIZE).unwrap();
    let name = renderer.gl_renderer().unwrap();
    assert!(!name.is_empty());
}

/// Regression: `Frame`'s buffers are public; a caller that shrank one made MuJoCo write past
/// its end. The renderer now re-sizes them on every call.
#[test]
fn shrunken_frame_buffers_are_resized_not_overrun() {
    let (model, data) = probe();
    let mut renderer = Renderer::new(model.clone(), SIZE, SIZE).unwrap();
    let mut frame = Frame::new(SIZE, SIZE);
    frame.rgb.clear();
    frame.depth.truncate(3);
    renderer
        .render(
            &data,
            model.camera_id("top").unwrap(),
            &RenderOptions::default(),
            &mut frame,
        )
        .unwrap();
    assert_eq!(
        (frame.rgb.len(), frame.depth.len(), frame.segmentation.len()),
        (3 * SIZE * SIZE, SIZE * SIZE, SIZE * SIZE)
    );
}

/// Without colour a frame is one pass (the segmentation pass gives the depth): the same
/// depth and segmentation as the two-pass frame, and no colour. A sensor renderer's coarser
/// curved geoms leave the box and floor pixels' depth alone.
#[test]
fn a_frame_without_colour_has_the_same_depth_and_segmentation() {
    let (model, data) = probe();
    let camera = model.camera_id("top").unwrap();
    let mut renderer = Renderer::new(model.clone(), SIZE, SIZE).unwrap();
    let (mut full, mut lean) = (Frame::new(SIZE, SIZE), Frame::new(SIZE, SIZE));
    renderer
        .render(&data, camera, &RenderOptions::default(), &mut full)
        .unwrap();
    let no_rgb = RenderOptions {
        rgb: false,
        ..RenderOptions::default()
    };
    renderer.render(&data, camera, &no_rgb, &mut lean).unwrap();
    assert_eq!(full.depth, lean.depth);
    assert_eq!(full.segmentation, lean.segmentation);
    assert!(lean.rgb.iter().all(|&c| c == 0));
    assert!(full.rgb.iter().any(|&c| c != 0));

    let mut sensor = Renderer::sensor(model.clone(), SIZE, SIZE).unwrap();
    let mut coarse = Frame::new(SIZE, SIZE);
    sensor
        .render(&data, camera, &RenderOptions::default(), &mut coarse)
        .unwrap();
    let (u, v, _) = project(&model, [0.0, 0.0, 0.2]);
    assert_eq!(coarse.depth_at(u, v), full.depth_at(u, v));
    assert_eq!(coarse.geom_at(u, v), full.geom_at(u, v));
}
