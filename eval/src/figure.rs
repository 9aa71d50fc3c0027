//! PNG figures: success per arm with 95% bootstrap intervals.

use std::path::Path;
use std::sync::OnceLock;

use csa_core::ArmKind;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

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

/// A sweep's figure: for one field, each single's own inverse and zero shot (singles mode)
/// or each arm's success (arms mode) against the field's value, with 95% bootstrap
/// intervals; for two fields, a heatmap of the dynamics single's own inverse (singles) or
/// of compose (arms), each cell labelled. More fields draw nothing (`sweep.md` has them).
pub fn sweep_plot(
    axes: &[crate::sweep::Axis],
    mode: crate::sweep::SweepMode,
    summary: &crate::sweep::SweepSummary,
    bands: &crate::sweep::SingleBands,
    path: &Path,
) -> Result<(), EvalError> {
    let fail = |reason: String| EvalError::Figure {
        path: path.to_path_buf(),
        reason,
    };
    ensure_font().map_err(fail)?;
    // A field given one value is fixed, not plotted.
    let varying: Vec<&crate::sweep::Axis> = axes.iter().filter(|a| a.values.len() > 1).collect();
    match varying.as_slice() {
        [] => sweep_lines(&axes[0], mode, summary, bands, path).map_err(fail),
        [x] => sweep_lines(x, mode, summary, bands, path).map_err(fail),
        [x, y] => sweep_heatmap(x, y, mode, summary, path).map_err(fail),
        _ => Ok(()),
    }
}

/// What a sweep plot shows per cell.
type CellValue = Box<dyn Fn(&crate::sweep::CellSummary) -> f64>;

/// `(label, colour, dashed, points (x, mean, lo, hi))` of each line.
type Line = (String, RGBColor, bool, Vec<(f64, f64, f64, f64)>);

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
];

