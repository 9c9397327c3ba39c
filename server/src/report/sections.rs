//! The report's sections from the session folder: control (the journal as a trace, labels,
//! latency, metrics) and calibration (the decoder trained on this session).

use super::*;

pub(super) fn control(manifest: &Manifest, journal: &Journal) -> (ControlSection, Series) {
    let entries = &journal.entries;
    let marker = |e: &Entry, want: &str| match e {
        Entry::Marker {
            t_secs,
            kind,
            detail,
            ..
        } if kind == want => Some((*t_secs, detail.clone())),
        _ => None,
    };
    let started = entries.iter().find_map(|e| marker(e, "protocol_started"));
    let protocol = started
        .as_ref()
        .and_then(|(_, d)| d["name"].as_str().map(str::to_owned));
    // Task time 0: the protocol's start (else the first entry: free control without one).
    let t0 = started
        .as_ref()
        .map(|(t, _)| *t)
        .or_else(|| entries.iter().find_map(Entry::t_secs))
        .unwrap_or(0.0);
    let protocol_end = entries
        .iter()
        .find_map(|e| marker(e, "protocol_ended"))
        .map(|(t, _)| t - t0);
    let mut trace = Trace::default();
    let mut labels = Vec::new();
    let mut commands = Vec::new();
    let mut label_windows = Vec::new();
    let mut make_safe = 0;
    let mut adl_report: Option<AdlReport> = None;
    let mut spray_force_n = None;
    let mut steps: Vec<([f64; 2], f64)> = Vec::new();
    for e in entries {
        match e {
            Entry::State(s) => {
                let (Some(ee), Some(q)) = (s.ee_m, s.q) else {
                    continue;
                };
                trace.samples.push(TraceSample {
                    t_secs: s.t_secs - t0,
                    ee_m: [ee[0], ee[1]],
                    attractor_m: s.attractor_m,
                    goal_m: s.goal_m,
                    q,
                    phi_rad: s.phi_cmd_rad,
                    axis: s.axis,
                    force_n: s.adl.as_ref().map_or(0.0, |a| a.normal_force_n),
                    spraying: s.adl.as_ref().is_some_and(|a| a.spraying),
                });
            }
            Entry::Labels {
                t_secs,
                t_window_end_secs,
                imagery,
                imagery_probability,
                clench,
                ..
            } => {
                let imagery = imagery_probability.unwrap_or(if *imagery { 1.0 } else { 0.0 });
                labels.push((t_secs - t0, imagery, if *clench { 1.0 } else { 0.0 }));
                if let Some(w) = t_window_end_secs {
                    label_windows.push((*t_secs, *w));
                }
            }
            Entry::Actuation { t_secs, .. } => commands.push(*t_secs),
            Entry::MakeSafe { .. } => make_safe += 1,
            Entry::AdlReport { button, report, .. } => {
                adl_report = Some(*report);
                spray_force_n = Some(button.spray_force_n);
            }
            Entry::Marker {
                t_secs,
                kind,
                detail,
                ..
            } => match kind.as_str() {
                "step_started" => {
                    let p = &detail["setpoint_m"];
                    if let (Some(x), Some(y)) = (p[0].as_f64(), p[1].as_f64()) {
                        steps.push(([x, y], t_secs - t0));
                        trace.step_starts_secs.push(t_secs - t0);
                    }
                }
                "axis_changed" if detail["by_jaw"] == true => {
                    trace.axis_switches_secs.push(t_secs - t0);
                }
                "preset_changed" => trace.preset_changes.push((
                    t_secs - t0,
                    detail["name"].as_str().unwrap_or("?").to_owned(),
                    detail["by_jaw"] == true,
                )),
                _ => {}
            },
            _ => {}
        }
    }
    // Each step lasts until the next one starts; the last one as configured, or until the
    // protocol ended (stopped early).
    let step_secs = manifest.settings["request"]["step_secs"]
        .as_f64()
        .unwrap_or(DEFAULT_STEP_SECS);
    let steps: Vec<SetpointStep> = steps
        .iter()
        .enumerate()
        .map(|(i, (p, start))| {
            let end = steps.get(i + 1).map_or_else(
                || protocol_end.map_or(start + step_secs, |e| e.min(start + step_secs)),
                |n| n.1,
            );
            SetpointStep {
                p_m: *p,
                duration_secs: (end - start).max(0.0),
                phi_ss_rad: None,
            }
        })
        .collect();
    let setpoint =
        (!steps.is_empty()).then(|| metrics::setpoint_of_trace(&steps, SUCCESS_RADIUS_M, &trace));
    let metrics = RunMetrics::new(setpoint.as_ref(), adl_report.as_ref(), &trace);

    let n_labels = labels.len();
    // Latency: a label's window end to the first command at or after its arrival.
    let mut latency_ms = Vec::with_capacity(label_windows.len());
    let mut k = 0;
    for (arrival, window_end) in &label_windows {
        while k < commands.len() && commands[k] < *arrival {
            k += 1;
        }
        if let Some(c) = commands.get(k) {
            latency_ms.push((arrival - t0, (c - window_end) * 1e3));
        }
    }
    let interval_ms: Vec<(f64, f64)> = commands
        .windows(2)
        .map(|w| (w[1] - t0, (w[1] - w[0]) * 1e3))
        .collect();
    let adl = manifest.kind == SessionKind::AdlTask;
    let ctx = FigureContext {
        title: format!("{} ({})", manifest.kind, manifest.folder),
        adl: adl.then(|| AdlFigure {
            spray_force_n: spray_force_n
                .unwrap_or(softbci_core::experiment::adl::ButtonConfig::default().spray_force_n),
        }),
        radius_m: SUCCESS_RADIUS_M,
    };
    let section = ControlSection {
        protocol,
        samples: trace.samples.len(),
        labels: n_labels,
        commands: commands.len(),
        metrics,
        steps,
        latency_ms: Summary::of(latency_ms.iter().map(|p| p.1)),
        command_interval_ms: Summary::of(interval_ms.iter().map(|p| p.1)),
        make_safe,
    };
    // 16 labels a second draw as a solid band: their mean per half second.
    let imagery: Vec<(f64, f64)> = labels.iter().map(|l| (l.0, l.1)).collect();
    let clench: Vec<(f64, f64)> = labels.iter().map(|l| (l.0, l.2)).collect();
    let labels: Vec<(f64, f64, f64)> = per_bin(&imagery, 0.5, mean_of)
        .into_iter()
        .zip(per_bin(&clench, 0.5, mean_of))
        .map(|(i, c)| (i.0, i.1, c.1))
        .collect();
    let series = Series {
        trace,
        labels,
        latency_ms,
        // 200 commands a second would draw as a solid band: the longest interval per 100 ms.
        interval_ms: per_bin(&interval_ms, 0.1, max_of),
        ctx: Some(ctx),
    };
    (section, series)
}

