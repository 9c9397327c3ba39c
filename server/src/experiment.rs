//! `softbci experiment setpoint|privileged|adl|fit|track|fit-plant`: the paper's evaluation in
//! simulation (`track`: a real run's trajectory on a chosen plant, see [`track`]; `fit-plant`:
//! plant effects fitted to the real runs, see [`fit_plant`]).
//!
//! Each run is [`softbci_core::offline::runner::run`] — the Engine, the simulated plant and the
//! simulated participant on a virtual clock — so the numbers come from the same code the live
//! console runs. One seed writes `report.json` (per-step metrics; `success_rate` and
//! `mean_response_time_secs` at the top level), `summary.md`, `trace.csv` and the figures
//! (`fig_xy`, `fig_q`, `fig_phi`, as SVG and PNG). `--seeds A..B` runs every seed (in parallel,
//! `--jobs`), writes the aggregate (mean ± sd over seeds) to `report.json` and `summary.md`, each
//! run to `runs/seed-N.json`, and the figures of the first seed. `fit` searches the label-level
//! participant's imagery accuracy and perceptual tolerance for the paper's success rate and
//! response time (see `docs/results.md`).
//!
//! `report.json` holds no wall-clock data: the same arguments give a byte-identical file.

mod args;
pub(crate) mod figures;
mod report;
mod summary;
mod trace;

pub use args::*;
pub use report::*;
use summary::*;
use trace::*;
mod fit;
pub mod fit_plant;
pub mod robot_data;
pub mod track;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde::Serialize;
use softbci_core::control::ImpedanceGains;
use softbci_core::engine::IntegralConfig;
use softbci_core::experiment::adl::AdlReport;
use softbci_core::experiment::setpoint::{SetpointReport, SetpointStep, paper_sequence};
use softbci_core::model::Vec2;
use softbci_core::offline::runner::{
    self, AdlTask, MisalignmentSweep, Phase, RunConfig, RunResult, Task,
};
use softbci_core::offline::world::ParticipantLevel;
use softbci_core::sim::eeg_participant::{OnlineAccuracy, PlayStats};
use softbci_core::sim::effects::PlantEffects;
use softbci_core::sim::participant::{LabelParticipantConfig, PolicyConfig, Watch};
use softbci_core::sim::plant::Plant;

use crate::eeg_input::{EegSourceArgs, EegSourceSummary};
use crate::metrics::RunMetrics;

fn setpoint_steps(args: &ExperimentArgs) -> anyhow::Result<(String, Vec<SetpointStep>)> {
    if !(args.step_secs.is_finite() && args.step_secs > 0.0) {
        bail!("--step-secs must be positive");
    }
    let (name, mut steps) = if args.sequence == "paper" {
        ("paper".to_string(), paper_sequence(args.step_secs))
    } else if let Some(seed) = args.sequence.strip_prefix("random:") {
        let seed: u64 = seed
            .parse()
            .with_context(|| format!("--sequence {}: SEED must be an integer", args.sequence))?;
        let params = softbci_core::model::HsaParams::fpu_with_end_effector();
        let plant = Plant::new(params.clone(), softbci_core::sim::plant::PlantConfig::FAST)?;
        let phi_max = params.phi_max_rad[0].min(params.phi_max_rad[1]);
        let steps = softbci_core::experiment::setpoint::random_sequence(
            seed,
            args.steps,
            args.step_secs,
            phi_max,
            0.6,
            |phi| {
                plant
                    .steady_state(&Vec2::from(phi))
                    .ok()
                    .map(|s| [s.pose.x_m, s.pose.y_m])
            },
        );
        (format!("random:{seed}"), steps)
    } else {
        bail!("--sequence must be `paper` or `random:SEED`");
    };
    if args.steps == 0 {
        bail!("--steps must be at least 1");
    }
    steps.truncate(args.steps);
    Ok((name, steps))
}

