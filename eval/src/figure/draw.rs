//! What every figure shares: the font, drawing one chart as PNG and SVG with its CSV, and
//! the labelled heatmap grid.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::EvalError;
use crate::csv::Table;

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

/// A figure that draws on any plotters backend, so one drawing gives the PNG and the SVG.
pub(super) trait Chart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Draws `chart` at `size` into `path` (a PNG) and into the same stem with `.svg`, and
/// writes `data`, what it shows, to the stem with `.csv`.
pub(super) fn write_figure(
    path: &Path,
    size: (u32, u32),
    chart: &impl Chart,
    data: &Table,
) -> Result<(), EvalError> {
    let fail = |path: &Path, reason: String| EvalError::Figure {
        path: path.to_path_buf(),
        reason,
    };
    ensure_font().map_err(|e| fail(path, e))?;
    let png = BitMapBackend::new(path, size).into_drawing_area();
    chart.draw(&png).map_err(|e| fail(path, e))?;
    png.present().map_err(|e| fail(path, e.to_string()))?;
    drop(png);
    let svg_path = path.with_extension("svg");
    let svg = SVGBackend::new(&svg_path, size).into_drawing_area();
    chart.draw(&svg).map_err(|e| fail(&svg_path, e))?;
    svg.present().map_err(|e| fail(&svg_path, e.to_string()))?;
    drop(svg);
    crate::results::write_atomic(&path.with_extension("csv"), data.to_text().as_bytes())
}

/// A grid of coloured cells with a centred label each; `cell(i, j)` gives the colour and
/// label at column `i` (value `x.1[i]`) and row `j` (value `y.1[j]`).
pub(super) fn grid_heatmap<DB: DrawingBackend>(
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
