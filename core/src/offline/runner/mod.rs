//! The offline experiment driver: one protocol run by an [`Engine`] inside a [`SimWorld`] on a
//! virtual clock, as fast as the CPU allows, returning the metrics and a trace for the figures.
//!
//! A run is: (signal level only) a simulated Graz calibration of both classifiers and decoder
//! training, a short settling period at the start attractor, then the task — setpoint
//! regulation, the privileged baseline or the ADL push-button task. Time advances in control
//! periods `t_k = k / control_rate`; the world steps the plant, the participant and the Engine at
//! each `t_k`.
//!
//! **Invariant:** a run is a pure function of its [`RunConfig`] (the seed is in
//! [`WorldConfig::seed`]): two runs with the same configuration give bit-identical results. The
//! progress callback observes the run and cannot change it (the CLI uses it to pace the clock in
//! real time).

use crate::bmi::Axis;
use crate::control::ImpedanceGains;
use crate::decode::Classifier;
use crate::decode::{DecoderConfig, TrainedDecoder};
use crate::engine::{
    Command, Counters, Engine, EngineBuildError, EngineConfig, Event, MarkerKind, Output, Protocol,
};
use crate::experiment::adl::{
    AdlError, AdlReport, ButtonConfig, ButtonTask, PresetPolicy, PresetPolicyRun, PushButton,
};
use crate::experiment::graz::GrazConfig;
use crate::experiment::setpoint::{SetpointReport, SetpointStep};
use crate::model::Vec2;
use crate::offline::world::{ParticipantLevel, SimWorld, WorldConfig, simulated_calibration};
use crate::sim::SimError;
use crate::sim::eeg_participant::{LabelScore, OnlineAccuracy, PlayStats};
use crate::sim::participant::Intent;
use crate::sim::plant::NoForce;

mod config;
mod result;
mod sweep;

pub use config::*;
pub use result::*;
pub use sweep::*;

