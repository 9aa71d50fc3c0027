//! PNG figures: success per arm with 95% bootstrap intervals.

use std::path::Path;
use std::sync::OnceLock;

use csa_core::ArmKind;
use plotters::prelude::*;

use crate::EvalError;
use crate::summary::Summary;

/// Debian's fonts-dejavu-core, which `cargo xtask` installs; labels are drawn with it.
const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

fn ensure_font() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let bytes = std::fs::read(FONT_PATH)
            .map_err(|e| format!("cannot read {FONT_PATH} ({e}): install fonts-dejavu-core"))?;
        // plotters keeps registered fonts for the whole process.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{FONT_PATH} is not a usable font"))
    })
    .clone()
}

/// Draws one bar per arm (mean success over seeds) with its bootstrap interval.
pub fn success_bars(summary: &Summary, path: &Path) -> Result<(), EvalError> {
    let fail = |reason: String| EvalError::Figure {
        path: path.to_path_buf(),
        reason,
    };
    ensure_font().map_err(fail)?;
    let arms: Vec<(&ArmKind, &crate::summary::ArmSummary)> = summary.arms.iter().collect();
    let root = BitMapBackend::new(path, (160 + 110 * arms.len() as u32, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let title = format!(
        "{}: held-out success by arm ({} seeds, 95% bootstrap CI)",
        summary.protocol, summary.n_seeds
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(60)
        .y_label_area_size(50)
        .build_cartesian_2d((0..arms.len().max(2) - 1).into_segmented(), 0.0..1.05f64)
        .map_err(|e| fail(e.to_string()))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc("success rate")
        .x_label_formatter(&|x| match x {
            SegmentValue::CenterOf(i) => arms
                .get(*i)
                .map(|(n, _)| n.key().replace('_', " "))
                .unwrap_or_default(),
            _ => String::new(),
        })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| fail(e.to_string()))?;
    let colour = |arm: &ArmKind| match arm {
        ArmKind::Compose | ArmKind::ComposeFewshot | ArmKind::OrderedCompose => {
            RGBColor(31, 119, 180)
        }
        ArmKind::OracleMixed => RGBColor(44, 160, 44),
        _ => RGBColor(150, 150, 150),
    };
    chart
        .draw_series(arms.iter().enumerate().map(|(i, (name, a))| {
            let mut bar = Rectangle::new(
                [
                    (SegmentValue::Exact(i), 0.0),
                    (SegmentValue::Exact(i + 1), a.success_mean),
                ],
                colour(name).filled(),
            );
            bar.set_margin(0, 0, 18, 18);
            bar
        }))
        .map_err(|e| fail(e.to_string()))?;
    chart
        .draw_series(arms.iter().enumerate().map(|(i, (_, a))| {
            ErrorBar::new_vertical(
                SegmentValue::CenterOf(i),
                a.ci95_bootstrap[0],
                a.success_mean,
                a.ci95_bootstrap[1],
                BLACK.stroke_width(2),
                12,
            )
        }))
        .map_err(|e| fail(e.to_string()))?;
    root.present().map_err(|e| fail(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rules::ComposeVsOracle;
    use crate::summary::{SeedResult, Summary};
    use csa_core::Mask;
    use std::collections::BTreeMap;

    #[test]
    fn draws_a_png_with_one_bar_per_arm() {
        let mix = |v: f64| BTreeMap::from([(Mask::OBS_DYNAMICS, v)]);
        let seeds: Vec<SeedResult> = (0..4)
            .map(|s| SeedResult {
                seed: s,
                success: BTreeMap::from([
                    (ArmKind::Compose, mix(0.75 + 0.05 * s as f64)),
                    (ArmKind::OracleMixed, mix(1.0)),
                    (ArmKind::ZeroShot, mix(0.25)),
                ]),
                diverged: vec![],
                extras: BTreeMap::new(),
            })
            .collect();
        let summary = Summary::from_seeds(
            "demo",
            &[Mask::OBS_DYNAMICS],
            &seeds,
            2000,
            1,
            &ComposeVsOracle,
        );
        let path = std::env::temp_dir().join(format!("csa-figure-{}.png", std::process::id()));
        success_bars(&summary, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_file(&path).unwrap();
    }
}
