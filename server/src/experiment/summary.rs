//! `summary.md`: the reports as Markdown.

use super::*;

pub(super) fn level_name(l: ParticipantLevel) -> &'static str {
    match l {
        ParticipantLevel::None => "no",
        ParticipantLevel::Label => "label-level",
        ParticipantLevel::Signal => "signal-level",
        ParticipantLevel::Eeg => "real-EEG",
    }
}

pub(super) fn pm(s: Option<Stat>, scale: f64, digits: usize) -> String {
    s.map_or("–".into(), |s| {
        format!(
            "{:.*} ± {:.*}",
            digits,
            s.mean * scale,
            digits,
            s.sd * scale
        )
    })
}

pub(super) fn opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("–".into(), |v| format!("{:.*}", digits, v * scale))
}

pub(super) fn play_md(p: &PlayStats) -> String {
    let mut t = String::new();
    for (name, c) in [
        ("rest", &p.rest),
        ("imagery", &p.imagery),
        ("clench", &p.clench),
    ] {
        if c.epochs == 0 {
            continue;
        }
        let _ = writeln!(
            t,
            "- {name} EEG: {} epochs, {:.1} s available, {:.1} s played ({:.2}× , {} restarts at a \
             random place)",
            c.epochs, c.available_secs, c.played_secs, c.reuse_factor, c.cycles_restarted
        );
    }
    if p.synthetic_emg {
        let _ = writeln!(
            t,
            "- jaw clenches: the recording has none; {:.1} s of clench were rest EEG with the \
             signal-level participant's synthetic EMG burst on top",
            p.synthetic_emg_secs
        );
    }
    let _ = writeln!(t, "- {} cross-faded joins", p.joins);
    t
}

