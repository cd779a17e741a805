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

/// The drag of the `ins` figure, m/s (one seed of a 1 m/s drag).
pub const INS_FIGURE_DRAG_M_S: f64 = 1.0;

/// Fly the `ins` figure's episode: const-velocity at [`INS_FIGURE_DRAG_M_S`] along
/// the scenario's direction, world seed `seed`, every detector of `ctx`, alarm only
/// (no fallback), the first detector as primary (no latch stops the filter early
/// unless it alarms).
///
/// # Errors
/// [`crate::eval::EvalError`] if a detector or the flight fails.
pub fn fly_ins_track(
    ctx: &crate::eval::EvalContext,
    seed: u64,
) -> Result<crate::eval::episode::EpisodeTrace, crate::eval::EvalError> {
    let mut s = ctx.scenario.clone();
    let v = s.attack.velocity_enu_m_s;
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n > 0.0 {
        s.attack.velocity_enu_m_s = v.map(|x| x / n * INS_FIGURE_DRAG_M_S);
    }
    crate::eval::episode::run_episode(
        &s,
        &ctx.model,
        ctx.model.policy(),
        crate::monitor::detectors::build_all(&ctx.specs)?,
        0,
        crate::monitor::Policy::alarm_only(),
        Some(driftguard_sitl::gnss::AttackKind::ConstVelocity),
        seed,
        ctx.ins,
    )
    .map_err(|source| crate::eval::EvalError::Episode {
        index: usize::MAX,
        seed,
        source,
    })
}

/// What [`chart`] makes: an f64 × f64 cartesian chart.
type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A chart of figures 6 and 7 on `area` over `ranges` (x, y): 12 px margin, label
/// areas of 40 px (x) and 60 px (y), the caption (text, font size) if any, and the
/// mesh drawn with the axis descriptions `descs` (x, y) in 14 px labels.
fn chart<'a, DB: DrawingBackend>(
    path: &Path,
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    caption: Option<(&str, u32)>,
    ranges: (std::ops::Range<f64>, std::ops::Range<f64>),
    descs: (&str, &str),
) -> Result<Chart<'a, DB>, PlotError> {
    let mut builder = ChartBuilder::on(area);
    if let Some((text, size)) = caption {
        builder.caption(text, ("sans-serif", size));
    }
    let mut c = builder
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(ranges.0, ranges.1)
        .map_err(|e| draw_err(path, e))?;
    c.configure_mesh()
        .x_desc(descs.0)
        .y_desc(descs.1)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    Ok(c)
}

/// The upper-left legend of a [`chart`]: translucent white, grey border, 14 px.
fn legend<'a, DB: DrawingBackend + 'a>(
    path: &Path,
    c: &mut Chart<'a, DB>,
) -> Result<(), PlotError> {
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| draw_err(path, e))
}

/// One drawn path: its points (east, north), colour and legend.
type PathSeries<'a> = (&'a Vec<(f64, f64)>, RGBColor, &'a str);

