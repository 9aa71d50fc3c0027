//! Figures: success per arm with 95% bootstrap intervals, the sweeps' plots, the delay
//! stress and the phase diagram. Each is drawn twice by the same code, as PNG and as SVG
//! (`success.png`, `success.svg`), and the numbers it shows are written beside it as CSV
//! with the same stem (`success.csv`, [`crate::csv`]).

use std::path::Path;

use csa_core::ArmKind;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::EvalError;
use crate::csv::{Table, float};
use crate::summary::Summary;

mod draw;
mod sweep;
use draw::{Chart, grid_heatmap, write_figure};
pub use sweep::sweep_plot;

/// Draws one bar per arm (mean success over seeds) with its bootstrap interval; its CSV has
/// a row per arm: `protocol,arm,success_mean,ci95_bootstrap_lo,ci95_bootstrap_hi,n_seeds`.
pub fn success_bars(summary: &Summary, path: &Path) -> Result<(), EvalError> {
    let mut data = Table::new([
        "protocol",
        "arm",
        "success_mean",
        "ci95_bootstrap_lo",
        "ci95_bootstrap_hi",
        "n_seeds",
    ]);
    for (arm, a) in &summary.arms {
        data.push(vec![
            summary.protocol.clone(),
            arm.to_string(),
            float(a.success_mean),
            float(a.ci95_bootstrap[0]),
            float(a.ci95_bootstrap[1]),
            summary.n_seeds.to_string(),
        ]);
    }
    let size = (160 + 110 * summary.arms.len() as u32, 480);
    write_figure(path, size, &SuccessBars(summary), &data)
}

struct SuccessBars<'a>(&'a Summary);

impl Chart for SuccessBars<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let summary = self.0;
        let arms: Vec<(&ArmKind, &crate::summary::ArmSummary)> = summary.arms.iter().collect();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let title = format!(
            "{}: held-out success by arm ({} seeds, 95% bootstrap CI)",
            summary.protocol, summary.n_seeds
        );
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(60)
            .y_label_area_size(50)
            .build_cartesian_2d((0..arms.len().max(2) - 1).into_segmented(), 0.0..1.05f64)
            .map_err(|e| e.to_string())?;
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
            .map_err(|e| e.to_string())?;
        let colour = |arm: &ArmKind| match arm {
            ArmKind::Compose
            | ArmKind::ComposeFewshot
            | ArmKind::OrderedCompose
            | ArmKind::OrderedComposePolDyn => RGBColor(31, 119, 180),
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
            .map_err(|e| e.to_string())?;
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
            .map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// The delay protocols' figure (paper Fig. 4): left, the open-loop L2 distance between the
/// command streams of the two orders, per pair (mean over seeds, with the seeds' range);
/// right, closed-loop success on policy × delay per order, beside the Abelian ablation,
/// policy only and the oracle.
///
/// `open_loop` is the left panel's bars: per pair, its label and the mean over seeds with
/// the seeds' range (`(label, mean, lo, hi)`).
///
/// Its CSV has a row per bar: `panel` (`open_loop`, or `closed_loop` on pol+dyn), `label`,
/// `value` and, for the open-loop bars, the seeds' range `lo`, `hi`.
pub fn delay_stress(
    summary: &Summary,
    open_loop: &[(String, f64, f64, f64)],
    path: &Path,
) -> Result<(), EvalError> {
    let mut data = Table::new(["panel", "label", "value", "lo", "hi"]);
    for (label, mean, lo, hi) in open_loop {
        data.push(vec![
            "open_loop".into(),
            label.clone(),
            float(*mean),
            float(*lo),
            float(*hi),
        ]);
    }
    for (label, value) in STRESS_LABELS.iter().zip(stress_values(summary)) {
        data.push(vec![
            "closed_loop".into(),
            label.to_string(),
            float(value),
            String::new(),
            String::new(),
        ]);
    }
    write_figure(
        path,
        (1000, 460),
        &DelayStress { summary, open_loop },
        &data,
    )
}

/// The right panel's arms and their labels.
const STRESS_ARMS: [ArmKind; 5] = [
    ArmKind::OrderedCompose,
    ArmKind::OrderedComposePolDyn,
    ArmKind::Compose,
    ArmKind::PolicyOnly,
    ArmKind::OracleMixed,
];
const STRESS_LABELS: [&str; 5] = ["dyn→pol", "pol→dyn", "Abelian", "policy only", "oracle"];

/// The right panel's bars: each arm's success on policy × delay (0 when absent).
fn stress_values(summary: &Summary) -> Vec<f64> {
    STRESS_ARMS
        .iter()
        .map(|a| {
            summary
                .arms
                .get(a)
                .and_then(|s| s.per_mix.get(&csa_core::Mask::POLICY_DYNAMICS).copied())
                .unwrap_or(0.0)
        })
        .collect()
}

struct DelayStress<'a> {
    summary: &'a Summary,
    open_loop: &'a [(String, f64, f64, f64)],
}

