//! The extras keys of the perception statistics (localization error, kept share, the goal
//! marker's, the share each camera gave), and the extras a seed records from them.

use csa_core::{ArmKind, Mask};

use crate::perception::{PerceptionStats, Sensing};

/// The extras key of an arm's mean localization error (cm) on a mix.
pub fn localization_key(arm: ArmKind, mask: Mask) -> String {
    format!("localization_error_cm_{arm}_{mask}")
}

/// The extras key of the share of an arm's object estimates on a mix where the perception
/// kept its belief ([`PerceptionStats::kept`]).
pub fn localization_kept_key(arm: ArmKind, mask: Mask) -> String {
    format!("localization_kept_{arm}_{mask}")
}

/// The extras key of a goal statistic (`what`: `error_cm`, `kept`, `failure`, or
/// `from_<camera>`) of an arm on a mix, or of the source (`who` = `source`).
pub fn goal_key(what: &str, who: &str) -> String {
    format!("goal_{what}_{who}")
}

/// The extras key of the share of object estimates that camera `camera` localized, of an arm
/// on a mix or of the source.
pub fn localized_from_key(camera: &str, who: &str) -> String {
    format!("localization_from_{camera}_{who}")
}

/// The perception statistics beyond the object error and kept share, as extras suffixed
/// `who` (`<arm>_<mask>` or `source`): with several object cameras, the share of object
/// estimates each gave; with a localized goal, its error (cm), kept share, failure rate
/// (episodes in which no camera localized the marker) and the share each goal camera gave.
/// Nothing for one camera and no goal (stack-vision's perception).
pub(super) fn perception_extras(
    stats: &PerceptionStats,
    sensing: &Sensing,
    who: &str,
) -> Vec<(String, f64)> {
    let all = sensing.cameras();
    let index = |c: &String| all.iter().position(|a| a == c).expect("listed");
    let mut out = Vec::new();
    if sensing.object_cameras.len() > 1 && stats.estimates > 0 {
        for camera in &sensing.object_cameras {
            out.push((
                localized_from_key(camera, who),
                stats.by_camera[index(camera)] as f64 / stats.estimates as f64,
            ));
        }
    }
    if let Some(error) = stats.goal_mean_error() {
        let n = stats.goal_estimates as f64;
        out.push((goal_key("error_cm", who), 100.0 * error));
        out.push((goal_key("kept", who), stats.goal_kept as f64 / n));
        if let Some(rate) = stats.goal_failure_rate() {
            out.push((goal_key("failure", who), rate));
        }
        for camera in &sensing.goal_cameras {
            out.push((
                goal_key(&format!("from_{camera}"), who),
                stats.goal_by_camera[index(camera)] as f64 / n,
            ));
        }
    }
    out
}

/// The extras key of a BC protocol's source policy success (the same on every seed).
pub const SOURCE_SUCCESS: &str = "bc_source_success";