/// One horizontal-path panel (east, north): the series' common bounds padded by
/// 5 m, a caption, the mesh and an upper-left legend (figures 6 and 7).
fn draw_paths<DB: DrawingBackend>(
    path: &Path,
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    caption_size: u32,
    series: &[PathSeries<'_>],
) -> Result<(), PlotError> {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in series.iter().flat_map(|s| s.0.iter()) {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    let pad = 5.0;
    let mut c = chart(
        path,
        area,
        Some((caption, caption_size)),
        ((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad)),
        ("east (m)", "north (m)"),
    )?;
    for &(pts, colour, name) in series {
        c.draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
            .map_err(|e| draw_err(path, e))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    legend(path, &mut c)
}

/// Draw figure 7 (`fig7_fallback.png`): for one test seed of the
/// paper's drift, one panel per fallback (`none`, `ekf-source`, `extnav`) with
/// the true path, the spoofed GNSS fix and the position the tick navigated on.
///
/// # Errors
/// [`PlotError`] if a panel is empty or the PNG cannot be written.
pub fn fallback_paths(
    path: &Path,
    seed: u64,
    panels: &[(&str, &crate::eval::records::Paths)],
) -> Result<(), PlotError> {
    if panels.is_empty() || panels.iter().any(|(_, p)| p.truth.is_empty()) {
        return Err(PlotError::Empty {
            path: path.display().to_string(),
        });
    }
    register_font()?;
    let xy = |p: &[[f32; 2]]| -> Vec<(f64, f64)> {
        p.iter()
            .filter(|q| q[0].is_finite() && q[1].is_finite())
            .map(|q| (f64::from(q[0]), f64::from(q[1])))
            .collect()
    };
    let root = BitMapBackend::new(path, (1500, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let (top, body) = root.split_vertically(40);
    top.titled(
        &format!(
            "The paper's drift, test seed {seed}: true, spoofed and navigated paths per fallback"
        ),
        ("sans-serif", 22),
    )
    .map_err(|e| draw_err(path, e))?;
    let areas = body.split_evenly((1, panels.len()));
    for (area, (name, p)) in areas.iter().zip(panels) {
        let (truth, spoofed, nav) = (xy(&p.truth), xy(&p.spoofed), xy(&p.nav));
        let label = match *name {
            "none" => "navigated on (GNSS)",
            "ekf-source" => "navigated on (GNSS, then autopilot DR)",
            _ => "navigated on (GNSS, then companion)",
        };
        draw_paths(
            path,
            area,
            &format!("fallback: {name}"),
            18,
            &[
                (&truth, COLOURS[0], "true path"),
                (&spoofed, COLOURS[3], "spoofed GNSS fix"),
                (&nav, COLOURS[2], label),
            ],
        )?;
    }
    root.present().map_err(|e| draw_err(path, e))
}

/// Draw the `ins` figure (`fig6_ins.png`): top, the horizontal path (true, the
/// spoofed fix, the `ins` filter's estimate); bottom, the `ins` statistic over the
/// ticks with the onset and `ins`'s first alarm (`ins_alarm`).
///
/// # Errors
/// [`PlotError`] if the trace is empty or the PNG cannot be written.
pub fn draw_ins_track(
    path: &Path,
    tr: &crate::eval::episode::EpisodeTrace,
    ins_alarm: Option<usize>,
) -> Result<(), PlotError> {
    if tr.steps == 0 {
        return Err(PlotError::Empty {
            path: path.display().to_string(),
        });
    }
    register_font()?;
    let finite = |x: &f64| x.is_finite();
    let xy = |p: &[[f64; 3]]| -> Vec<(f64, f64)> {
        p.iter()
            .filter(|q| q[0].is_finite() && q[1].is_finite())
            .map(|q| (q[0], q[1]))
            .collect()
    };
    let (truth, spoofed, est) = (
        xy(&tr.truth_enu_m),
        xy(&tr.perceived_enu_m),
        xy(&tr.ins_estimate_enu_m),
    );
    let smax = tr
        .ins_statistic
        .iter()
        .copied()
        .filter(finite)
        .fold(1.0, f64::max)
        * 1.1;
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let (top, bottom) = root.split_vertically(560);
    draw_paths(
        path,
        &top,
        &format!("ins: a {INS_FIGURE_DRAG_M_S} m/s drag (one test seed): path and statistic"),
        22,
        &[
            (&truth, COLOURS[0], "true path"),
            (&spoofed, COLOURS[3], "spoofed GNSS fix"),
            (&est, COLOURS[2], "ins filter estimate"),
        ],
    )?;
    let n = tr.ins_statistic.len() as f64;
    let mut b = chart(
        path,
        &bottom,
        None,
        (0f64..n.max(1.0), 0f64..smax),
        ("step t (dt = 0.2 s)", "ins statistic s_t"),
    )?;
    b.draw_series(LineSeries::new(
        tr.ins_statistic
            .iter()
            .enumerate()
            .filter(|(_, s)| s.is_finite())
            .map(|(i, s)| (i as f64, *s)),
        COLOURS[4].stroke_width(2),
    ))
    .map_err(|e| draw_err(path, e))?
    .label("s_t (NaN = unavailable, not drawn)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], COLOURS[4].stroke_width(2)));
    for (t, colour, name) in [
        (tr.onset_step, BLACK.mix(0.6), "attack onset"),
        (ins_alarm, RED.mix(0.8), "ins first alarm"),
    ] {
        if let Some(t) = t {
            let x = t as f64;
            b.draw_series(LineSeries::new([(x, 0.0), (x, smax)], colour))
                .map_err(|e| draw_err(path, e))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
    }
    legend(path, &mut b)?;
    root.present().map_err(|e| draw_err(path, e))
}
