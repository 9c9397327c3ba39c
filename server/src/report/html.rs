//! The self-contained HTML page and the files `softbci report` writes.

use super::*;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn num(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.filter(|v| v.is_finite())
        .map_or("–".into(), |v| format!("{:.*}", digits, v * scale))
}

/// Drops the XML prolog so the SVG can sit inside HTML.
fn inline_svg(svg: &str) -> &str {
    svg.find("<svg").map_or(svg, |i| &svg[i..])
}

impl Built {
    /// The self-contained HTML page.
    ///
    /// # Errors
    /// If a figure cannot be drawn.
    pub fn html(&self) -> anyhow::Result<String> {
        let r = &self.report;
        let mut h = String::with_capacity(1 << 20);
        let _ = write!(
            h,
            "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
             <title>softbci report: {folder}</title><style>{CSS}</style></head><body>\
             <h1>Session report: {folder}</h1>",
            folder = esc(&r.folder)
        );
        let badge = if r.complete { "complete" } else { "incomplete" };
        let _ = write!(
            h,
            "<p class=\"status {badge}\" data-status=\"{status}\">status: <b>{status}</b>{}</p>",
            if r.complete {
                ""
            } else {
                " — not a complete session"
            },
            status = esc(&r.status.to_string())
        );
        if !r.notes.is_empty() {
            h.push_str("<ul class=\"notes\">");
            for n in &r.notes {
                let _ = write!(h, "<li>{}</li>", esc(n));
            }
            h.push_str("</ul>");
        }
        h.push_str("<table class=\"facts\">");
        let mut row = |k: &str, v: String| {
            let _ = write!(h, "<tr><th>{}</th><td>{}</td></tr>", esc(k), esc(&v));
        };
        row("kind", r.kind.to_string());
        row("started (UTC)", r.started_utc.clone());
        row("length", format!("{:.1} s", r.duration_secs));
        row("EEG samples", r.eeg_samples.to_string());
        if !r.cues.is_empty() {
            row(
                "cues",
                r.cues
                    .iter()
                    .map(|(k, v)| format!("{k} {v}"))
                    .collect::<Vec<_>>()
                    .join(", "),
            );
        }
        if let Some(n) = &r.note {
            row("note", n.clone());
        }
        row("journal entries", r.journal_entries.to_string());
        h.push_str("</table>");
        if let Some(c) = &r.control {
            control_html(&mut h, c);
        }
        if let Some(c) = &r.calibration {
            calibration_html(&mut h, c);
        }
        for (fig, caption) in self.figures() {
            let svg = figures::svg_of(&FigRef { fig, built: self })?;
            let stem = FigRef { fig, built: self }.stem();
            let _ = write!(
                h,
                "<figure id=\"{stem}\">{}<figcaption>{}</figcaption></figure>",
                inline_svg(&svg),
                esc(caption)
            );
        }
        let _ = write!(
            h,
            "<p class=\"dim\">softbci {} · report.json has every number on this page.</p></body></html>",
            env!("CARGO_PKG_VERSION")
        );
        Ok(h)
    }

    /// Writes `report.html`, `report.json` and each figure as SVG and PNG into `out`; returns
    /// the files written.
    ///
    /// # Errors
    /// On a drawing or I/O error.
    pub fn write(&self, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
        let mut files = Vec::new();
        for (fig, _) in self.figures() {
            files.extend(figures::write_svg_png(out, &FigRef { fig, built: self })?);
        }
        let json = out.join("report.json");
        std::fs::write(&json, serde_json::to_string_pretty(&self.report)?)
            .with_context(|| format!("writing {}", json.display()))?;
        files.push(json);
        let html = out.join("report.html");
        std::fs::write(&html, self.html()?)
            .with_context(|| format!("writing {}", html.display()))?;
        files.push(html);
        Ok(files)
    }
}

const CSS: &str = "body{font-family:sans-serif;max-width:1040px;margin:1em auto;color:#222}\
table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #ccc;padding:2px 8px;\
text-align:left}.status{font-size:1.1em;padding:.4em}.status.complete{background:#e3f4e8}\
.status.incomplete{background:#fde6e6}.notes li{color:#a02020}figure{margin:1em 0}\
figure svg{max-width:100%;height:auto}figcaption,.dim{color:#666;font-size:.9em}";

