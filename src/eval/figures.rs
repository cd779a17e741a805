//! Fig 5 of the paper: accuracy, FNR and FPR per detector as bars with ±1
//! standard-deviation error bars (over episodes), three panels. Figures 2–4
//! come from [`crate::plot`]; this adds the bar chart with the same
//! embedded font.

use std::path::Path;

use plotters::prelude::*;

use crate::plot::{PlotError, draw_err, register_font};

/// One detector's bars: (mean, std) of accuracy, FNR, FPR.
#[derive(Debug, Clone, PartialEq)]
pub struct Bars {
    /// Detector label.
    pub label: String,
    /// (mean, std) of accuracy.
    pub accuracy: (f64, f64),
    /// (mean, std) of the false-negative rate.
    pub fnr: (f64, f64),
    /// (mean, std) of the false-positive rate.
    pub fpr: (f64, f64),
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Draw Fig 5 into `path`.
///
/// # Errors
/// [`PlotError`] if `bars` is empty or the PNG cannot be written.
pub fn detection_bars(path: &Path, title: &str, bars: &[Bars]) -> Result<(), PlotError> {
    if bars.is_empty() {
        return Err(PlotError::Empty {
            path: path.display().to_string(),
        });
    }
    register_font()?;
    let root = BitMapBackend::new(path, (1500, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let (top, body) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 22))
        .map_err(|e| draw_err(path, e))?;
    let panels = body.split_evenly((1, 3));
    let names = ["accuracy", "false-negative rate", "false-positive rate"];
    for (k, panel) in panels.iter().enumerate() {
        let vals: Vec<(f64, f64)> = bars
            .iter()
            .map(|b| match k {
                0 => b.accuracy,
                1 => b.fnr,
                _ => b.fpr,
            })
            .map(|(m, s)| {
                (
                    if m.is_finite() { m } else { 0.0 },
                    if s.is_finite() { s } else { 0.0 },
                )
            })
            .collect();
        let yhi = vals
            .iter()
            .map(|(m, s)| m + s)
            .fold(0.0f64, f64::max)
            .max(0.05)
            * 1.1;
        let n = bars.len();
        let mut chart = ChartBuilder::on(panel)
            .caption(names[k], ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(60)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..n as f64, 0f64..yhi.min(1.2))
            .map_err(|e| draw_err(path, e))?;
        let labels: Vec<String> = bars.iter().map(|b| b.label.clone()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - i as f64 - 0.5).abs() < 0.01 {
                    labels.get(i).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(|e| draw_err(path, e))?;
        for (i, (m, s)) in vals.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            let x0 = i as f64 + 0.15;
            let x1 = i as f64 + 0.85;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, 0.0), (x1, *m)],
                    c.mix(0.8).filled(),
                )))
                .map_err(|e| draw_err(path, e))?;
            let xc = i as f64 + 0.5;
            chart
                .draw_series(std::iter::once(ErrorBar::new_vertical(
                    xc,
                    (m - s).max(0.0),
                    *m,
                    m + s,
                    BLACK.stroke_width(2),
                    10,
                )))
                .map_err(|e| draw_err(path, e))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{m:.3}"),
                    (x0, (m + s).min(yhi.min(1.2)) + yhi * 0.02),
                    ("sans-serif", 12),
                )))
                .map_err(|e| draw_err(path, e))?;
        }
    }
    root.present().map_err(|e| draw_err(path, e))
}
