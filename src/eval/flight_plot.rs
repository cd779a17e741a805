//! A picture of one flight log's run ([`super::reallogs::LogRun`] with its trace), so
//! a person can see why the monitor alarmed or did not: top, the `ins` check's
//! statistic s_t with the calibrated nominal level μ0 and the band μ0 ± 3·√c·σ0 that
//! BOCPD measures a shift against (it alarms when its most probable run length drops
//! to τ), the ticks where the check could not run shaded grey; bottom, the horizontal
//! distance between the GNSS fix and the companion filter's estimate (small while
//! the filter is aided; after the alarm's rollback it shows what the spoofer drags).
//! The attack onset and the alarm are vertical lines on both.

use std::path::Path;

use plotters::prelude::*;

use super::reallogs::LogRun;
use crate::plot::{PlotError, draw_err, register_font};

/// The calibrated nominal level of s_t: μ0 and the band's half-width 3·√c·σ0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalBand {
    /// μ0.
    pub mu0: f64,
    /// 3·√c·σ0.
    pub half_width: f64,
}

/// Draw `run` (its trace) to `path` (PNG, 1000 × 700).
///
/// # Errors
/// [`PlotError::Empty`] for a run without a trace, or the PNG cannot be written.
pub fn draw(path: &Path, run: &LogRun, band: Option<NominalBand>) -> Result<(), PlotError> {
    if run.trace.is_empty() {
        return Err(PlotError::Empty {
            path: path.display().to_string(),
        });
    }
    register_font()?;
    let t0 = run.first_fix_us;
    let secs = |t: u64| (t as f64 - t0 as f64) * 1e-6;
    let x0 = secs(run.trace.first().map_or(t0, |p| p.t_us)).min(0.0);
    let x1 = secs(run.trace.last().map_or(t0, |p| p.t_us)).max(x0 + 1.0);
    let stat_max = run
        .trace
        .iter()
        .filter_map(|p| p.statistic)
        .fold(band.map_or(2.0, |b| b.mu0 + 1.5 * b.half_width), f64::max)
        .min(1e4);
    let off_max = run
        .trace
        .iter()
        .filter_map(|p| p.gnss_minus_inertial_m)
        .fold(1.0, f64::max)
        .min(1e5);
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let (top, bottom) = root.split_vertically(380);
    let title = format!("{} — {}", run.log, run.attack);
    let mut chart = ChartBuilder::on(&top)
        .caption(&title, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, 0f64..stat_max * 1.05)
        .map_err(|e| draw_err(path, e))?;
    chart
        .configure_mesh()
        .y_desc("ins statistic s_t")
        .label_style(("sans-serif", 14))
        .light_line_style(BLACK.mix(0.03))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    // The ticks the check could not run: grey columns.
    let dt = 0.2;
    chart
        .draw_series(run.trace.iter().filter(|p| !p.available).map(|p| {
            let x = secs(p.t_us);
            Rectangle::new(
                [(x, 0.0), (x + dt, stat_max * 1.05)],
                BLACK.mix(0.08).filled(),
            )
        }))
        .map_err(|e| draw_err(path, e))?
        .label("ins unavailable")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], BLACK.mix(0.15).filled()));
    if let Some(b) = band {
        for (y, label) in [
            (b.mu0, "μ0 (nominal, calibrated)"),
            (b.mu0 + b.half_width, "μ0 ± 3·√c·σ0"),
        ] {
            chart
                .draw_series(LineSeries::new([(x0, y), (x1, y)], GREEN.mix(0.8)))
                .map_err(|e| draw_err(path, e))?
                .label(label)
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREEN.mix(0.8)));
        }
    }
    let stat = run
        .trace
        .iter()
        .filter_map(|p| p.statistic.map(|s| (secs(p.t_us), s.min(stat_max))));
    chart
        .draw_series(LineSeries::new(stat, BLUE.stroke_width(1)))
        .map_err(|e| draw_err(path, e))?
        .label("s_t")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    marks(&mut chart, run, stat_max * 1.05, path)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    let mut lower = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, 0f64..off_max * 1.05)
        .map_err(|e| draw_err(path, e))?;
    lower
        .configure_mesh()
        .x_desc("seconds after the first 3-D fix")
        .y_desc("|GNSS − inertial|, m")
        .label_style(("sans-serif", 14))
        .light_line_style(BLACK.mix(0.03))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    let off = run.trace.iter().filter_map(|p| {
        p.gnss_minus_inertial_m
            .map(|m| (secs(p.t_us), m.min(off_max)))
    });
    lower
        .draw_series(LineSeries::new(off, RED.stroke_width(1)))
        .map_err(|e| draw_err(path, e))?;
    marks(&mut lower, run, off_max * 1.05, path)?;
    root.present().map_err(|e| draw_err(path, e))
}

/// The onset (black) and the alarm (red) as vertical lines.
fn marks<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    run: &LogRun,
    y_max: f64,
    path: &Path,
) -> Result<(), PlotError> {
    if let Some(o) = run.onset_s {
        chart
            .draw_series(LineSeries::new(
                [(o, 0.0), (o, y_max)],
                BLACK.stroke_width(2),
            ))
            .map_err(|e| draw_err(path, e))?
            .label("attack onset")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    if let Some(a) = run.alarm_s {
        chart
            .draw_series(LineSeries::new([(a, 0.0), (a, y_max)], RED.stroke_width(2)))
            .map_err(|e| draw_err(path, e))?
            .label("alarm")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
    }
    Ok(())
}
