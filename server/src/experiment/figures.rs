//! Figures of `softbci experiment` in the style of the paper's Figs. 4, 5 and 7: end-effector x and
//! y over time with the attractor and the setpoint (or the button), the configuration q and the
//! actuation φ. Each figure is written as SVG and PNG with `plotters` (pure Rust; the labels use
//! the embedded DejaVu Sans, registered once per process).

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, anyhow};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use softbci_core::offline::runner::{Trace, TraceSample};

/// DejaVu Sans 2.37 (Bitstream Vera licence, `server/assets/fonts/LICENSE-DejaVu.txt`).
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
pub(crate) const FAMILY: &str = "sans-serif";

pub(crate) fn register_font() -> anyhow::Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(anyhow!("the embedded font could not be loaded"))
    }
}

pub(crate) const SIZE: (u32, u32) = (1000, 640);
pub(crate) const EE: RGBColor = RGBColor(31, 90, 180);
pub(crate) const ATTRACTOR: RGBColor = RGBColor(3, 128, 82);
pub(crate) const GOAL: RGBColor = RGBColor(200, 30, 30);
pub(crate) const PHI2: RGBColor = RGBColor(230, 120, 20);
const STEP_LINE: RGBColor = RGBColor(190, 190, 190);

/// Which figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Figure {
    /// x and y over time with attractor and setpoint (paper Figs. 4/5), or with the button goal
    /// and the contact force (Fig. 7).
    Position,
    /// q over time.
    Configuration,
    /// φ over time.
    Actuation,
}

impl Figure {
    /// File name without extension.
    pub(crate) fn stem(self) -> &'static str {
        match self {
            Figure::Position => "fig_xy",
            Figure::Configuration => "fig_q",
            Figure::Actuation => "fig_phi",
        }
    }
}

/// What the figures show about the run.
#[derive(Debug, Clone)]
pub struct FigureContext {
    /// Title line.
    pub title: String,
    /// ADL run: draw the contact force and spray intervals.
    pub adl: Option<AdlFigure>,
    /// Success radius, m (the band drawn around the setpoint).
    pub radius_m: f64,
}

/// ADL-specific figure data.
#[derive(Debug, Clone, Copy)]
pub struct AdlFigure {
    /// Force at which the button sprays, N.
    pub spray_force_n: f64,
}

/// Fills the figure white and draws its title; returns the area below the title.
pub(crate) fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> anyhow::Result<DrawingArea<DB, Shift>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    root.titled(title, (FAMILY, 20)).map_err(|e| anyhow!("{e}"))
}

/// Draws the chart's legend in the figures' style (`position` None: plotters' default).
pub(crate) fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: Option<SeriesLabelPosition>,
    font_px: u32,
) -> anyhow::Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: plotters::coord::CoordTranslate,
{
    let mut style = chart.configure_series_labels();
    style
        .label_font((FAMILY, font_px))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3));
    if let Some(p) = position {
        style.position(p);
    }
    style.draw().map_err(|e| anyhow!("{e}"))
}

/// A figure that can be drawn on any plotters backend (SVG for files and the session report's
/// inline figures, PNG for files).
pub(crate) trait Plot {
    /// File name without extension.
    fn stem(&self) -> String;
    /// Size in pixels.
    fn size(&self) -> (u32, u32) {
        SIZE
    }
    /// Draws the figure.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static;
}

/// The figure as an SVG document.
pub(crate) fn svg_of(plot: &impl Plot) -> anyhow::Result<String> {
    register_font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, plot.size()).into_drawing_area();
        plot.draw(&root)?;
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    Ok(svg)
}

/// Writes the figure as `<stem>.svg` and `<stem>.png` into `dir`; returns the files.
pub(crate) fn write_svg_png(dir: &Path, plot: &impl Plot) -> anyhow::Result<Vec<PathBuf>> {
    let svg_path = dir.join(format!("{}.svg", plot.stem()));
    std::fs::write(&svg_path, svg_of(plot)?)
        .with_context(|| format!("writing {}", svg_path.display()))?;
    let png_path = dir.join(format!("{}.png", plot.stem()));
    {
        let root = BitMapBackend::new(&png_path, plot.size()).into_drawing_area();
        plot.draw(&root)?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e}", png_path.display()))?;
    }
    Ok(vec![svg_path, png_path])
}