pub(super) fn settings_md(s: &RunSettings) -> String {
    let mut t = String::new();
    let p = &s.policy;
    let _ = writeln!(
        t,
        "- participant: {} ({:?} model); reaction {:.2} s, perceptual tolerance {:.2} mm, \
         switch threshold {:.2} mm, lapses {:.2}/min of {:.1} s; steers by the {}",
        level_name(s.participant),
        s.model,
        p.reaction_secs,
        p.tolerance_m * 1e3,
        p.switch_threshold_m * 1e3,
        p.lapses_per_min,
        p.lapse_mean_secs,
        match p.watch {
            Watch::Attractor => "attractor",
            Watch::EndEffector => "end effector",
        }
    );
    if let Some(e) = &s.eeg {
        let _ = writeln!(
            t,
            "- real EEG: {} ({}), decoder trained on {}, EEG played from {}; imagery CV balanced \
             accuracy {} over trials, {} over windows",
            e.dir.display(),
            e.derivations.join(", "),
            e.train_files
                .iter()
                .filter_map(|f| f.file_name())
                .map(|f| f.to_string_lossy())
                .collect::<Vec<_>>()
                .join(", "),
            e.play_files
                .iter()
                .filter_map(|f| f.file_name())
                .map(|f| f.to_string_lossy())
                .collect::<Vec<_>>()
                .join(", "),
            opt(e.imagery_cv_balanced_accuracy_trials, 1.0, 3),
            opt(e.imagery_cv_balanced_accuracy_windows, 1.0, 3)
        );
        let _ = writeln!(
            t,
            "- jaw classifier: CV balanced accuracy {} over windows{}",
            opt(e.jaw_cv_balanced_accuracy_windows, 1.0, 3),
            if e.jaw_trained_on_synthetic_emg {
                ", trained on the training runs with the synthetic EMG burst added (the \
                 recording has no clenches)"
            } else {
                ""
            }
        );
        let _ = writeln!(
            t,
            "- EEG available to play: rest {:.1} s, imagery {:.1} s, clench {}",
            e.rest_available_secs,
            e.imagery_available_secs,
            if e.synthetic_emg {
                "none (synthetic EMG on rest EEG)".to_string()
            } else {
                format!("{:.1} s", e.clench_available_secs)
            }
        );
    }
    if let Some(l) = &s.label {
        let _ = writeln!(
            t,
            "- classifiers: imagery accuracy {:.3} (error correlation {:.2}), jaw accuracy {:.3} \
             (error correlation {:.2})",
            l.imagery.accuracy,
            l.imagery.error_correlation,
            l.jaw.accuracy,
            l.jaw.error_correlation
        );
    }
    if s.integral.gain_per_s > 0.0 {
        let _ = writeln!(
            t,
            "- integral action: gain {:.2} 1/s, at most {:.1} mm per axis",
            s.integral.gain_per_s,
            s.integral.max_offset_m * 1e3
        );
    }
    let _ = writeln!(
        t,
        "- plant: {}{}",
        s.plant,
        if s.plant_effects.is_nominal() {
            " (the controller's model)"
        } else {
            " (servo, backlash, creep, mismatch or motion capture: `docs/plant.md`)"
        }
    );
    let _ = writeln!(
        t,
        "- planner: workspace clamp {}, dead band {:.2}; control {:.0} Hz",
        if s.clamp_to_workspace {
            "on"
        } else {
            "off (original)"
        },
        s.dead_band,
        s.control_rate_hz
    );
    if !s.steps.is_empty() {
        let _ = writeln!(
            t,
            "- setpoints: {} sequence, {} steps of {:.1} s",
            s.sequence,
            s.steps.len(),
            s.steps.first().map_or(0.0, |x| x.duration_secs)
        );
    }
    if let Some(p) = s.adl.as_ref().and_then(|a| a.presets.as_ref()) {
        let _ = writeln!(
            t,
            "- ADL stiffness: chosen by the participant with sustained jaw clenches — `{}` at \
             the start, `{}` when {:?}, `{}` after {:.0} s more spraying (the gains below are \
             the sweep's)",
            p.start, p.press, p.ask_when, p.release, p.release_after_spray_secs
        );
    }
    if let Some(a) = &s.adl {
        let b = &a.button;
        let kp = a.gains.kp();
        let _ = writeln!(
            t,
            "- ADL: gains {:?} (Kp = [[{:.1}, {:.1}], [{:.1}, {:.1}]] N/m), button at ({:.1}, {:.1}) mm \
             pressed along {:.2} rad, travel {:.1} mm, spray at {:.2} N, goal {:.1} mm past the stop, \
             limit {:.0} s",
            s.adl_gains.unwrap_or(GainsArg::Paper),
            kp[(0, 0)],
            kp[(0, 1)],
            kp[(1, 0)],
            kp[(1, 1)],
            b.centre_m[0] * 1e3,
            b.centre_m[1] * 1e3,
            b.push_dir_rad,
            b.travel_m * 1e3,
            b.spray_force_n,
            a.press_depth_m * 1e3,
            a.duration_secs
        );
    }
    t
}

pub(super) fn sweeps_md(sweeps: &[MisalignmentSweep]) -> String {
    let mut t = String::new();
    if sweeps.is_empty() {
        return t;
    }
    section_table(
        &mut t,
        "Tangential misalignment tolerated (scripted press, then the attractor slides along the cap)",
        &["Kp [N/m]", "tolerated + [mm]", "tolerated − [mm]"],
    );
    for s in sweeps {
        let k = s.gains.kp();
        let _ = writeln!(
            t,
            "| [[{:.1}, {:.1}], [{:.1}, {:.1}]] | {} | {} |",
            k[(0, 0)],
            k[(0, 1)],
            k[(1, 0)],
            k[(1, 1)],
            tolerated_mm(s, s.tolerated_positive_m, 1.0),
            tolerated_mm(s, s.tolerated_negative_m, -1.0)
        );
    }
    t
}

