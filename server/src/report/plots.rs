//! The report's figures: the experiment CLI's trace figures, labels, timing, ERD/ERS, CV, ICA.

use super::*;

/// The report's figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Fig {
    Trace(Figure),
    Labels,
    Timing,
    Erds,
    Cv,
    Ica,
}

pub(super) struct FigRef<'a> {
    pub(super) fig: Fig,
    pub(super) built: &'a Built,
}

impl Built {
    /// The control session's trace as the experiment CLI's figures draw it (task time from the
    /// protocol's start; empty for other sessions).
    pub fn trace(&self) -> &Trace {
        &self.series.trace
    }

    pub(super) fn figures(&self) -> Vec<(Fig, &'static str)> {
        let mut out = Vec::new();
        if self.report.control.is_some() && !self.series.trace.samples.is_empty() {
            out.push((
                Fig::Trace(Figure::Position),
                "End-effector x and y with the attractor, the setpoint (or the button goal) and \
                 the 2 mm success band; grey lines: step starts.",
            ));
            out.push((
                Fig::Trace(Figure::Configuration),
                "Configuration q = (κ_b, σ_sh, σ_a).",
            ));
            out.push((Fig::Trace(Figure::Actuation), "Commanded twist angles φ."));
            out.push((
                Fig::Labels,
                "Decoded labels, mean per 0.5 s (imagery probability, or 0/1 when the source \
                 gives none; jaw clench 0/1), and the active axis.",
            ));
        }
        if self.report.control.is_some() && !self.series.interval_ms.is_empty() {
            out.push((
                Fig::Timing,
                "Latency from each label's window end to the next actuation command, and the \
                 interval between commands (Engine clock, from the journal).",
            ));
        }
        if let Some(t) = self
            .report
            .calibration
            .as_ref()
            .and_then(|c| c.training.as_ref())
        {
            if !t.erds.is_empty() {
                out.push((Fig::Erds, "ERD/ERS per derivation: band power relative to the fixation baseline, per class and band."));
            }
            out.push((Fig::Cv, "Cross-validated accuracy of each classifier against the paper's acceptance threshold."));
            if t.ica.is_some() {
                out.push((Fig::Ica, "ICA components: scalp pattern on the three derivations, with the artifact rule's numbers."));
            }
        }
        out
    }
}

impl Plot for FigRef<'_> {
    fn stem(&self) -> String {
        match self.fig {
            Fig::Trace(f) => f.stem().into(),
            Fig::Labels => "fig_labels".into(),
            Fig::Timing => "fig_timing".into(),
            Fig::Erds => "fig_erds".into(),
            Fig::Cv => "fig_cv".into(),
            Fig::Ica => "fig_ica".into(),
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        let s = &self.built.series;
        let title = format!("{} ({})", self.built.report.kind, self.built.report.folder);
        match self.fig {
            Fig::Trace(fig) => {
                let ctx = s.ctx.clone().ok_or_else(|| anyhow!("no control data"))?;
                TracePlot {
                    fig,
                    trace: &s.trace,
                    ctx: &ctx,
                }
                .draw(root)
            }
            Fig::Labels => {
                let axis: Vec<(f64, f64)> = s
                    .trace
                    .samples
                    .iter()
                    .map(|p| (p.t_secs, if p.axis == Axis::X { 0.0 } else { 1.0 }))
                    .collect();
                let labels = |f: fn(&(f64, f64, f64)) -> f64| {
                    s.labels.iter().map(|l| (l.0, f(l))).collect::<Vec<_>>()
                };
                stacked(
                    root,
                    &format!("{title} — decoded labels and axis"),
                    &s.trace,
                    [
                        (
                            "label",
                            vec![
                                ("imagery", EE, labels(|l| l.1)),
                                ("clench", GOAL, labels(|l| l.2)),
                            ],
                        ),
                        ("axis (0 = x, 1 = y)", vec![("axis", ATTRACTOR, axis)]),
                    ],
                )
            }
            Fig::Timing => stacked(
                root,
                &format!("{title} — latency and control loop"),
                &s.trace,
                [
                    (
                        "latency [ms]",
                        vec![("window end → command", EE, s.latency_ms.clone())],
                    ),
                    (
                        "command interval [ms]",
                        vec![("interval", PHI2, s.interval_ms.clone())],
                    ),
                ],
            ),
            Fig::Erds | Fig::Cv | Fig::Ica => {
                let t = self
                    .built
                    .report
                    .calibration
                    .as_ref()
                    .and_then(|c| c.training.as_ref())
                    .ok_or_else(|| anyhow!("no training report"))?;
                match self.fig {
                    Fig::Erds => draw_erds(root, &title, t),
                    Fig::Cv => draw_cv(root, &title, t),
                    _ => draw_ica(root, &title, t),
                }
            }
        }
    }
}