/// The participant for `model` with the command-line overrides.
fn participant(args: &ExperimentArgs) -> anyhow::Result<LabelParticipantConfig> {
    let mut p = match args.model {
        ParticipantPreset::Training => LabelParticipantConfig::default(),
        ParticipantPreset::Fitted => LabelParticipantConfig::paper_fit(),
    };
    let frac = |name: &str, v: f64, lo: f64, hi: f64| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(anyhow::anyhow!("--{name} must be in [{lo}, {hi}], got {v}"))
        }
    };
    if let Some(v) = args.imagery_accuracy {
        p.imagery.accuracy = frac("imagery-accuracy", v, 0.0, 1.0)?;
    }
    if let Some(v) = args.imagery_correlation {
        p.imagery.error_correlation = frac("imagery-correlation", v, 0.0, 0.999)?;
    }
    if let Some(v) = args.jaw_accuracy {
        p.jaw.accuracy = frac("jaw-accuracy", v, 0.0, 1.0)?;
    }
    if let Some(v) = args.jaw_correlation {
        p.jaw.error_correlation = frac("jaw-correlation", v, 0.0, 0.999)?;
    }
    if let Some(v) = args.tolerance_mm {
        let v = frac("tolerance-mm", v, 0.0, 50.0)? * 1e-3;
        p.policy.tolerance_m = v;
        p.policy.switch_threshold_m = v;
    }
    if let Some(v) = args.reaction_secs {
        p.policy.reaction_secs = frac("reaction-secs", v, 0.0, 2.5)?;
    }
    if let Some(v) = args.lapses_per_min {
        p.policy.lapses_per_min = frac("lapses-per-min", v, 0.0, 60.0)?;
    }
    if let Some(v) = args.lapse_secs {
        p.policy.lapse_mean_secs = frac("lapse-secs", v, 0.0, 600.0)?;
    }
    p.policy.watch = match args.watch {
        WatchArg::Attractor => Watch::Attractor,
        WatchArg::EndEffector => Watch::EndEffector,
    };
    Ok(p)
}

/// The run template (seed 0) and its settings for the report.
///
/// # Errors
/// If an option is out of range.
pub fn build(args: &ExperimentArgs) -> anyhow::Result<(RunConfig, RunSettings)> {
    let level = match args.participant {
        ParticipantArg::Label => ParticipantLevel::Label,
        ParticipantArg::Signal => ParticipantLevel::Signal,
        ParticipantArg::Eeg => ParticipantLevel::Eeg,
    };
    if args.kind == Kind::Fit && level == ParticipantLevel::Eeg {
        bail!("fit searches the label-level participant; run setpoint with --participant eeg");
    }
    let (sequence, steps) = setpoint_steps(args)?;
    let gains = match (args.stiffness, args.gains.unwrap_or(GainsArg::Paper)) {
        (StiffnessArg::Paper, g) => g,
        (StiffnessArg::Isotropic, GainsArg::Paper | GainsArg::Isotropic) => GainsArg::Isotropic,
        // The participant presses with the `press` preset, the paper's stiffness.
        (StiffnessArg::Participant, GainsArg::Paper) => GainsArg::Paper,
        (s, g) => bail!("--stiffness {s:?} and --gains {g:?} contradict each other; give one"),
    };
    let gains_arg = gains;
    let gains = gains.gains()?;
    if !(args.adl_secs.is_finite() && args.adl_secs > 0.0) {
        bail!("--adl-secs must be positive");
    }
    let task = match args.kind {
        Kind::Setpoint | Kind::Fit => Task::Setpoint {
            steps: steps.clone(),
            privileged: false,
        },
        Kind::Privileged => Task::Setpoint {
            steps: steps.clone(),
            privileged: true,
        },
        Kind::Track | Kind::FitPlant => bail!("track and fit-plant are not tasks"),
        Kind::Adl => Task::Adl(AdlTask {
            gains,
            duration_secs: args.adl_secs,
            presets: (args.stiffness == StiffnessArg::Participant).then(Box::default),
            ..AdlTask::default()
        }),
    };
    let mut cfg = RunConfig::new(task, level, 0);
    cfg.engine.planner.clamp_to_workspace = !args.no_clamp;
    cfg.engine.planner.dead_band = args.dead_band;
    cfg.engine.integral = IntegralConfig {
        gain_per_s: args.integral_gain,
        max_offset_m: args.integral_max_mm * 1e-3,
    };
    cfg.engine
        .planner
        .validate()
        .map_err(|e| anyhow::anyhow!("planner: {e}"))?;
    let label = participant(args)?;
    cfg.world.label = label;
    cfg.world.signal.policy = label.policy;
    cfg.world.effects = track::load_plant(&args.track.plant)?;
    let level = cfg.world.level;
    let eeg = if level == ParticipantLevel::Eeg {
        let source = args.eeg.prepare(|_| {})?;
        cfg.world.eeg = Some(source.bank);
        cfg.trained = Some(source.trained);
        Some(source.summary)
    } else {
        None
    };
    let settings = RunSettings {
        kind: cfg.task.name().to_string(),
        participant: level,
        model: args.model,
        label: (level == ParticipantLevel::Label).then_some(label),
        policy: label.policy,
        clamp_to_workspace: !args.no_clamp,
        dead_band: args.dead_band,
        integral: cfg.engine.integral,
        sequence,
        steps: if matches!(cfg.task, Task::Adl(_)) {
            Vec::new()
        } else {
            steps
        },
        adl: match &cfg.task {
            Task::Adl(a) => Some(a.clone()),
            Task::Setpoint { .. } => None,
        },
        adl_gains: matches!(cfg.task, Task::Adl(_)).then_some(gains_arg),
        adl_stiffness: matches!(cfg.task, Task::Adl(_)).then_some(args.stiffness),
        control_rate_hz: cfg.engine.control_rate_hz,
        eeg,
        plant: args.track.plant.clone(),
        plant_effects: cfg.world.effects,
    };
    Ok((cfg, settings))
}