impl Chart for DelayStress<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (summary, open_loop) = (self.summary, self.open_loop);
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (left, right) = root.split_horizontally(420);
        let blue = RGBColor(31, 119, 180);
        let grey = RGBColor(150, 150, 150);

        // Left: open-loop distance per pair.
        let pairs = open_loop;
        let top = pairs.iter().map(|p| p.3).fold(0.0f64, f64::max).max(0.05) * 1.15;
        let mut chart = ChartBuilder::on(&left)
            .caption("open loop: command L2 between orders", ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((0..pairs.len() - 1).into_segmented(), 0.0..top)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc("mean ‖Δcommand‖₂ per step")
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(i) => pairs.get(*i).map(|p| p.0.clone()).unwrap_or_default(),
                _ => String::new(),
            })
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(pairs.iter().enumerate().map(|(i, p)| {
                let mut bar = Rectangle::new(
                    [
                        (SegmentValue::Exact(i), 0.0),
                        (SegmentValue::Exact(i + 1), p.1),
                    ],
                    (if i == 0 { grey } else { blue }).filled(),
                );
                bar.set_margin(0, 0, 30, 30);
                bar
            }))
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(pairs.iter().enumerate().map(|(i, p)| {
                ErrorBar::new_vertical(
                    SegmentValue::CenterOf(i),
                    p.2,
                    p.1,
                    p.3,
                    BLACK.stroke_width(2),
                    12,
                )
            }))
            .map_err(|e| e.to_string())?;

        // Right: closed-loop success on policy × delay.
        let (arms, labels) = (STRESS_ARMS, STRESS_LABELS);
        let values = stress_values(summary);
        let mut chart = ChartBuilder::on(&right)
            .caption(
                format!("closed loop on pol+dyn ({} seeds)", summary.n_seeds),
                ("sans-serif", 16),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d((0..arms.len() - 1).into_segmented(), 0.0..1.05f64)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc("success rate")
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(i) => {
                    labels.get(*i).map(|l| l.to_string()).unwrap_or_default()
                }
                _ => String::new(),
            })
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(values.iter().enumerate().map(|(i, v)| {
                let colour = match arms[i] {
                    ArmKind::OrderedCompose | ArmKind::OrderedComposePolDyn => blue,
                    ArmKind::OracleMixed => RGBColor(44, 160, 44),
                    _ => grey,
                };
                let mut bar = Rectangle::new(
                    [
                        (SegmentValue::Exact(i), 0.0),
                        (SegmentValue::Exact(i + 1), *v),
                    ],
                    colour.filled(),
                );
                bar.set_margin(0, 0, 14, 14);
                bar
            }))
            .map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// The phase diagram (`phase.png`): two heatmaps over the two swept fields, compose − the best