fn sweep_lines(
    axis: &crate::sweep::Axis,
    mode: crate::sweep::SweepMode,
    summary: &crate::sweep::SweepSummary,
    bands: &crate::sweep::SingleBands,
    path: &Path,
) -> Result<(), String> {
    let field = &axis.field;
    let mut lines: Vec<Line> = Vec::new();
    let xs: Vec<f64> = summary.cells.iter().map(|c| c.set[field]).collect();
    match mode {
        crate::sweep::SweepMode::Singles => {
            let names = crate::sweep::single_names(summary);
            for (k, name) in names.iter().enumerate() {
                for (which, dashed) in [(1usize, false), (0usize, true)] {
                    let points = summary
                        .cells
                        .iter()
                        .zip(bands)
                        .zip(&xs)
                        .map(|((c, b), &x)| {
                            let s = &c.singles.as_ref().expect("singles mode")[name];
                            let mean = if which == 1 {
                                s.own_inverse
                            } else {
                                s.zero_shot
                            };
                            let [lo, hi] = b[name][which];
                            (x, mean, lo, hi)
                        })
                        .collect();
                    let label = format!(
                        "{name} {}",
                        if which == 1 {
                            "own inverse"
                        } else {
                            "zero shot"
                        }
                    );
                    lines.push((label, PALETTE[k % PALETTE.len()], dashed, points));
                }
            }
        }
        crate::sweep::SweepMode::Arms => {
            let arms: Vec<ArmKind> = summary.cells[0]
                .arms
                .as_ref()
                .map(|a| a.keys().copied().collect())
                .unwrap_or_default();
            for (k, arm) in arms.iter().enumerate() {
                let points = summary
                    .cells
                    .iter()
                    .zip(&xs)
                    .map(|(c, &x)| {
                        let a = &c.arms.as_ref().expect("arms mode")[arm];
                        (x, a.success_mean, a.ci95_bootstrap[0], a.ci95_bootstrap[1])
                    })
                    .collect();
                lines.push((
                    arm.key().replace('_', " "),
                    PALETTE[k % PALETTE.len()],
                    false,
                    points,
                ));
            }
        }
    }
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5 * lo.abs().max(1.0)
    };
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let title = format!(
        "{}: {} over {} ({} seeds, 95% bootstrap CI)",
        summary.protocol,
        match mode {
            crate::sweep::SweepMode::Singles => "singles",
            crate::sweep::SweepMode::Arms => "held-out arms",
        },
        field,
        summary.seeds.len()
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(50)
        .build_cartesian_2d((lo - pad)..(hi + pad), -0.02..1.05f64)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(field.as_str())
        .y_desc("success rate")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    for (label, colour, dashed, points) in &lines {
        let style = if *dashed {
            colour.mix(0.5).stroke_width(2)
        } else {
            colour.stroke_width(2)
        };
        chart
            .draw_series(LineSeries::new(points.iter().map(|p| (p.0, p.1)), style))
            .map_err(|e| e.to_string())?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
        chart
            .draw_series(
                points
                    .iter()
                    .map(|&(x, m, l, h)| ErrorBar::new_vertical(x, l, m, h, style, 8)),
            )
            .map_err(|e| e.to_string())?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

fn sweep_heatmap(
    fx: &crate::sweep::Axis,
    fy: &crate::sweep::Axis,
    mode: crate::sweep::SweepMode,
    summary: &crate::sweep::SweepSummary,
    path: &Path,
) -> Result<(), String> {
    let (what, value): (String, CellValue) = match mode {
        crate::sweep::SweepMode::Singles => {
            let name = summary.cells[0]
                .singles
                .as_ref()
                .and_then(|s| {
                    s.keys()
                        .find(|k| *k == "dyn")
                        .or_else(|| s.keys().next())
                        .cloned()
                })
                .unwrap_or_default();
            let key = name.clone();
            (
                format!("{name} own inverse"),
                Box::new(move |c| c.singles.as_ref().map_or(f64::NAN, |s| s[&key].own_inverse)),
            )
        }
        crate::sweep::SweepMode::Arms => (
            "compose".to_string(),
            Box::new(|c| {
                c.arms
                    .as_ref()
                    .and_then(|a| a.get(&ArmKind::Compose))
                    .map_or(f64::NAN, |a| a.success_mean)
            }),
        ),
    };
    let (nx, ny) = (fx.values.len(), fy.values.len());
    let root =
        BitMapBackend::new(path, (170 + 100 * nx as u32, 140 + 60 * ny as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let caption = format!(
        "{}: {what} ({} seeds)",
        summary.protocol,
        summary.seeds.len()
    );
    // Cells are in grid order, the later field varying faster; fixed fields have one value.
    let cell = |i: usize, j: usize| {
        let v = value(summary.cells.get(i * ny + j)?);
        let t = if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let colour = RGBColor(
            (255.0 * (1.0 - t)) as u8,
            (90.0 + 110.0 * t) as u8,
            (90.0 + 40.0 * t) as u8,
        );
        Some((colour, format!("{v:.2}")))
    };
    grid_heatmap(
        &root,
        &caption,
        (&fx.field, &fx.values),
        (&fy.field, &fy.values),
        &cell,
    )?;
    root.present().map_err(|e| e.to_string())
}

/// A grid of coloured cells with a centred label each; `cell(i, j)` gives the colour and
/// label at column `i` (value `x.1[i]`) and row `j` (value `y.1[j]`).
fn grid_heatmap<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    x: (&str, &[f64]),
    y: (&str, &[f64]),
    cell: &dyn Fn(usize, usize) -> Option<(RGBColor, String)>,
) -> Result<(), String> {
    let (nx, ny) = (x.1.len(), y.1.len());
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        // A segmented 0..n has n + 1 segments: the last cell is at n - 1.
        .build_cartesian_2d(
            (0..nx.saturating_sub(1)).into_segmented(),
            (0..ny.saturating_sub(1)).into_segmented(),
        )
        .map_err(|e| e.to_string())?;
    let label = |values: &[f64], v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) => values.get(*i).map(|v| v.to_string()).unwrap_or_default(),
        _ => String::new(),
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x.0)
        .y_desc(y.0)
        .x_labels(nx)
        .y_labels(ny)
        .x_label_formatter(&|v| label(x.1, v))
        .y_label_formatter(&|v| label(y.1, v))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    let centred = ("sans-serif", 13)
        .into_font()
        .into_text_style(area)
        .pos(Pos::new(HPos::Center, VPos::Center));
    for i in 0..nx {
        for j in 0..ny {
            let Some((colour, text)) = cell(i, j) else {
                continue;
            };
            let corners = [
                (SegmentValue::Exact(i), SegmentValue::Exact(j)),
                (SegmentValue::Exact(i + 1), SegmentValue::Exact(j + 1)),
            ];
            chart
                .draw_series([
                    Rectangle::new(corners.clone(), colour.filled()),
                    Rectangle::new(corners, RGBColor(200, 200, 200).stroke_width(1)),
                ])
                .map_err(|e| e.to_string())?;
            chart
                .draw_series([Text::new(
                    text,
                    (SegmentValue::CenterOf(i), SegmentValue::CenterOf(j)),
                    centred.clone(),
                )])
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// The delay protocols' figure (paper Fig. 4): left, the open-loop L2 distance between the
/// command streams of the two orders, per pair (mean over seeds, with the seeds' range);
/// right, closed-loop success on policy × delay per order, beside the Abelian ablation,
/// policy only and the oracle.
///
/// `open_loop` is the left panel's bars: per pair, its label and the mean over seeds with
/// the seeds' range (`(label, mean, lo, hi)`).
pub fn delay_stress(
    summary: &Summary,
    open_loop: &[(String, f64, f64, f64)],
    path: &Path,
) -> Result<(), EvalError> {
    let fail = |reason: String| EvalError::Figure {
        path: path.to_path_buf(),
        reason,
    };
    ensure_font().map_err(fail)?;
    let root = BitMapBackend::new(path, (1000, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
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
        .map_err(|e| fail(e.to_string()))?;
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
        .map_err(|e| fail(e.to_string()))?;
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
        .map_err(|e| fail(e.to_string()))?;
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
        .map_err(|e| fail(e.to_string()))?;

    // Right: closed-loop success on policy × delay.
    let arms = [
        ArmKind::OrderedCompose,
        ArmKind::OrderedComposePolDyn,
        ArmKind::Compose,
        ArmKind::PolicyOnly,
        ArmKind::OracleMixed,
    ];
    let labels = ["dyn→pol", "pol→dyn", "Abelian", "policy only", "oracle"];
    let values: Vec<f64> = arms
        .iter()
        .map(|a| {
            summary
                .arms
                .get(a)
                .and_then(|s| s.per_mix.get(&csa_core::Mask::POLICY_DYNAMICS).copied())
                .unwrap_or(0.0)
        })
        .collect();
    let mut chart = ChartBuilder::on(&right)
        .caption(
            format!("closed loop on pol+dyn ({} seeds)", summary.n_seeds),
            ("sans-serif", 16),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((0..arms.len() - 1).into_segmented(), 0.0..1.05f64)
        .map_err(|e| fail(e.to_string()))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc("success rate")
        .x_label_formatter(&|x| match x {
            SegmentValue::CenterOf(i) => labels.get(*i).map(|l| l.to_string()).unwrap_or_default(),
            _ => String::new(),
        })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| fail(e.to_string()))?;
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
        .map_err(|e| fail(e.to_string()))?;
    root.present().map_err(|e| fail(e.to_string()))
}

/// The phase diagram (`phase.png`): two heatmaps over the two swept fields, compose − the best
/// non-compositional arm (left) and compose − oracle (right); each cell shows the mean
/// difference over seeds and its mark (GO, NO-GO, ? for undecided).
pub fn phase_diagram(diagram: &crate::phase::PhaseDiagram, path: &Path) -> Result<(), EvalError> {
    let fail = |reason: String| EvalError::Figure {
        path: path.to_path_buf(),
        reason,
    };
    ensure_font().map_err(fail)?;
    phase_panels(diagram, path).map_err(fail)
}

fn phase_panels(diagram: &crate::phase::PhaseDiagram, path: &Path) -> Result<(), String> {
    use crate::phase::{Mark, PhaseCell};
    let (ny, nx) = (diagram.values[0].len(), diagram.values[1].len());
    let panel = (170 + 110 * nx as u32, 150 + 56 * ny as u32);
    let root = BitMapBackend::new(path, (2 * panel.0, panel.1 + 36)).into_drawing_area();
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
    root.present().map_err(|e| e.to_string())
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
}