/// Runs one experiment. `progress` is called every control tick.
///
/// # Errors
/// [`RunError`] if a part cannot be built or the Engine refuses the protocol.
pub fn run(config: &RunConfig, progress: &mut dyn FnMut(Progress)) -> Result<RunResult, RunError> {
    let dt = 1.0 / config.engine.control_rate_hz;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(RunError::Invalid("control rate must be positive".into()));
    }
    if !(config.settle_secs.is_finite() && config.settle_secs >= 0.0) {
        return Err(RunError::Invalid("settle_secs must be ≥ 0".into()));
    }
    // A fixed-stiffness run keeps its stiffness: the sustained clench switches presets only
    // when the participant chooses them (a long clench of a slow jaw decoder would otherwise
    // change the gains of a setpoint run).
    let mut engine_config = config.engine.clone();
    if !matches!(&config.task, Task::Adl(a) if a.presets.is_some()) {
        engine_config.sustained_clench.enabled = false;
    }
    let mut engine = Engine::new(engine_config)?;
    let mut world = SimWorld::new(config.world.clone())?;
    let task_secs = config.task.duration_secs();
    let mut out = Vec::new();

    // 1. Calibration (signal level): the decoder is trained on what the participant produced.
    let mut t = 0.0;
    let calibration = if let Some(pre) = &config.trained {
        handle(
            &mut engine,
            t,
            Command::LoadDecoder(Box::new(pre.decoder.clone())),
            &mut out,
            "load decoder",
        )?;
        Some(pre.summary)
    } else if config.world.level == ParticipantLevel::Eeg {
        return Err(RunError::Invalid(
            "the real-EEG participant needs a trained decoder".into(),
        ));
    } else if config.world.level == ParticipantLevel::Signal {
        let (decoder, summary) = calibrate(&mut engine, &mut world, config, dt, progress)?;
        t = summary.duration_secs;
        handle(
            &mut engine,
            t,
            Command::LoadDecoder(Box::new(decoder)),
            &mut out,
            "load decoder",
        )?;
        Some(summary)
    } else {
        None
    };
    let mut k = (t / dt).round() as u64;

    // 2. Settle at the start attractor.
    let k_task = k + (config.settle_secs / dt).round() as u64;
    while k < k_task {
        k += 1;
        let t = k as f64 * dt;
        out.clear();
        world.step(&mut engine, t, &mut out, None)?;
        progress(Progress {
            phase: Phase::Settling,
            t_secs: t,
            task_t_secs: t - k_task as f64 * dt,
            task_secs,
        });
    }
    let t0 = k_task as f64 * dt;

    // 3. The task.
    let mut policy = None;
    let (protocol, mut button) = match &config.task {
        Task::Setpoint { steps, privileged } => (
            Protocol::Setpoint {
                steps: steps.clone(),
                privileged: *privileged,
            },
            None,
        ),
        Task::Adl(a) => {
            if !(a.press_depth_m.is_finite() && a.duration_secs.is_finite()) {
                return Err(RunError::Invalid(
                    "ADL depth and duration must be finite".into(),
                ));
            }
            let mut protocol = a.protocol();
            if let (Some(p), Protocol::Adl { gains, .. }) = (&a.presets, &mut protocol) {
                let bank = &config.engine.presets;
                let i = bank
                    .index_of(&p.start)
                    .map_err(|e| RunError::Invalid(e.to_string()))?;
                for name in [&p.press, &p.release] {
                    bank.index_of(name)
                        .map_err(|e| RunError::Invalid(e.to_string()))?;
                }
                *gains = bank.gains(i).unwrap_or(*gains);
                policy = Some(PresetPolicyRun::new(PresetPolicy::clone(p)));
            }
            (protocol, Some(ButtonTask::new(a.button, t0)?))
        }
    };
    out.clear();
    handle(
        &mut engine,
        t0,
        Command::Start(protocol),
        &mut out,
        "start protocol",
    )?;
    let mut trace = Trace::default();
    collect_events(&out, t0, &mut trace);
    let mut axis_switches = 0usize;
    let mut tick = 0usize;
    let mut adl_report = None;
    let window_secs = config
        .trained
        .as_ref()
        .and_then(|p| p.decoder.imagery.as_ref().or(p.decoder.jaw.as_ref()))
        .map(|m| m.front_end.window_secs);
    let mut score = LabelScore::default();
    while engine.protocol_running() {
        k += 1;
        let t = k as f64 * dt;
        out.clear();
        let (force_n, spraying) = match button.as_mut() {
            Some(task) => {
                if let Some(p) = policy.as_mut() {
                    let ee = world.plant().ee_pose();
                    let cap = Vec2::from(task.button.config().centre_m);
                    let d = (Vec2::new(ee.x_m, ee.y_m) - cap).norm();
                    let touching = task.contact.touching();
                    let shown = engine.active_preset();
                    let clench = p.clenching(t, d, touching, task.spraying, shown);
                    world.set_intent_override(clench.then_some(Intent::Clench));
                }
                world.step_with_force(&mut engine, t, &mut out, None, &task.button)?;
                let att = Vec2::from(engine.participant_view().attractor_m);
                let plant = world.plant();
                let spraying = task.after_step(t, &plant.ee_pose(), &plant.ee_velocity(), &att);
                adl_report = Some(task.monitor.report());
                (task.contact.normal_n, spraying)
            }
            None => {
                world.step_with_force(&mut engine, t, &mut out, None, &NoForce)?;
                (0.0, false)
            }
        };
        axis_switches += collect_events(&out, t0, &mut trace);
        if let Some(w) = window_secs {
            score_labels(&out, &world, w, &mut score);
        }
        if config.trace_every_ticks > 0 && tick.is_multiple_of(config.trace_every_ticks) {
            trace
                .samples
                .push(sample(&engine, &world, t - t0, force_n, spraying));
        }
        tick += 1;
        progress(Progress {
            phase: Phase::Task,
            t_secs: t,
            task_t_secs: t - t0,
            task_secs,
        });
    }
    let snap = engine.snapshot();
    Ok(RunResult {
        task: config.task.name().to_string(),
        seed: config.world.seed,
        participant: config.world.level,
        task_secs,
        setpoint: snap.setpoint_report,
        adl: adl_report,
        calibration,
        online: world.eeg_participant().map(|_| score.accuracy()),
        eeg_play: world.eeg_participant().map(|p| p.stats()),
        axis_switches,
        counters: snap.counters,
        trace,
    })
}