/// A tolerated offset in mm, as `≥ N` when it is the largest offset the sweep tried on that side
/// (the limit lies beyond the sweep).
pub(super) fn tolerated_mm(s: &MisalignmentSweep, tolerated_m: f64, sign: f64) -> String {
    let largest = s
        .points
        .iter()
        .map(|p| p.offset_m * sign)
        .fold(0.0, f64::max);
    if tolerated_m > 0.0 && (tolerated_m - largest).abs() < 1e-12 {
        format!("≥ {:.0}", tolerated_m * 1e3)
    } else {
        format!("{:.0}", tolerated_m * 1e3)
    }
}

pub(super) fn summary_single(r: &SingleReport) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# softbci experiment: {} (seed {})\n",
        r.settings.kind, r.seed
    );
    t.push_str(&settings_md(&r.settings));
    if let Some(c) = &r.calibration
        && r.settings.eeg.is_none()
    {
        let _ = writeln!(
            t,
            "- simulated calibration: imagery CV balanced accuracy {:.3}, jaw {:.3}",
            c.imagery_cv_balanced_accuracy, c.jaw_cv_balanced_accuracy
        );
    }
    if let Some(o) = &r.online {
        let _ = writeln!(
            t,
            "- during the task: {} imagery labels scored, accuracy {}, balanced accuracy {}, \
             error lag-1 correlation {} (mean error run {} labels); jaw balanced accuracy {} ({} \
             labels); {} windows spanned a class change",
            o.imagery_labels,
            opt(o.imagery_accuracy, 1.0, 3),
            opt(o.imagery_balanced_accuracy, 1.0, 3),
            opt(o.imagery_error_correlation, 1.0, 2),
            opt(o.imagery_mean_error_run_labels, 1.0, 1),
            opt(o.jaw_balanced_accuracy, 1.0, 3),
            o.jaw_labels,
            o.mixed_windows
        );
    }
    if let Some(p) = &r.eeg_play {
        t.push_str(&play_md(p));
    }
    if let Some(sp) = &r.setpoint {
        section_table(&mut t, "Result", &["", "ours", "paper"]);
        let reached = sp.steps.iter().filter(|s| s.success).count();
        let _ = writeln!(
            t,
            "| steps reached within {:.0} mm | {} of {} ({:.1} %) | {} of {} ({:.1} %) |",
            sp.radius_m * 1e3,
            reached,
            sp.steps.len(),
            sp.success_rate * 100.0,
            PAPER.bci_steps_reached,
            PAPER.steps,
            PAPER.bci_success_rate * 100.0
        );
        let _ = writeln!(
            t,
            "| mean response time [s] | {} | {:.1} |",
            opt(sp.mean_response_time_secs, 1.0, 1),
            PAPER.bci_mean_response_time_secs
        );
        let _ = writeln!(t, "| axis switches | {} | – |", r.axis_switches);
        section_table(
            &mut t,
            "Steps",
            &[
                "#",
                "setpoint [mm]",
                "reached",
                "response [s]",
                "within [s]",
                "min dist [mm]",
                "RMSE [mm]",
            ],
        );
        for s in &sp.steps {
            let _ = writeln!(
                t,
                "| {} | ({:.1}, {:.1}) | {} | {} | {:.1} | {:.2} | {:.2} |",
                s.index + 1,
                s.setpoint_m[0] * 1e3,
                s.setpoint_m[1] * 1e3,
                if s.success { "yes" } else { "no" },
                opt(s.response_time_secs, 1.0, 1),
                s.time_within_secs,
                s.min_distance_m * 1e3,
                s.rmse_m * 1e3
            );
        }
    }
    if let Some(a) = &r.adl {
        section_table(&mut t, "ADL result", &["", "ours", "paper"]);
        let _ = writeln!(
            t,
            "| time to first spray [s] | {} | {:.0} (task done) |",
            opt(a.time_to_first_spray_secs, 1.0, 1),
            PAPER.adl_done_secs
        );
        let _ = writeln!(
            t,
            "| time to contact [s] | {} | – |",
            opt(a.time_to_contact_secs, 1.0, 1)
        );
        let _ = writeln!(
            t,
            "| spray duration [s] | {:.1} | – |",
            a.spray_duration_secs
        );
        let _ = writeln!(t, "| sprays | {} | – |", a.sprays);
        let _ = writeln!(t, "| slips off the cap | {} | – |", a.slips);
        let _ = writeln!(t, "| peak force [N] | {:.2} | – |", a.peak_force_n);
        let _ = writeln!(
            t,
            "| attractor off the nozzle axis while spraying [mm] | {:.1} | – |",
            a.max_attractor_offset_spraying_m * 1e3
        );
    }
    if !r.preset_changes.is_empty() {
        section_table(
            &mut t,
            "Stiffness presets used",
            &["task time [s]", "preset", "by"],
        );
        for (t_secs, name, by_jaw) in &r.preset_changes {
            let by = if *by_jaw {
                "sustained clench"
            } else {
                "operator"
            };
            let _ = writeln!(t, "| {t_secs:.1} | {name} | {by} |");
        }
    }
    t.push_str(&sweeps_md(&r.misalignment));
    t
}