/// Runs `template` for every seed on `jobs` threads; results in seed order. `tick` is called
/// from the workers with the virtual seconds advanced.
///
/// # Errors
/// The first run that failed.
pub fn run_seeds(
    template: &RunConfig,
    seeds: &[u64],
    jobs: usize,
    speed: Speed,
    tick: &(dyn Fn(u64, Phase) + Sync),
) -> anyhow::Result<Vec<RunResult>> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<RunResult>>>> =
        Mutex::new((0..seeds.len()).map(|_| None).collect());
    let jobs = jobs.clamp(1, seeds.len().max(1));
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let mut handles = Vec::with_capacity(jobs);
        for w in 0..jobs {
            let (next, results) = (&next, &results);
            let handle = std::thread::Builder::new()
                .name(format!("experiment-{w}"))
                .spawn_scoped(scope, move || {
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        let Some(&seed) = seeds.get(i) else { break };
                        let mut cfg = template.clone();
                        cfg.world.seed = seed;
                        let r = run_one(&cfg, speed, tick);
                        if let Ok(mut slots) = results.lock() {
                            slots[i] = Some(r);
                        }
                    }
                })
                .context("starting an experiment worker")?;
            handles.push(handle);
        }
        for h in handles {
            h.join()
                .map_err(|_| anyhow::anyhow!("an experiment worker panicked"))?;
        }
        Ok(())
    })?;
    let slots = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("an experiment worker panicked"))?;
    slots
        .into_iter()
        .zip(seeds)
        .map(|(r, seed)| {
            r.unwrap_or_else(|| Err(anyhow::anyhow!("seed {seed} did not run")))
                .with_context(|| format!("seed {seed}"))
        })
        .collect()
}