/// Two time panels, one above the other, under a title.
fn stacked<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    trace: &Trace,
    panels: [(&str, Vec<figures::Series<'_>>); 2],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = figures::titled(root, title)?;
    for ((y_desc, series), area) in panels.iter().zip(body.split_evenly((2, 1))) {
        figures::line_panel(&area, trace, y_desc, series)?;
    }
    Ok(())
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 90, 180),
    RGBColor(230, 120, 20),
    RGBColor(3, 128, 82),
    RGBColor(200, 30, 30),
    RGBColor(120, 60, 170),
    RGBColor(90, 90, 90),
];

fn draw_erds<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    t: &TrainingReport,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = figures::titled(root, &format!("{title} — ERD/ERS"))?;
    let mut channels: Vec<(usize, String)> = t
        .erds
        .iter()
        .map(|c| (c.channel, c.channel_name.clone()))
        .collect();
    channels.sort();
    channels.dedup();
    let areas = body.split_evenly((1, channels.len().max(1)));
    for ((ch, name), area) in channels.iter().zip(&areas) {
        let curves: Vec<_> = t.erds.iter().filter(|c| c.channel == *ch).collect();
        let (t_lo, t_hi) =
            figures::span(curves.iter().flat_map(|c| c.series.t_secs.iter().copied()));
        let (lo, hi) = figures::span(curves.iter().flat_map(|c| c.series.percent.iter().copied()));
        let mut chart = ChartBuilder::on(area)
            .caption(name, (FAMILY, 15))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(50)
            .build_cartesian_2d(
                figures::padded(t_lo, t_hi),
                figures::padded(lo.min(0.0), hi.max(0.0)),
            )
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("t from cue [s]")
            .y_desc("ERD/ERS [%]")
            .label_style((FAMILY, 12))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (i, c) in curves.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let label = format!(
                "{} {:.0}–{:.0} Hz",
                c.class.name(),
                c.band.lo_hz,
                c.band.hi_hz
            );
            chart
                .draw_series(LineSeries::new(
                    c.series
                        .t_secs
                        .iter()
                        .copied()
                        .zip(c.series.percent.iter().copied()),
                    color.stroke_width(2),
                ))
                .map_err(|e| anyhow!("{e}"))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        figures::legend(&mut chart, None, 11)?;
    }
    Ok(())
}

/// A bar per name, values on `y`, in `color`; returns the chart for what goes on top.
fn bar_panel<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    names: &'a [&'a str],
    y: std::ops::Range<f64>,
    y_desc: &str,
    bars: &[(f64, RGBColor)],
) -> anyhow::Result<
    ChartContext<'a, DB, Cartesian2d<SegmentedCoord<RangedCoordusize>, RangedCoordf64>>,