pub(super) fn summary_aggregate(r: &AggregateReport) -> String {
    let mut t = String::new();
    let a = &r.aggregate;
    let _ = writeln!(
        t,
        "# softbci experiment: {} over {} seeds ({}..={})\n",
        r.settings.kind,
        r.seeds.len(),
        r.seeds.first().copied().unwrap_or(0),
        r.seeds.last().copied().unwrap_or(0)
    );
    t.push_str(&settings_md(&r.settings));
    if let Some(c) = a.imagery_cv_balanced_accuracy
        && r.settings.eeg.is_none()
    {
        let _ = writeln!(
            t,
            "- simulated calibration: imagery CV balanced accuracy {:.3} ± {:.3}",
            c.mean, c.sd
        );
    }
    if a.online_imagery_balanced_accuracy.is_some() {
        let _ = writeln!(
            t,
            "- during the task: imagery label accuracy {}, balanced accuracy {}, error lag-1 \
             correlation {}; jaw balanced accuracy {}; EEG reuse (played / available) imagery {}, \
             rest {}",
            pm(a.online_imagery_accuracy, 1.0, 3),
            pm(a.online_imagery_balanced_accuracy, 1.0, 3),
            pm(a.online_imagery_error_correlation, 1.0, 2),
            pm(a.online_jaw_balanced_accuracy, 1.0, 3),
            pm(a.imagery_reuse_factor, 1.0, 2),
            pm(a.rest_reuse_factor, 1.0, 2)
        );
    }
    section_table(
        &mut t,
        "Result (mean ± sd over seeds)",
        &["", "ours", "paper"],
    );
    if a.success_rate.is_some() {
        let _ = writeln!(
            t,
            "| success rate [%] | {} | {:.1} (digitised {:.1}) |",
            pm(a.success_rate, 100.0, 1),
            PAPER.bci_success_rate * 100.0,
            PAPER.digitised_success_rate * 100.0
        );
        let _ = writeln!(
            t,
            "| mean response time [s] | {} | {:.1} (digitised {:.1}) |",
            pm(a.mean_response_time_secs, 1.0, 1),
            PAPER.bci_mean_response_time_secs,
            PAPER.digitised_mean_response_time_secs
        );
        let _ = writeln!(
            t,
            "| mean time within 2 mm [s] | {} | – |",
            pm(a.mean_time_within_secs, 1.0, 1)
        );
        let _ = writeln!(t, "| RMSE [mm] | {} | – |", pm(a.rmse_m, 1e3, 2));
    }
    if a.sprayed_fraction.is_some() {
        let _ = writeln!(
            t,
            "| runs that sprayed [%] | {} | 100 (one run) |",
            opt(a.sprayed_fraction, 100.0, 0)
        );
        let _ = writeln!(
            t,
            "| time to first spray [s] | {} | {:.0} (task done) |",
            pm(a.time_to_first_spray_secs, 1.0, 1),
            PAPER.adl_done_secs
        );
        let _ = writeln!(
            t,
            "| spray duration [s] | {} | – |",
            pm(a.spray_duration_secs, 1.0, 1)
        );
        let _ = writeln!(t, "| peak force [N] | {} | – |", pm(a.peak_force_n, 1.0, 2));
        let _ = writeln!(
            t,
            "| attractor off the nozzle axis while spraying [mm] | {} | – |",
            pm(a.max_attractor_offset_spraying_m, 1e3, 1)
        );
        let _ = writeln!(t, "| slips off the cap | {} | – |", pm(a.slips, 1.0, 2));
        let _ = writeln!(
            t,
            "| preset switches per run | {} | – |",
            pm(a.preset_switches, 1.0, 1)
        );
        if a.first_press_secs.is_some() {
            let _ = writeln!(
                t,
                "| switch to `press` at [s] | {} | – |",
                pm(a.first_press_secs, 1.0, 1)
            );
        }
    }
    let _ = writeln!(
        t,
        "| axis switches per run | {} | – |",
        pm(a.axis_switches, 1.0, 1)
    );
    if !a.steps.is_empty() {
        section_table(
            &mut t,
            "Per step",
            &[
                "#",
                "setpoint [mm]",
                "reached [%]",
                "response [s]",
                "min dist [mm]",
            ],
        );
        for s in &a.steps {
            let _ = writeln!(
                t,
                "| {} | ({:.1}, {:.1}) | {:.0} | {} | {} |",
                s.index + 1,
                s.setpoint_m[0] * 1e3,
                s.setpoint_m[1] * 1e3,
                s.success_fraction * 100.0,
                pm(s.response_time_secs, 1.0, 1),
                pm(s.min_distance_m, 1e3, 2)
            );
        }
    }
    t.push_str(&sweeps_md(&r.misalignment));
    t
}