fn run_one(
    cfg: &RunConfig,
    speed: Speed,
    tick: &(dyn Fn(u64, Phase) + Sync),
) -> anyhow::Result<RunResult> {
    let wall0 = Instant::now();
    let mut last_whole = 0i64;
    let mut virt0: Option<f64> = None;
    let mut progress = |p: runner::Progress| {
        if speed == Speed::Realtime {
            let v0 = *virt0.get_or_insert(p.t_secs);
            if let Ok(due) = Duration::try_from_secs_f64(p.t_secs - v0) {
                let now = wall0.elapsed();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
        }
        let whole = p.task_t_secs.max(0.0).floor() as i64;
        if p.phase != Phase::Task {
            tick(0, p.phase);
        } else if whole > last_whole {
            tick((whole - last_whole) as u64, p.phase);
            last_whole = whole;
        }
    };
    Ok(runner::run(cfg, &mut progress)?)
}

fn bar(total_secs: u64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total_secs);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {bar:30} {pos}/{len} s simulated  {msg}  [{elapsed_precise}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Runs `softbci experiment`.
///
/// # Errors
/// On invalid options, a failed run or an I/O error.
pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    if args.kind == Kind::Fit {
        return fit::run(&args);
    }
    if args.kind == Kind::Track {
        return track::run(&args);
    }
    if args.kind == Kind::FitPlant {
        return fit_plant::run(&args);
    }
    let seeds = match &args.seeds {
        Some(s) => parse_seeds(s)?,
        None => vec![args.seed],
    };
    let (template, settings) = build(&args)?;
    let jobs = if args.speed == Speed::Realtime {
        1
    } else {
        args.jobs.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
        })
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let task_secs = template.task.duration_secs();
    let pb = bar((task_secs.ceil() as u64) * seeds.len() as u64);
    pb.set_message(format!(
        "{} × {} seed(s), {:?} participant",
        settings.kind,
        seeds.len(),
        settings.participant
    ));
    let wall = Instant::now();
    let tick = |secs: u64, phase: Phase| {
        if phase == Phase::Calibration {
            pb.set_message("simulated Graz calibration and decoder training");
        } else if secs > 0 {
            pb.inc(secs);
        }
        pb.tick();
    };
    let results = run_seeds(&template, &seeds, jobs, args.speed, &tick)?;
    pb.finish_and_clear();
    let sweeps = if matches!(template.task, Task::Adl(_)) && !args.no_sweep {
        pb.set_message("misalignment sweep");
        misalignment(&template)?
    } else {
        Vec::new()
    };
    let written = write_outputs(
        &args.out,
        &settings,
        &seeds,
        &results,
        &sweeps,
        !args.no_figures,
    )?;
    println!("{}", headline(&settings, &results));
    println!(
        "{} run(s) of {:.0} s simulated in {:.1} s wall; wrote {} files to {}",
        results.len(),
        task_secs,
        wall.elapsed().as_secs_f64(),
        written.len(),
        args.out.display()
    );
    Ok(())
}

/// The misalignment sweeps of an ADL template: its gains, then the isotropic BCI gains.
fn misalignment(template: &RunConfig) -> anyhow::Result<Vec<MisalignmentSweep>> {
    let Task::Adl(task) = &template.task else {
        return Ok(Vec::new());
    };
    let offsets: Vec<f64> = (-15..=15).map(|i| f64::from(i) * 2e-3).collect();
    let mut out = Vec::new();
    for gains in [task.gains, ImpedanceGains::paper_bci()] {
        let t = AdlTask {
            gains,
            ..task.clone()
        };
        out.push(runner::misalignment_sweep(
            &template.engine,
            &template.world,
            &t,
            &offsets,
        )?);
        if gains == ImpedanceGains::paper_bci() && task.gains == gains {
            break;
        }
    }
    Ok(out)
}

/// Writes the reports, the trace and the figures; returns the files written.
///
/// # Errors
/// On an I/O or drawing error.
pub fn write_outputs(
    dir: &Path,
    settings: &RunSettings,
    seeds: &[u64],
    results: &[RunResult],
    sweeps: &[MisalignmentSweep],
    draw: bool,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let write = |path: PathBuf, text: String, files: &mut Vec<PathBuf>| -> anyhow::Result<()> {
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        files.push(path);
        Ok(())
    };
    let Some(first) = results.first() else {
        bail!("no runs");
    };
    if results.len() == 1 {
        let report = single(settings, first, sweeps);
        write(
            dir.join("report.json"),
            serde_json::to_string_pretty(&report)?,
            &mut files,
        )?;
        write(dir.join("summary.md"), summary_single(&report), &mut files)?;
    } else {
        let runs_dir = dir.join("runs");
        std::fs::create_dir_all(&runs_dir)
            .with_context(|| format!("creating {}", runs_dir.display()))?;
        for r in results {
            write(
                runs_dir.join(format!("seed-{}.json", r.seed)),
                serde_json::to_string_pretty(&single(settings, r, &[]))?,
                &mut files,
            )?;
        }
        let report = aggregate(settings, seeds, results, sweeps);
        write(
            dir.join("report.json"),
            serde_json::to_string_pretty(&report)?,
            &mut files,
        )?;
        write(
            dir.join("summary.md"),
            summary_aggregate(&report),
            &mut files,
        )?;
    }
    write(dir.join("trace.csv"), trace_csv(first), &mut files)?;
    if draw {
        let ctx = figures::FigureContext {
            title: format!(
                "{} (seed {}, {} participant)",
                settings.kind,
                first.seed,
                level_name(settings.participant)
            ),
            adl: settings.adl.as_ref().map(|a| figures::AdlFigure {
                spray_force_n: a.button.spray_force_n,
            }),
            radius_m: first.setpoint.as_ref().map_or(0.002, |s| s.radius_m),
        };
        files.extend(figures::write_all(dir, &first.trace, &ctx)?);
    }
    Ok(files)
}