/// non-compositional arm (left) and compose − oracle (right); each cell shows the mean
/// difference over seeds and its mark (GO, NO-GO, ? for undecided).
/// Its CSV is [`crate::phase::PhaseDiagram::table`].
pub fn phase_diagram(diagram: &crate::phase::PhaseDiagram, path: &Path) -> Result<(), EvalError> {
    let (ny, nx) = (diagram.values[0].len(), diagram.values[1].len());
    let panel = (170 + 110 * nx as u32, 150 + 56 * ny as u32);
    write_figure(
        path,
        (2 * panel.0, panel.1 + 36),
        &PhasePanels { diagram, panel },
        &diagram.table(),
    )
}

struct PhasePanels<'a> {
    diagram: &'a crate::phase::PhaseDiagram,
    panel: (u32, u32),
}

impl Chart for PhasePanels<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        use crate::phase::{Mark, PhaseCell};
        let (diagram, panel) = (self.diagram, self.panel);
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (title, body) = root.split_vertically(36);
        title
        .draw(&Text::new(
            format!(
                "{}: composition phase diagram, {} seeds; GO / NO-GO / ? (undecided) from 95% bootstrap intervals",
                diagram.protocol, diagram.seeds
            ),
            (12, 10),
            ("sans-serif", 16),
        ))
        .map_err(|e| e.to_string())?;
        let (left, right) = body.split_horizontally(panel.0);
        type Quantity = fn(&PhaseCell) -> f64;
        let gain: Quantity = |c| c.gain.mean;
        let gap: Quantity = |c| c.gap.mean;
        let method = diagram.method.key();
        for (what, value, area) in [
            (format!("{method} − best baseline"), gain, left),
            (format!("{method} − oracle"), gap, right),
        ] {
            let cell = |i: usize, j: usize| {
                let c = diagram.cell(diagram.values[0][j], diagram.values[1][i])?;
                let v = value(c).clamp(-1.0, 1.0);
                // Diverging: red below zero, white at zero, green above.
                let colour = if v >= 0.0 {
                    RGBColor(
                        (255.0 * (1.0 - 0.75 * v)) as u8,
                        (255.0 * (1.0 - 0.25 * v)) as u8,
                        (255.0 * (1.0 - 0.75 * v)) as u8,
                    )
                } else {
                    RGBColor(
                        (255.0 * (1.0 + 0.15 * v)) as u8,
                        (255.0 * (1.0 + 0.7 * v)) as u8,
                        (255.0 * (1.0 + 0.7 * v)) as u8,
                    )
                };
                let mark = match c.mark {
                    Mark::Go => "GO",
                    Mark::NoGo => "NO-GO",
                    Mark::Undecided => "?",
                };
                Some((colour, format!("{:+.2} {mark}", value(c))))
            };
            grid_heatmap(
                &area,
                &what,
                (&diagram.fields[1], &diagram.values[1]),
                (&diagram.fields[0], &diagram.values[0]),
                &cell,
            )?;
        }
        Ok(())
    }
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
                episodes: BTreeMap::new(),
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

    #[test]
    fn a_figure_is_also_written_as_svg_with_its_numbers_as_csv() {
        let mix = BTreeMap::from([(Mask::OBS_DYNAMICS, 0.5)]);
        let seeds = vec![SeedResult {
            seed: 0,
            success: BTreeMap::from([(ArmKind::Compose, mix)]),
            diverged: vec![],
            extras: BTreeMap::new(),
            episodes: BTreeMap::new(),
        }];
        let summary = Summary::from_seeds(
            "demo",
            &[Mask::OBS_DYNAMICS],
            &seeds,
            100,
            1,
            &ComposeVsOracle,
        );
        let dir = std::env::temp_dir().join(format!("csa-figure-svg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        success_bars(&summary, &dir.join("success.png")).unwrap();
        let svg = std::fs::read_to_string(dir.join("success.svg")).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("compose"), "{svg}");
        assert_eq!(
            std::fs::read_to_string(dir.join("success.csv")).unwrap(),
            "protocol,arm,success_mean,ci95_bootstrap_lo,ci95_bootstrap_hi,n_seeds\n\
             demo,compose,0.5,0.5,0.5,1\n"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