fn control_html(h: &mut String, c: &ControlSection) {
    let m = &c.metrics;
    let _ = write!(
        h,
        "<h2>Control</h2><table class=\"metrics\"><tr><th>protocol</th><td>{}</td></tr>\
         <tr><th>state samples / labels / commands</th><td>{} / {} / {}</td></tr>\
         <tr><th>made safe</th><td>{}</td></tr>",
        esc(c.protocol.as_deref().unwrap_or("–")),
        c.samples,
        c.labels,
        c.commands,
        c.make_safe
    );
    if let (Some(reached), Some(n)) = (m.steps_reached, m.steps) {
        let _ = write!(
            h,
            "<tr><th>steps reached within {:.0} mm</th><td data-metric=\"steps_reached\">{reached} of {n} ({} %)</td></tr>\
             <tr><th>mean response time</th><td data-metric=\"mean_response_time_secs\">{} s</td></tr>\
             <tr><th>mean time within</th><td>{} s</td></tr><tr><th>RMSE</th><td>{} mm</td></tr>",
            SUCCESS_RADIUS_M * 1e3,
            num(m.success_rate, 100.0, 1),
            num(m.mean_response_time_secs, 1.0, 1),
            num(m.mean_time_within_secs, 1.0, 1),
            num(m.rmse_m, 1e3, 2),
        );
    }
    if let Some(a) = &m.adl {
        let _ = write!(
            h,
            "<tr><th>time to first spray</th><td data-metric=\"time_to_first_spray_secs\">{} s</td></tr>\
             <tr><th>spray duration</th><td>{:.1} s ({} sprays)</td></tr>\
             <tr><th>peak force</th><td>{:.2} N</td></tr><tr><th>slips</th><td>{}</td></tr>",
            num(a.time_to_first_spray_secs, 1.0, 1),
            a.spray_duration_secs,
            a.sprays,
            a.peak_force_n,
            a.slips
        );
    }
    let _ = write!(
        h,
        "<tr><th>axis switches (jaw) / preset switches</th><td>{} / {}</td></tr>",
        m.axis_switches, m.preset_switches
    );
    for (name, s) in [
        ("latency, window end → command", c.latency_ms),
        ("command interval", c.command_interval_ms),
    ] {
        if let Some(s) = s {
            let _ = write!(
                h,
                "<tr><th>{name}</th><td>median {:.1} ms, p95 {:.1}, p99 {:.1}, max {:.1} (n = {})</td></tr>",
                s.median, s.p95, s.p99, s.max, s.n
            );
        }
    }
    h.push_str("</table>");
    if let Some(sp) = &m.setpoint {
        h.push_str(
            "<table class=\"steps\"><tr><th>step</th><th>setpoint x, y [mm]</th><th>reached</th>\
             <th>response [s]</th><th>within [s]</th><th>RMSE [mm]</th><th>closest [mm]</th></tr>",
        );
        for s in &sp.steps {
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{:.1}, {:.1}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{}</td></tr>",
                s.index,
                s.setpoint_m[0] * 1e3,
                s.setpoint_m[1] * 1e3,
                if s.success { "yes" } else { "no" },
                num(s.response_time_secs, 1.0, 1),
                s.time_within_secs,
                num(Some(s.rmse_m), 1e3, 2),
                num(Some(s.min_distance_m), 1e3, 2),
            );
        }
        h.push_str("</table>");
    }
}

fn calibration_html(h: &mut String, c: &CalibrationSection) {
    h.push_str("<h2>Calibration: the decoder trained on this session</h2>");
    if let Some(e) = &c.training_error {
        let _ = write!(h, "<p class=\"notes\">training failed: {}</p>", esc(e));
    }
    let Some(t) = &c.training else { return };
    if let Some(ok) = c.meets_paper_thresholds {
        let _ = write!(
            h,
            "<p>{}</p>",
            if ok {
                "meets the paper's thresholds (75 % imagery, 85 % jaw)"
            } else {
                "below the paper's thresholds (75 % imagery, 85 % jaw)"
            }
        );
    }
    h.push_str("<table class=\"metrics\"><tr><th>classifier</th><th>trials</th><th>OpenViBE CV</th><th>trial-wise CV</th><th>balanced</th><th>chance (95 %)</th></tr>");
    for (name, r) in [("imagery", &t.imagery), ("jaw", &t.jaw)] {
        if let Some(r) = r {
            let tw = &r.trialwise_cv.trial_metrics;
            let _ = write!(
                h,
                "<tr><td>{name}</td><td>{} + {}</td><td data-metric=\"{name}_openvibe_cv\">{:.1} %</td><td>{:.1} %</td><td>{:.1} %</td><td>{:.1} %</td></tr>",
                r.n_negative_trials,
                r.n_positive_trials,
                r.openvibe_cv.mean_accuracy * 100.0,
                tw.accuracy * 100.0,
                tw.balanced_accuracy * 100.0,
                tw.chance.accuracy_upper_95 * 100.0,
            );
        }
    }
    h.push_str("</table>");
    if let Some(ica) = &t.ica {
        let _ = write!(h, "<p>ICA: {}</p>", esc(&ica.evidence));
    }
    for w in &t.warnings {
        let _ = write!(h, "<p class=\"dim\">{}</p>", esc(w));
    }
}