/// The workspace check of an ADL goal (for the summary of `softbci experiment adl`).
pub fn goal_in_workspace(task: &AdlTask) -> anyhow::Result<bool> {
    let params = softbci_core::model::HsaParams::fpu_with_end_effector();
    let ws = softbci_core::sim::workspace::Workspace::from_actuation_sweeps(&params, 101)?;
    Ok(ws.contains(&Vec2::from(task.button.goal_m(task.press_depth_m))))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn args(line: &str) -> ExperimentArgs {
        crate::test_kit::parse_args(std::iter::once("experiment").chain(line.split_whitespace()))
    }

    #[test]
    fn seeds_parse_as_ranges_and_lists() {
        assert_eq!(parse_seeds("0..3").unwrap(), vec![0, 1, 2]);
        assert_eq!(parse_seeds("2..=4").unwrap(), vec![2, 3, 4]);
        assert_eq!(parse_seeds("1, 5,9").unwrap(), vec![1, 5, 9]);
        assert!(parse_seeds("3..3").is_err());
        assert!(parse_seeds("a..b").is_err());
    }

    #[test]
    fn stats_use_the_sample_sd_and_skip_non_finite_values() {
        let s = Stat::of([1.0, 2.0, 3.0, f64::NAN]).unwrap();
        assert!((s.mean - 2.0).abs() < 1e-12 && (s.sd - 1.0).abs() < 1e-12 && s.n == 3);
        assert!(Stat::of([f64::NAN]).is_none());
        assert_eq!(Stat::of([4.0]).unwrap().sd, 0.0);
    }

    #[test]
    fn options_reach_the_run_configuration() {
        let a = args(
            "setpoint --no-clamp --dead-band 0.1 --steps 3 --step-secs 5 --imagery-accuracy 0.7 \
             --tolerance-mm 2.5",
        );
        let (cfg, settings) = build(&a).unwrap();
        assert!(!cfg.engine.planner.clamp_to_workspace);
        assert_eq!(cfg.engine.planner.dead_band, 0.1);
        assert_eq!(cfg.world.label.imagery.accuracy, 0.7);
        assert_eq!(cfg.world.label.policy.tolerance_m, 0.0025);
        assert_eq!(cfg.world.label.policy.switch_threshold_m, 0.0025);
        assert_eq!(settings.steps.len(), 3);
        assert!((cfg.task.duration_secs() - 15.0).abs() < 1e-12);
        assert!(build(&args("setpoint --imagery-accuracy 1.5")).is_err());
        assert!(build(&args("setpoint --dead-band 0.7")).is_err());
        assert!(build(&args("setpoint --sequence nonsense")).is_err());
        let (p, _) = build(&args("privileged")).unwrap();
        assert_eq!(p.world.level, ParticipantLevel::None);
        let (r, s) = build(&args("setpoint --sequence random:3 --steps 4")).unwrap();
        assert_eq!(s.steps.len(), 4);
        assert_eq!(s.sequence, "random:3");
        assert!(matches!(r.task, Task::Setpoint { .. }));
    }

    #[test]
    fn the_plant_and_integral_action_reach_every_experiment_and_its_report() {
        for kind in ["setpoint", "privileged", "adl"] {
            let (cfg, settings) = build(&args(&format!(
                "{kind} --plant fitted --integral-gain 0.5 --integral-max-mm 30"
            )))
            .unwrap();
            assert_eq!(
                cfg.world.effects,
                track::load_plant("fitted").unwrap(),
                "{kind}"
            );
            assert!(!settings.plant_effects.is_nominal());
            assert_eq!(settings.plant, "fitted");
            assert_eq!(cfg.engine.integral.gain_per_s, 0.5);
            assert!((cfg.engine.integral.max_offset_m - 0.030).abs() < 1e-15);
        }
        let (cfg, _) = build(&args("privileged")).unwrap();
        assert!(cfg.world.effects.is_nominal());
        assert_eq!(cfg.engine.integral.gain_per_s, 0.0);
        // Refused with the cause: a missing plant file, a negative gain (at the Engine's build).
        let err = build(&args("privileged --plant /no/such.toml")).unwrap_err();
        assert!(format!("{err:#}").contains("/no/such.toml"), "{err:#}");
        let (cfg, _) = build(&args("privileged --integral-gain=-1 --steps 1")).unwrap();
        let err = runner::run(&cfg, &mut |_| {}).unwrap_err();
        assert!(err.to_string().contains("integral"), "{err}");
    }

    #[test]
    fn a_tolerance_at_the_end_of_the_sweep_is_shown_as_a_lower_bound() {
        let point = |offset_m: f64, spraying_at_end| runner::MisalignmentPoint {
            offset_m,
            spraying_at_end,
            ee_offset_m: 0.0,
            normal_n: 1.0,
        };
        let s = MisalignmentSweep {
            gains: ImpedanceGains::paper_adl(),
            points: vec![
                point(-0.004, false),
                point(-0.002, true),
                point(0.0, true),
                point(0.002, true),
                point(0.004, true),
            ],
            tolerated_positive_m: 0.004,
            tolerated_negative_m: 0.002,
        };
        assert_eq!(tolerated_mm(&s, s.tolerated_positive_m, 1.0), "≥ 4");
        assert_eq!(tolerated_mm(&s, s.tolerated_negative_m, -1.0), "2");
        assert_eq!(tolerated_mm(&s, 0.0, 1.0), "0");
    }

    #[test]
    fn the_default_adl_goal_is_inside_the_workspace() {
        let (cfg, _) = build(&args("adl")).unwrap();
        let Task::Adl(task) = &cfg.task else {
            panic!("not an ADL task")
        };
        assert!(goal_in_workspace(task).unwrap());
    }

    #[test]
    fn the_same_seed_writes_the_same_report_and_figures_are_drawn() {
        let a = args("setpoint --steps 2 --step-secs 6 --seed 3");
        let (cfg, settings) = build(&a).unwrap();
        let dir = std::env::temp_dir().join(format!("softbci-exp-test-{}", std::process::id()));
        let mut bytes = Vec::new();
        for k in 0..2 {
            let d = dir.join(format!("run{k}"));
            std::fs::create_dir_all(&d).unwrap();
            let results = run_seeds(&cfg, &[3], 1, Speed::Max, &|_, _| {}).unwrap();
            let files = write_outputs(&d, &settings, &[3], &results, &[], k == 0).unwrap();
            bytes.push(std::fs::read(d.join("report.json")).unwrap());
            if k == 0 {
                for stem in ["fig_xy", "fig_q", "fig_phi"] {
                    let svg = std::fs::read_to_string(d.join(format!("{stem}.svg"))).unwrap();
                    assert!(svg.contains("<svg") && svg.contains("t [s]"), "{stem}");
                    let png = std::fs::read(d.join(format!("{stem}.png"))).unwrap();
                    assert_eq!(&png[1..4], b"PNG", "{stem}");
                }
                assert!(files.iter().any(|f| f.ends_with("summary.md")));
            }
        }
        assert_eq!(bytes[0], bytes[1]);
        let v: serde_json::Value = serde_json::from_slice(&bytes[0]).unwrap();
        assert!(v["success_rate"].is_number());
        assert_eq!(v["setpoint"]["steps"].as_array().unwrap().len(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn several_seeds_aggregate_in_seed_order() {
        let a = args("setpoint --steps 1 --step-secs 4 --seeds 0..3");
        let (cfg, settings) = build(&a).unwrap();
        let results = run_seeds(&cfg, &[0, 1, 2], 2, Speed::Max, &|_, _| {}).unwrap();
        assert_eq!(
            results.iter().map(|r| r.seed).collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        let rep = aggregate(&settings, &[0, 1, 2], &results, &[]);
        let sr = rep.aggregate.success_rate.unwrap();
        assert_eq!(sr.n, 3);
        let mean = results
            .iter()
            .map(|r| r.setpoint.as_ref().unwrap().success_rate)
            .sum::<f64>()
            / 3.0;
        assert!((sr.mean - mean).abs() < 1e-12);
        assert_eq!(rep.success_rate, Some(sr.mean));
    }
}