/// One of the run figures of a trace.
pub(crate) struct TracePlot<'a> {
    /// Which.
    pub fig: Figure,
    /// The run.
    pub trace: &'a Trace,
    /// What the figures show about it.
    pub ctx: &'a FigureContext,
}

impl Plot for TracePlot<'_> {
    fn stem(&self) -> String {
        self.fig.stem().to_owned()
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        draw(root, self.fig, self.trace, self.ctx)
    }
}

/// The three run figures, in order.
pub(crate) const TRACE_FIGURES: [Figure; 3] =
    [Figure::Position, Figure::Configuration, Figure::Actuation];

/// Writes every figure of the run as SVG and PNG into `dir`; returns the files written.
///
/// # Errors
/// If a figure cannot be drawn or written.
pub fn write_all(dir: &Path, trace: &Trace, ctx: &FigureContext) -> anyhow::Result<Vec<PathBuf>> {
    register_font()?;
    if trace.samples.is_empty() {
        return Ok(Vec::new());
    }
    let mut files = Vec::new();
    for fig in TRACE_FIGURES {
        files.extend(write_svg_png(dir, &TracePlot { fig, trace, ctx })?);
    }
    Ok(files)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: Figure,
    trace: &Trace,
    ctx: &FigureContext,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let title = match fig {
        Figure::Position => format!("{} — end effector, attractor and goal", ctx.title),
        Figure::Configuration => format!("{} — configuration q", ctx.title),
        Figure::Actuation => format!("{} — actuation φ", ctx.title),
    };
    let body = titled(root, &title)?;
    let s = &trace.samples;
    match fig {
        Figure::Position => {
            let rows = if ctx.adl.is_some() { 3 } else { 2 };
            let areas = body.split_evenly((rows, 1));
            for (axis, area) in areas.iter().take(2).enumerate() {
                position_panel(area, trace, ctx, axis)?;
            }
            if let (Some(adl), Some(area)) = (ctx.adl, areas.get(2)) {
                force_panel(area, s, adl)?;
            }
        }
        Figure::Configuration => {
            let areas = body.split_evenly((3, 1));
            let names = ["κ_b [rad/m]", "σ_sh [-]", "σ_a [-]"];
            for (i, area) in areas.iter().enumerate() {
                let pts: Vec<(f64, f64)> = s.iter().map(|p| (p.t_secs, p.q[i])).collect();
                line_panel(area, trace, names[i], &[("q", EE, pts)])?;
            }
        }
        Figure::Actuation => {
            let p1: Vec<(f64, f64)> = s.iter().map(|p| (p.t_secs, p.phi_rad[0])).collect();
            let p2: Vec<(f64, f64)> = s.iter().map(|p| (p.t_secs, p.phi_rad[1])).collect();
            line_panel(&body, trace, "φ [rad]", &[("φ₁", EE, p1), ("φ₂", PHI2, p2)])?;
        }
    }
    Ok(())
}

fn time_range(s: &[TraceSample]) -> Range<f64> {
    let t0 = s.first().map_or(0.0, |p| p.t_secs.min(0.0));
    let t1 = s.last().map_or(1.0, |p| p.t_secs).max(t0 + 1e-3);
    t0..t1
}

pub(crate) fn padded(lo: f64, hi: f64) -> Range<f64> {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let pad = ((hi - lo) * 0.08).max(1e-6);
    (lo - pad)..(hi + pad)
}

pub(crate) fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        if v.is_finite() {
            (lo.min(v), hi.max(v))
        } else {
            (lo, hi)
        }
    })
}