pub(super) fn headline(settings: &RunSettings, results: &[RunResult]) -> String {
    let sr = Stat::of(
        results
            .iter()
            .filter_map(|r| r.setpoint.as_ref().map(|s| s.success_rate)),
    );
    let rt = Stat::of(
        results
            .iter()
            .filter_map(|r| r.setpoint.as_ref().and_then(|s| s.mean_response_time_secs)),
    );
    let spray = Stat::of(
        results
            .iter()
            .filter_map(|r| r.adl.and_then(|a| a.time_to_first_spray_secs)),
    );
    match settings.adl {
        Some(_) => format!(
            "ADL: time to first spray {} s (paper: done in {:.0} s), {} of {} runs sprayed",
            pm(spray, 1.0, 1),
            PAPER.adl_done_secs,
            spray.map_or(0, |s| s.n),
            results.len()
        ),
        None => format!(
            "{}: success rate {} % (paper {:.1} %), mean response time {} s (paper {:.1} s)",
            settings.kind,
            pm(sr, 100.0, 1),
            PAPER.bci_success_rate * 100.0,
            pm(rt, 1.0, 1),
            PAPER.bci_mean_response_time_secs
        ),
    }
}

/// A Markdown section heading and a table's header row and rule under it.
pub(super) fn section_table(t: &mut String, title: &str, columns: &[&str]) {
    let _ = writeln!(t, "\n## {title}\n");
    table_head(t, columns);
}

/// A Markdown table's header row and rule (an empty column name leaves an empty cell).
pub(super) fn table_head(t: &mut String, columns: &[&str]) {
    for c in columns {
        t.push_str("| ");
        t.push_str(c);
        if !c.is_empty() {
            t.push(' ');
        }
    }
    t.push_str("|\n|");
    t.push_str(&" --- |".repeat(columns.len()));
    t.push('\n');
}
