//! A sweep's figure (`sweep.png`, `sweep.svg`) and its CSV (`sweep.csv`).

use std::path::Path;

use csa_core::ArmKind;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::draw::{Chart, grid_heatmap, write_figure};
use crate::EvalError;
use crate::csv::{Table, float};

/// A sweep's figure: for one field, each single's own inverse and zero shot (singles mode)
/// or each arm's success (arms mode) against the field's value, with 95% bootstrap
/// intervals; for two fields, a heatmap of the dynamics single's own inverse (singles) or
/// of compose (arms), each cell labelled. More fields draw nothing (`sweep.md` has them).
///
/// Its CSV has a row per cell and line, whichever the figure draws: the swept fields, then
/// `mix` (the single, or `held_out` for an arm's mean over the held-out mixes), `arm`
/// (`zero_shot` and `own_inverse` for a single), `mean`, `ci95_bootstrap_lo`,
/// `ci95_bootstrap_hi`.
pub fn sweep_plot(
    axes: &[crate::sweep::Axis],
    mode: crate::sweep::SweepMode,
    summary: &crate::sweep::SweepSummary,
    bands: &crate::sweep::SingleBands,
    path: &Path,
) -> Result<(), EvalError> {
    // A field given one value is fixed, not plotted.
    let varying: Vec<&crate::sweep::Axis> = axes.iter().filter(|a| a.values.len() > 1).collect();
    let data = || sweep_data(mode, summary, bands);
    match varying.as_slice() {
        [] => sweep_lines(&axes[0], mode, summary, bands, path, &data()),
        [x] => sweep_lines(x, mode, summary, bands, path, &data()),
        [x, y] => sweep_heatmap(x, y, mode, summary, path, &data()),
        _ => Ok(()),
    }
}

/// The CSV of [`sweep_plot`].
fn sweep_data(
    mode: crate::sweep::SweepMode,
    summary: &crate::sweep::SweepSummary,
    bands: &crate::sweep::SingleBands,
) -> Table {
    let mut header = summary.fields.clone();
    header.extend(
        [
            "mix",
            "arm",
            "mean",
            "ci95_bootstrap_lo",
            "ci95_bootstrap_hi",
        ]
        .map(String::from),
    );
    let mut data = Table::new(header);
    for (k, cell) in summary.cells.iter().enumerate() {
        let mut row = |mix: &str, arm: &str, mean: f64, [lo, hi]: [f64; 2]| {
            let mut row: Vec<String> = summary.fields.iter().map(|f| float(cell.set[f])).collect();
            row.extend([mix.into(), arm.into(), float(mean), float(lo), float(hi)]);
            data.push(row);
        };
        match mode {
            crate::sweep::SweepMode::Singles => {
                for name in crate::sweep::single_names(summary) {
                    let s = &cell.singles.as_ref().expect("singles mode")[&name];
                    let band = bands[k][&name];
                    row(&name, "zero_shot", s.zero_shot, band[0]);
                    row(&name, "own_inverse", s.own_inverse, band[1]);
                }
            }
            crate::sweep::SweepMode::Arms => {
                for (arm, a) in cell.arms.iter().flatten() {
                    row("held_out", arm.key(), a.success_mean, a.ci95_bootstrap);
                }
            }
        }
    }
    data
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
    data: &Table,
) -> Result<(), EvalError> {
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
    let chart = SweepLines {
        title,
        field,
        x_range: (lo - pad)..(hi + pad),
        lines,
    };
    write_figure(path, (900, 520), &chart, data)
}

struct SweepLines<'a> {
    title: String,
    field: &'a str,
    x_range: std::ops::Range<f64>,
    lines: Vec<Line>,
}

impl Chart for SweepLines<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(50)
            .build_cartesian_2d(self.x_range.clone(), -0.02..1.05f64)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(self.field)
            .y_desc("success rate")
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| e.to_string())?;
        for (label, colour, dashed, points) in &self.lines {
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
            .map_err(|e| e.to_string())
    }
}

fn sweep_heatmap(
    fx: &crate::sweep::Axis,
    fy: &crate::sweep::Axis,
    mode: crate::sweep::SweepMode,
    summary: &crate::sweep::SweepSummary,
    path: &Path,
    data: &Table,
) -> Result<(), EvalError> {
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
    let caption = format!(
        "{}: {what} ({} seeds)",
        summary.protocol,
        summary.seeds.len()
    );
    let chart = SweepHeatmap {
        caption,
        fx,
        fy,
        summary,
        value,
    };
    let size = (170 + 100 * nx as u32, 140 + 60 * ny as u32);
    write_figure(path, size, &chart, data)
}

struct SweepHeatmap<'a> {
    caption: String,
    fx: &'a crate::sweep::Axis,
    fy: &'a crate::sweep::Axis,
    summary: &'a crate::sweep::SweepSummary,
    value: CellValue,
}

impl Chart for SweepHeatmap<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let ny = self.fy.values.len();
        // Cells are in grid order, the later field varying faster; fixed fields have one value.
        let cell = |i: usize, j: usize| {
            let v = (self.value)(self.summary.cells.get(i * ny + j)?);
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
            root,
            &self.caption,
            (&self.fx.field, &self.fx.values),
            (&self.fy.field, &self.fy.values),
            &cell,
        )
    }
}