/// Scores the labels of the Engine's own decoder among `out` against the EEG the real-EEG
/// participant played over each label's window (`window_secs` ending at its last sample).
fn score_labels(out: &[Output], world: &SimWorld, window_secs: f64, score: &mut LabelScore) {
    let period = 1.0 / crate::sim::participant::EEG_RATE_HZ;
    for o in out {
        if let Output::Labels {
            t_window_end_secs: Some(end),
            pair,
            source: crate::engine::LabelSource::Decoder,
            ..
        } = o
            && let Some(played) = world.eeg_played_over(end - window_secs + period, *end)
        {
            score.add(
                played,
                pair.imagery == crate::bmi::ImageryClass::Imagery,
                pair.clench,
            );
        }
    }
}

/// Step starts and jaw switches among the outputs; returns the number of switches.
fn collect_events(out: &[Output], t0: f64, trace: &mut Trace) -> usize {
    let mut switches = 0;
    for o in out {
        if let Output::Marker(m) = o {
            match m.kind {
                MarkerKind::StepStarted { .. } => trace.step_starts_secs.push(m.t_secs - t0),
                MarkerKind::AxisChanged { by_jaw: true, .. } => {
                    trace.axis_switches_secs.push(m.t_secs - t0);
                    switches += 1;
                }
                MarkerKind::PresetChanged {
                    ref name, by_jaw, ..
                } => trace
                    .preset_changes
                    .push((m.t_secs - t0, name.to_string(), by_jaw)),
                _ => {}
            }
        }
    }
    switches
}

fn sample(
    engine: &Engine,
    world: &SimWorld,
    t_secs: f64,
    force_n: f64,
    spraying: bool,
) -> TraceSample {
    let view = engine.participant_view();
    let pose = world.plant().ee_pose();
    let q = world.state().q;
    let phi = world.applied_phi();
    TraceSample {
        t_secs,
        ee_m: [pose.x_m, pose.y_m],
        attractor_m: view.attractor_m,
        goal_m: view.goal_m,
        q: [q[0], q[1], q[2]],
        phi_rad: [phi[0], phi[1]],
        axis: view.axis,
        force_n,
        spraying,
    }
}

fn handle(
    engine: &mut Engine,
    t: f64,
    cmd: Command,
    out: &mut Vec<Output>,
    what: &'static str,
) -> Result<(), RunError> {
    engine
        .handle(t, Event::Command(cmd), out)
        .map_err(|e| RunError::Refused {
            what,
            message: e.to_string(),
        })
}

fn calibrate(
    engine: &mut Engine,
    world: &mut SimWorld,
    config: &RunConfig,
    dt: f64,
    progress: &mut dyn FnMut(Progress),
) -> Result<(TrainedDecoder, CalibrationSummary), RunError> {
    let plan = &config.calibration;
    let mut recordings = Vec::with_capacity(2);
    let mut t = 0.0;
    for (graz, trials, seed) in [
        (
            Classifier::Imagery,
            plan.imagery_trials_per_class,
            plan.seed,
        ),
        (
            Classifier::Jaw,
            plan.jaw_trials_per_class,
            plan.seed.wrapping_add(1),
        ),
    ] {
        let graz_config = GrazConfig {
            trials_per_class: trials,
            ..GrazConfig::default()
        };
        let (rec, t_end) = simulated_calibration(engine, world, t, dt, graz, graz_config, seed)?;
        recordings.push(rec);
        t = t_end;
        progress(Progress {
            phase: Phase::Calibration,
            t_secs: t,
            task_t_secs: f64::NEG_INFINITY,
            task_secs: config.task.duration_secs(),
        });
    }
    let (model, report) = crate::decode::train(&recordings, &plan.decoder)
        .map_err(|e| RunError::Training(e.to_string()))?;
    Ok((model, CalibrationSummary::of(&report, t)))
}
