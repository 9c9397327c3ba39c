//! The real-EEG participant on the development subjects of `../shared/data/eeg/physionet-eegmmidb`:
//! the issue's command line end to end, determinism per seed, decoding → control (a subject
//! whose EEG decodes well reaches clearly more setpoints than one near chance, across seeds), and
//! bad input named by file and problem.
//!
//! The decoding → control check is written for any two folders: `SOFTBCI_EEG_GOOD` and
//! `SOFTBCI_EEG_CHANCE` point it at people outside the development set (default S007, the best
//! development subject, and S009, the one whose decoder is furthest below chance with the default
//! balanced class priors: CV 0.43 on R04 + R08).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::path::PathBuf;

use clap::Parser;
use softbci_server::experiment::{self, ExperimentArgs, Speed};
use support::experiment_report;

fn data_dir() -> PathBuf {
    std::env::var_os("SOFTBCI_SHARED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("data/eeg/physionet-eegmmidb")
}

fn subject(var: &str, default: &str) -> PathBuf {
    std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| data_dir().join(default))
}

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: ExperimentArgs,
}

/// The issue's command line for `dir`; `(option, value)` pairs in `set` replace the defaults.
fn command_line<'a>(
    dir: &'a std::path::Path,
    set: &[(&str, &'a str)],
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut opts = vec![
        ("--eeg-dir", dir.to_str().unwrap()),
        ("--eeg-derivation", "FC3-CP3,FCz-CPz,FC4-CP4"),
        ("--eeg-classes", "T0=rest,T2=imagery"),
        ("--eeg-train-runs", "R04,R08"),
        ("--eeg-play-runs", "R12"),
    ];
    for (k, v) in set {
        for o in opts.iter_mut() {
            if o.0 == *k {
                o.1 = v;
            }
        }
    }
    let mut v = vec!["experiment", "setpoint", "--participant", "eeg"];
    for (k, val) in opts {
        v.push(k);
        v.push(val);
    }
    v.extend_from_slice(extra);
    v
}

/// [`command_line`], parsed.
fn args_with(dir: &std::path::Path, set: &[(&str, &str)], extra: &[&str]) -> ExperimentArgs {
    Cli::try_parse_from(command_line(dir, set, extra))
        .unwrap()
        .args
}

fn args(dir: &std::path::Path, extra: &[&str]) -> ExperimentArgs {
    args_with(dir, &[], extra)
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softbci-eeg-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn the_issue_command_line_writes_decoding_and_control_figures_side_by_side() {
    let out = out_dir("cli");
    let dir = subject("SOFTBCI_EEG_GOOD", "S007");
    let extra = ["--steps", "2", "--step-secs", "30", "--no-figures"];
    let v = experiment_report(&command_line(&dir, &[], &extra), &out);
    let num = |p: &str| v.pointer(p).and_then(serde_json::Value::as_f64);
    let sr = num("/success_rate").unwrap();
    assert!((0.0..=1.0).contains(&sr), "{sr}");
    let cv = num("/calibration_cv_balanced_accuracy").unwrap();
    assert!((0.5..=1.0).contains(&cv), "calibration CV {cv}");
    let online = num("/online_imagery_balanced_accuracy").unwrap();
    assert!((0.0..=1.0).contains(&online), "{online}");
    assert!(num("/online/imagery_labels").unwrap() > 100.0);
    // 60 s of task from one 125 s run: what was available and played is stated.
    let rest_avail = num("/settings/eeg/rest_available_secs").unwrap();
    let img_avail = num("/settings/eeg/imagery_available_secs").unwrap();
    assert!(
        rest_avail > 20.0 && img_avail > 10.0,
        "{rest_avail} {img_avail}"
    );
    let played =
        num("/eeg_play/rest/played_secs").unwrap() + num("/eeg_play/imagery/played_secs").unwrap();
    assert!(played > 60.0 && played < 64.5, "{played}");
    assert_eq!(v.pointer("/eeg_play/synthetic_emg"), Some(&true.into()));
    assert_eq!(v.pointer("/settings/participant"), Some(&"eeg".into()));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("synthetic EMG") && summary.contains("real EEG"),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_same_seed_gives_the_same_run_and_another_seed_another() {
    let dir = subject("SOFTBCI_EEG_GOOD", "S007");
    let a = args(&dir, &["--steps", "2", "--step-secs", "20"]);
    let (template, _) = experiment::build(&a).unwrap();
    let r = experiment::run_seeds(&template, &[3, 3, 4], 2, Speed::Max, &|_, _| {}).unwrap();
    assert_eq!(r[0], r[1]);
    assert_ne!(r[0].trace, r[2].trace);
}

/// Mean success rate over seeds of one subject's real-EEG participant in the paper's 540 s
/// setpoint run.
fn success(dir: &std::path::Path, seeds: &[u64]) -> (f64, f64) {
    let a = args(dir, &[]);
    let (template, settings) = experiment::build(&a).unwrap();
    let cv = settings
        .eeg
        .as_ref()
        .and_then(|e| e.imagery_cv_balanced_accuracy_trials)
        .unwrap();
    let runs = experiment::run_seeds(&template, seeds, 2, Speed::Max, &|_, _| {}).unwrap();
    let sr = runs
        .iter()
        .map(|r| r.setpoint.as_ref().unwrap().success_rate)
        .sum::<f64>()
        / runs.len() as f64;
    (sr, cv)
}

#[test]
fn a_person_whose_eeg_decodes_well_reaches_clearly_more_setpoints_than_one_near_chance() {
    let seeds: Vec<u64> = (0..6).collect();
    let (good, good_cv) = success(&subject("SOFTBCI_EEG_GOOD", "S007"), &seeds);
    let (chance, chance_cv) = success(&subject("SOFTBCI_EEG_CHANCE", "S009"), &seeds);
    assert!(
        good_cv > chance_cv + 0.15,
        "the pair is not a good and a near-chance decoder: CV {good_cv:.3} vs {chance_cv:.3}"
    );
    // Clearly more: at least two more of the nine setpoints on average over six seeds.
    assert!(
        good >= chance + 2.0 / 9.0,
        "success {good:.3} (CV {good_cv:.3}) vs {chance:.3} (CV {chance_cv:.3})"
    );
}

#[test]
fn bad_folders_runs_and_classes_are_named() {
    let s007 = data_dir().join("S007");
    let msg = |set: &[(&str, &str)], dir: &std::path::Path| {
        let a = args_with(dir, set, &[]);
        format!("{:#}", experiment::build(&a).unwrap_err())
    };
    // Train and play runs overlap.
    let m = msg(&[("--eeg-play-runs", "R08,R12")], &s007);
    assert!(m.contains("S007R08.edf") && m.contains("both"), "{m}");
    // A channel that is not there.
    let m = msg(&[("--eeg-derivation", "FC3-CP3,FCz-CPz,XX-CP4")], &s007);
    assert!(m.contains("S007R04.edf") && m.contains("\"XX\""), "{m}");
    // A class the training runs do not have.
    let m = msg(&[("--eeg-classes", "T0=rest,T9=imagery")], &s007);
    assert!(m.contains("S007R04.edf") && m.contains("imagery"), "{m}");
    // A run that is not in the folder.
    let m = msg(&[("--eeg-play-runs", "R13")], &s007);
    assert!(m.contains("R13"), "{m}");
    // No such folder.
    let m = msg(&[], std::path::Path::new("/nonexistent/S999"));
    assert!(m.contains("/nonexistent/S999"), "{m}");

    // A play run without an epoch of a needed class: R12 with its T2 annotations renamed.
    let tmp = out_dir("bad-play");
    std::fs::create_dir_all(&tmp).unwrap();
    for r in ["R04", "R08"] {
        std::fs::copy(
            s007.join(format!("S007{r}.edf")),
            tmp.join(format!("S007{r}.edf")),
        )
        .unwrap();
    }
    let mut bytes = std::fs::read(s007.join("S007R12.edf")).unwrap();
    let header_len: usize = String::from_utf8_lossy(&bytes[184..192])
        .trim()
        .parse()
        .unwrap();
    // In the EDF+ annotation TALs, "T2" becomes "T3" (same length, the file stays valid).
    let mut k = header_len;
    while k + 3 < bytes.len() {
        if bytes[k] == 0x14 && bytes[k + 1] == b'T' && bytes[k + 2] == b'2' && bytes[k + 3] == 0x14
        {
            bytes[k + 2] = b'3';
        }
        k += 1;
    }
    std::fs::write(tmp.join("S007R12.edf"), &bytes).unwrap();
    let m = msg(&[], &tmp);
    assert!(m.contains("S007R12.edf") && m.contains("imagery"), "{m}");
    let _ = std::fs::remove_dir_all(&tmp);
}