>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FAMILY, 13))
        .margin(12)
        .x_label_area_size(28)
        .y_label_area_size(50)
        .build_cartesian_2d((0..names.len().saturating_sub(1)).into_segmented(), y)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) => names.get(*i).map_or(String::new(), |n| (*n).to_owned()),
            _ => String::new(),
        })
        .y_desc(y_desc)
        .label_style((FAMILY, 12))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(bars.iter().enumerate().map(|(i, (v, color))| {
            let mut bar = Rectangle::new(
                [
                    (SegmentValue::Exact(i), 0.0),
                    (SegmentValue::Exact(i + 1), *v),
                ],
                color.mix(0.7).filled(),
            );
            bar.set_margin(0, 0, 20, 20);
            bar
        }))
        .map_err(|e| anyhow!("{e}"))?;
    Ok(chart)
}

/// A labelled horizontal line across a chart of `width` on x.
fn hline<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<SegmentedCoord<RangedCoordusize>, RangedCoordf64>>,
    width: usize,
    y: f64,
    label: String,
    style: ShapeStyle,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .draw_series(LineSeries::new(
            [(SegmentValue::Exact(0), y), (SegmentValue::Exact(width), y)],
            style,
        ))
        .map_err(|e| anyhow!("{e}"))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
    Ok(())
}

const CV_BARS: [&str; 3] = ["OpenViBE CV", "trial-wise CV", "trial-wise bal."];

fn draw_cv<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    t: &TrainingReport,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = figures::titled(root, &format!("{title} — cross-validation"))?;
    let classifiers: Vec<_> = [
        (
            "imagery",
            t.imagery.as_ref(),
            crate::training::PAPER_IMAGERY_THRESHOLD,
        ),
        ("jaw", t.jaw.as_ref(), crate::training::PAPER_JAW_THRESHOLD),
    ]
    .into_iter()
    .filter_map(|(n, c, th)| c.map(|c| (n, c, th)))
    .collect();
    let areas = body.split_evenly((1, classifiers.len().max(1)));
    for ((name, c, threshold), area) in classifiers.iter().zip(&areas) {
        let bars = [
            c.openvibe_cv.mean_accuracy,
            c.trialwise_cv.trial_metrics.accuracy,
            c.trialwise_cv.trial_metrics.balanced_accuracy,
        ]
        .map(|v| (v.clamp(0.0, 1.0), EE));
        let caption = format!("{name} classifier");
        let mut chart = bar_panel(area, &caption, &CV_BARS, 0.0..1.0, "accuracy", &bars)?;
        let w = CV_BARS.len();
        let th = format!("paper's threshold {:.0} %", threshold * 100.0);
        hline(&mut chart, w, *threshold, th, GOAL.stroke_width(2))?;
        let chance = c.trialwise_cv.trial_metrics.chance.accuracy_upper_95;
        let style = BLACK.mix(0.5).stroke_width(1);
        hline(&mut chart, w, chance, "chance, 95 % bound".into(), style)?;
        figures::legend(&mut chart, Some(SeriesLabelPosition::LowerRight), 11)?;
    }
    Ok(())
}

fn draw_ica<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    t: &TrainingReport,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = figures::titled(root, &format!("{title} — ICA components"))?;
    let Some(ica) = &t.ica else {
        return Ok(());
    };
    let areas = body.split_evenly((1, ica.components.len().max(1)));
    for (c, area) in ica.components.iter().zip(&areas) {
        let (lo, hi) = figures::span(c.pattern.iter().copied());
        let caption = format!(
            "IC {}: kurtosis {:.1}, <4 Hz {:.0} %{}{}",
            c.index,
            c.excess_kurtosis,
            c.low_freq_fraction * 100.0,
            c.flag.map_or(String::new(), |f| format!(", {f:?}")),
            if c.removed { ", removed" } else { "" }
        );
        let color = if c.removed { GOAL } else { EE };
        let bars = c.pattern.map(|v| (v, color));
        let y = figures::padded(lo.min(0.0), hi.max(0.0));
        bar_panel(
            area,
            &caption,
            &crate::record::DERIVATIONS,
            y,
            "pattern (mixing column)",
            &bars,
        )?;
    }
    Ok(())
}