/// A chart of `y_desc` over time, its mesh drawn.
fn time_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    x: Range<f64>,
    y: Range<f64>,
    y_desc: &str,
) -> anyhow::Result<TimeChart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(60)
        .build_cartesian_2d(x, y)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_desc)
        .label_style((FAMILY, 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(chart)
}

/// The step boundaries as vertical lines over the chart's height.
fn step_lines<DB: DrawingBackend>(
    chart: &mut TimeChart<'_, DB>,
    trace: &Trace,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let y_range = chart.y_range();
    for t in &trace.step_starts_secs {
        chart
            .draw_series(LineSeries::new(
                [(*t, y_range.start), (*t, y_range.end)],
                STEP_LINE.stroke_width(1),
            ))
            .map_err(|e| anyhow!("{e}"))?;
    }
    Ok(())
}

type TimeChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// One coordinate (0 = x, 1 = y) in mm over time: end effector, attractor, goal with the success
/// band, step boundaries.
fn position_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    trace: &Trace,
    ctx: &FigureContext,
    axis: usize,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let s = &trace.samples;
    let mm = |v: f64| v * 1e3;
    let (lo, hi) = span(s.iter().flat_map(|p| {
        [
            mm(p.ee_m[axis]),
            mm(p.attractor_m[axis]),
            p.goal_m.map_or(f64::NAN, |g| mm(g[axis])),
        ]
    }));
    let name = if axis == 0 { "x [mm]" } else { "y [mm]" };
    let mut chart = time_chart(area, time_range(s), padded(lo, hi), name)?;
    step_lines(&mut chart, trace)?;
    // The goal as a piecewise-constant line with its success band (setpoint runs).
    let goal: Vec<(f64, f64)> = s
        .iter()
        .filter_map(|p| p.goal_m.map(|g| (p.t_secs, mm(g[axis]))))
        .collect();
    if ctx.adl.is_none() && !goal.is_empty() {
        let r = mm(ctx.radius_m);
        let band: Vec<(f64, f64)> = goal
            .iter()
            .map(|(t, g)| (*t, g + r))
            .chain(goal.iter().rev().map(|(t, g)| (*t, g - r)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, GOAL.mix(0.12).filled())))
            .map_err(|e| anyhow!("{e}"))?;
    }
    let series: [Series<'_>; 3] = [
        (
            if ctx.adl.is_some() {
                "button goal"
            } else {
                "setpoint"
            },
            GOAL,
            goal,
        ),
        (
            "attractor",
            ATTRACTOR,
            s.iter()
                .map(|p| (p.t_secs, mm(p.attractor_m[axis])))
                .collect(),
        ),
        (
            "end effector",
            EE,
            s.iter().map(|p| (p.t_secs, mm(p.ee_m[axis]))).collect(),
        ),
    ];
    for (label, color, pts) in series {
        if pts.is_empty() {
            continue;
        }
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    legend(&mut chart, Some(SeriesLabelPosition::UpperRight), 12)?;
    Ok(())
}

/// Normal force with the spray threshold and the spray intervals shaded (ADL).
fn force_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &[TraceSample],
    adl: AdlFigure,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (_, hi) = span(s.iter().map(|p| p.force_n));
    let hi = hi.max(adl.spray_force_n * 1.5);
    let mut chart = time_chart(area, time_range(s), 0.0..hi * 1.08, "button force [N]")?;
    // Spray intervals.
    let mut start: Option<f64> = None;
    let mut spans = Vec::new();
    for p in s {
        match (p.spraying, start) {
            (true, None) => start = Some(p.t_secs),
            (false, Some(t0)) => {
                spans.push((t0, p.t_secs));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(t0), Some(last)) = (start, s.last()) {
        spans.push((t0, last.t_secs));
    }
    chart
        .draw_series(
            spans.iter().map(|(a, b)| {
                Rectangle::new([(*a, 0.0), (*b, hi * 1.08)], GOAL.mix(0.12).filled())
            }),
        )
        .map_err(|e| anyhow!("{e}"))?
        .label("spraying")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], GOAL.mix(0.12).filled()));
    let th = adl.spray_force_n;
    let t = time_range(s);
    chart
        .draw_series(LineSeries::new(
            [(t.start, th), (t.end, th)],
            GOAL.stroke_width(1),
        ))
        .map_err(|e| anyhow!("{e}"))?
        .label("spray threshold")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], GOAL.stroke_width(1)));
    chart
        .draw_series(LineSeries::new(
            s.iter().map(|p| (p.t_secs, p.force_n)),
            EE.stroke_width(2),
        ))
        .map_err(|e| anyhow!("{e}"))?
        .label("normal force")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], EE.stroke_width(2)));
    legend(&mut chart, Some(SeriesLabelPosition::UpperLeft), 12)?;
    Ok(())
}

pub(crate) type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

pub(crate) fn line_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    trace: &Trace,
    y_desc: &str,
    series: &[Series<'_>],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (lo, hi) = span(
        series
            .iter()
            .flat_map(|(_, _, p)| p.iter().map(|(_, v)| *v)),
    );
    let mut chart = time_chart(area, time_range(&trace.samples), padded(lo, hi), y_desc)?;
    step_lines(&mut chart, trace)?;
    for (label, color, pts) in series {
        let color = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?
            .label(*label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    if series.len() > 1 {
        legend(&mut chart, None, 12)?;
    }
    Ok(())
}