/// One point per `bin_secs` of time (points in time order): `reduce` of the bin's values, at the
/// bin's centre.
fn per_bin(points: &[(f64, f64)], bin_secs: f64, reduce: fn(&[f64]) -> f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < points.len() {
        let bin = (points[i].0 / bin_secs).floor();
        let j = i + points[i..]
            .iter()
            .take_while(|p| (p.0 / bin_secs).floor() == bin)
            .count();
        let values: Vec<f64> = points[i..j].iter().map(|p| p.1).collect();
        out.push(((bin + 0.5) * bin_secs, reduce(&values)));
        i = j;
    }
    out
}

fn max_of(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

fn mean_of(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

pub(super) fn calibration(dir: &Path, manifest: &Manifest) -> CalibrationSection {
    let root = dir.parent().unwrap_or(Path::new("."));
    let mut req = crate::wire::TrainRequest::default();
    if manifest.kind == SessionKind::JawCalibration {
        req.jaw = vec![manifest.folder.clone()];
    } else {
        req.imagery = vec![manifest.folder.clone()];
    }
    // The folder name in the manifest is the one it was recorded as; a copied folder keeps it.
    let dir_name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if dir_name != manifest.folder {
        req.jaw
            .iter_mut()
            .chain(req.imagery.iter_mut())
            .for_each(|f| f.clone_from(&dir_name));
    }
    match crate::training::train(root, &req) {
        Ok(t) => CalibrationSection {
            training: Some(t.report),
            meets_paper_thresholds: Some(t.meets_paper_thresholds),
            training_error: None,
        },
        Err(e) => CalibrationSection {
            training: None,
            meets_paper_thresholds: None,
            training_error: Some(e.to_string()),
        },
    }
}
