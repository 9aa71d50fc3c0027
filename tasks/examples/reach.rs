//! Scans how far forward (world +x) the TCP can reach with the hand pointing down, and with
//! it pitched forward, using the crate's IK from the rest pose.
//!
//! ```text
//! cargo run --release -p tasks --example reach
//! ```

#![allow(clippy::print_stdout)] // an example reports on the terminal

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use tasks::kinematics::{ArmChain, IkConfig, down_rotation};

fn main() {
    use std::f64::consts::PI;
    let chain = ArmChain::panda(Isometry3::translation(-0.615, 0.0, 0.0));
    let rest = [
        0.0,
        PI / 8.0,
        0.0,
        -5.0 * PI / 8.0,
        0.0,
        3.0 * PI / 4.0,
        PI / 4.0,
    ];
    for (px, py, pz) in [(0.158, 0.291, 0.07), (0.158, 0.291, 0.02)] {
        for yaw_deg in [0.0_f64, 45.0, 90.0, 135.0] {
            let mut line = String::new();
            for tilt in [0.0_f64, 0.15, 0.3, 0.45, 0.6, 0.75, -0.3, -0.6] {
                let rot = down_rotation(yaw_deg.to_radians())
                    * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt);
                let target = Isometry3::from_parts(Translation3::new(px, py, pz), rot);
                let ok = chain.ik(&target, &rest, &IkConfig::default()).is_some();
                line.push_str(if ok { " Y" } else { " ." });
            }
            println!(
                "point ({px}, {py}, {pz}) yaw {yaw_deg:5.1}: tilts 0 .15 .3 .45 .6 .75 -.3 -.6 ->{line}"
            );
        }
    }
    for pitch_deg in [0.0_f64, -10.0, -20.0, -30.0, -45.0] {
        for z in [0.02, 0.04] {
            let mut q = rest;
            let mut best = None;
            let mut x = 0.0;
            while x < 0.4 {
                let rot =
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch_deg.to_radians())
                        * down_rotation(0.0);
                let target = Isometry3::from_parts(Translation3::new(x, 0.0, z), rot);
                match chain.ik(&target, &q, &IkConfig::default()) {
                    Some(sol) => {
                        q = sol;
                        best = Some((x, sol));
                    }
                    None => break,
                }
                x += 0.005;
            }
            if let Some((x, q)) = best {
                println!(
                    "pitch {pitch_deg:4.0} deg z {z:.2}: max x {x:.3}  q {:?}",
                    q.map(|v| (v * 1000.0).round() / 1000.0)
                );
            }
        }
    }
}
