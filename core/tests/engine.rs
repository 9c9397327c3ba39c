//! The Engine driven by the simulated world on a virtual clock: closed-loop behaviour,
//! determinism, latency, holds, safety modes and rejection of bad events.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hash::{Hash, Hasher};

use softbci_core::bmi::{ImageryClass, LabelPair};
use softbci_core::control::{ContactConfig, ImpedanceGains};
use softbci_core::decode::{self, DecoderConfig};
use softbci_core::engine::{
    Command, Engine, EngineConfig, EngineError, Event, IntegralConfig, MarkerKind, Mode, Output,
    PoseLossPolicy, Protocol,
};
use softbci_core::experiment::graz::{CueClass, GrazConfig, GrazEvent, GrazKind};
use softbci_core::experiment::setpoint::{SetpointStep, paper_sequence};
use softbci_core::model::Pose;
use softbci_core::offline::world::{
    ParticipantLevel, SimWorld, WorldConfig, simulated_calibration,
};
use softbci_core::sim::participant::{ConfusionModel, LabelParticipantConfig};

const DT: f64 = 0.02;

fn world(level: ParticipantLevel, seed: u64) -> SimWorld {
    SimWorld::new(WorldConfig {
        level,
        seed,
        ..WorldConfig::default()
    })
    .unwrap()
}

/// Runs `n` ticks from tick index `k0`; returns outputs.
fn run(engine: &mut Engine, w: &mut SimWorld, k0: usize, n: usize) -> Vec<Output> {
    let mut out = Vec::new();
    for k in k0..k0 + n {
        w.step(engine, k as f64 * DT, &mut out, None).unwrap();
    }
    out
}

/// A default Engine running free control (toward `goal`, if given) beside a world of `level`.
fn free_control(
    level: ParticipantLevel,
    seed: u64,
    goal: Option<[f64; 2]>,
) -> (Engine, SimWorld, Vec<Output>) {
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let w = world(level, seed);
    let mut out = Vec::new();
    cmd(&mut e, 0.0, Command::Start(Protocol::FreeControl), &mut out);
    if goal.is_some() {
        cmd(&mut e, 0.0, Command::SetGoal(goal), &mut out);
    }
    (e, w, out)
}

/// Handles an operator command at `t`, which must be accepted.
fn cmd(e: &mut Engine, t: f64, c: Command, out: &mut Vec<Output>) {
    e.handle(t, Event::Command(c), out).unwrap();
}

fn ee(engine: &Engine) -> [f64; 2] {
    let p = engine.snapshot().ee.unwrap();
    [p.x_m, p.y_m]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[test]
fn free_control_with_a_label_participant_reaches_the_goal() {
    let (mut e, mut w, mut out) = free_control(ParticipantLevel::Label, 3, None);
    let goal = [-0.012, 0.150];
    cmd(&mut e, 0.0, Command::SetGoal(Some(goal)), &mut out);
    let start = dist(e.snapshot().attractor_m, goal);
    run(&mut e, &mut w, 0, 60 * 50);
    let s = e.snapshot();
    assert_eq!(s.mode, Mode::Running);
    // 75 % / 85 % accuracy: net drift 0.5 × 0.2 mm × 17.9 Hz ≈ 1.8 mm/s along the active axis.
    let d_att = dist(s.attractor_m, goal);
    let d_ee = dist(ee(&e), goal);
    assert!(start > 0.012, "start distance {start}");
    assert!(
        d_att < 0.004,
        "attractor {d_att} m from the goal after 60 s"
    );
    assert!(
        d_ee < 0.005,
        "end effector {d_ee} m from the goal after 60 s"
    );
    assert!(
        s.counters.labels > 1000 && s.counters.moves > 500,
        "{:?}",
        s.counters
    );
    assert!(s.counters.rejected == 0, "{:?}", s.last_rejection);
}

#[test]
fn two_runs_with_the_same_seed_give_identical_outputs_and_other_seeds_differ() {
    fn digest(seed: u64) -> u64 {
        let (mut e, mut w, mut out) =
            free_control(ParticipantLevel::Label, seed, Some([0.01, 0.15]));
        out.extend(run(&mut e, &mut w, 0, 500));
        let mut h = std::collections::hash_map::DefaultHasher::new();
        for o in &out {
            match o {
                Output::Actuation { t_secs, phi_rad } => {
                    t_secs.to_bits().hash(&mut h);
                    phi_rad[0].to_bits().hash(&mut h);
                    phi_rad[1].to_bits().hash(&mut h);
                }
                other => format!("{other:?}").hash(&mut h),
            }
        }
        h.finish()
    }
    assert_eq!(digest(5), digest(5));
    assert_ne!(digest(5), digest(6));
}

#[test]
fn latency_from_window_end_to_actuation_is_under_one_control_period() {
    let (mut e, mut w, _) = free_control(ParticipantLevel::Label, 1, Some([0.02, 0.15]));
    run(&mut e, &mut w, 0, 1000);
    let l = e.snapshot().latency.end_to_end;
    // Only labels that moved the attractor are timed (≈ 0.7 × 17.9 labels/s × 20 s).
    assert!(l.count > 200, "{l:?}");
    assert!(l.p99_secs <= DT + 1e-3, "{l:?}");
    assert!(l.max_secs <= DT + 1e-9, "{l:?}");
}

#[test]
fn latency_runs_to_the_write_report_and_its_stages_add_up() {
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let mut out = Vec::new();
    cmd(&mut e, 0.0, Command::Start(Protocol::FreeControl), &mut out);
    let rest = Event::Configuration {
        q: [0.0; 3],
        q_dot: [0.0; 3],
    };
    e.handle(0.9, rest, &mut out).unwrap();
    e.handle(0.95, Event::Tick, &mut out).unwrap();
    let imagery = LabelPair {
        imagery: ImageryClass::Imagery,
        imagery_probability: None,
        clench: false,
        jaw_probability: None,
    };
    // Window end 0.998, label in the Engine 1.000, control step 1.0004, written 1.0011.
    e.handle(
        1.0,
        Event::Labels {
            pair: imagery,
            t_window_end_secs: Some(0.998),
        },
        &mut out,
    )
    .unwrap();
    assert!(e.control_step_due(), "the label moved the attractor");
    out.clear();
    e.handle(1.0004, Event::Tick, &mut out).unwrap();
    assert!(!e.control_step_due());
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Actuation { t_secs, .. } if *t_secs == 1.0004))
    );
    let l = e.snapshot().latency;
    assert_eq!(l.end_to_end.count, 0, "not written yet: {l:?}");
    assert_eq!((l.acquisition.count, l.to_tick.count), (1, 1));
    // A report outside [command time, event time] is refused and changes nothing.
    let early = Event::ActuationWritten {
        t_command_secs: 1.0004,
        t_written_secs: 1.0001,
    };
    assert!(e.handle(1.0012, early, &mut out).is_err());
    let late = Event::ActuationWritten {
        t_command_secs: 1.0004,
        t_written_secs: 1.5,
    };
    assert!(e.handle(1.0012, late, &mut out).is_err());
    assert_eq!(e.snapshot().latency.end_to_end.count, 0);
    let written = Event::ActuationWritten {
        t_command_secs: 1.0004,
        t_written_secs: 1.0011,
    };
    e.handle(1.0012, written, &mut out).unwrap();
    let l = e.snapshot().latency;
    // One label; `max` is exact (the quantiles are 50 µs bin edges).
    for (stage, s, want) in [
        ("acquisition", l.acquisition, 0.002),
        ("to_tick", l.to_tick, 0.0004),
        ("to_servo", l.to_servo, 0.0007),
        ("end_to_end", l.end_to_end, 0.0031),
    ] {
        assert_eq!(s.count, 1, "{stage}: {s:?}");
        assert!((s.max_secs - want).abs() < 1e-12, "{stage}: {s:?}");
    }
    // A second report of the same command counts nothing twice.
    let again = Event::ActuationWritten {
        t_command_secs: 1.0004,
        t_written_secs: 1.002,
    };
    e.handle(1.002, again, &mut out).unwrap();
    assert_eq!(e.snapshot().latency.end_to_end.count, 1);
}

#[test]
fn rejected_events_change_nothing_and_are_reported() {
    let (mut e, mut w, mut out) = free_control(ParticipantLevel::None, 1, None);
    run(&mut e, &mut w, 0, 10);
    let before = e.snapshot();
    let t = 9.0 * DT; // the time of the last tick
    let bad: Vec<(Event<'_>, &str)> = vec![
        (Event::Tick, "tick"), // same time as the last tick
        (
            Event::Eeg {
                t_first_sample_secs: t,
                samples: &[[0.0, f64::NAN, 0.0]],
            },
            "not finite",
        ),
        (
            Event::Pose {
                pose: Pose {
                    x_m: f64::NAN,
                    y_m: 0.14,
                    theta_rad: 0.0,
                },
                velocity: None,
            },
            "pose",
        ),
        (
            Event::Labels {
                pair: LabelPair {
                    imagery: ImageryClass::Imagery,
                    imagery_probability: Some(1.5),
                    clench: false,
                    jaw_probability: None,
                },
                t_window_end_secs: Some(t),
            },
            "probability",
        ),
        (Event::Command(Command::Stop), "no protocol"),
    ];
    // Make Stop a conflict: stop the running protocol first (accepted), then Stop again.
    cmd(&mut e, t, Command::Stop, &mut out);
    let mut n_rejected = 0;
    for (ev, needle) in bad {
        let err = e.handle(t, ev, &mut out).unwrap_err();
        n_rejected += 1;
        assert!(
            err.to_string().contains(needle),
            "{err} does not mention {needle}"
        );
    }
    let err = e.handle(0.1, Event::Tick, &mut out).unwrap_err();
    assert!(matches!(err, EngineError::OutOfOrder { .. }));
    n_rejected += 1;
    // Duplicate EEG: accept one chunk, then the same again.
    let chunk = [[1.0, 2.0, 3.0]; 4];
    e.handle(
        t,
        Event::Eeg {
            t_first_sample_secs: 0.1,
            samples: &chunk,
        },
        &mut out,
    )
    .unwrap();
    let err = e
        .handle(
            t,
            Event::Eeg {
                t_first_sample_secs: 0.1,
                samples: &chunk,
            },
            &mut out,
        )
        .unwrap_err();
    assert!(matches!(err, EngineError::DuplicateSamples { .. }), "{err}");
    n_rejected += 1;
    let after = e.snapshot();
    assert_eq!(after.attractor_m, before.attractor_m);
    assert_eq!(after.counters.rejected, n_rejected);
    assert!(after.last_rejection.is_some());
}

#[test]
fn e_stop_makes_safe_once_and_resume_restarts_from_the_end_effector() {
    let (mut e, mut w, mut out) = free_control(ParticipantLevel::Label, 2, Some([0.02, 0.15]));
    run(&mut e, &mut w, 0, 200);
    cmd(&mut e, 4.0, Command::EStop, &mut out);
    let stopped = run(&mut e, &mut w, 201, 100);
    assert!(
        !stopped
            .iter()
            .any(|o| matches!(o, Output::Actuation { .. }))
    );
    assert_eq!(e.snapshot().mode, Mode::EStopped);
    // The attractor does not move on labels while stopped.
    let a = e.snapshot().attractor_m;
    assert!(w.applied_phi().iter().all(|p| *p == 0.0));
    run(&mut e, &mut w, 301, 10);
    assert_eq!(e.snapshot().attractor_m, a);
    cmd(&mut e, 6.3, Command::Resume, &mut out);
    let s = e.snapshot();
    assert_eq!(s.mode, Mode::Running);
    let ee_now = [s.ee.unwrap().x_m, s.ee.unwrap().y_m];
    assert!(
        dist(s.attractor_m, ee_now) < 2e-3,
        "{:?} vs {ee_now:?}",
        s.attractor_m
    );
    let resumed = run(&mut e, &mut w, 316, 5);
    assert!(
        resumed
            .iter()
            .any(|o| matches!(o, Output::Actuation { .. }))
    );
    assert!(
        e.handle(6.5, Event::Command(Command::Resume), &mut out)
            .is_err()
    );
}

#[test]
fn pose_loss_holds_or_makes_safe_as_configured() {
    for policy in [PoseLossPolicy::Hold, PoseLossPolicy::MakeSafe] {
        let mut e = Engine::new(EngineConfig {
            on_pose_loss: policy,
            ..EngineConfig::default()
        })
        .unwrap();
        let mut w = world(ParticipantLevel::None, 1);
        run(&mut e, &mut w, 0, 50);
        // Ticks without measurements for 0.2 s.
        let mut out = Vec::new();
        for k in 50..60 {
            e.handle(k as f64 * DT, Event::Tick, &mut out).unwrap();
        }
        let s = e.snapshot();
        assert!(s.holds.no_pose);
        let actuations = out
            .iter()
            .filter(|o| matches!(o, Output::Actuation { .. }))
            .count();
        let safes = out
            .iter()
            .filter(|o| matches!(o, Output::MakeSafe { .. }))
            .count();
        match policy {
            PoseLossPolicy::Hold => {
                assert_eq!(s.mode, Mode::PoseLost { safe: false });
                assert!(actuations >= 4, "{actuations}");
                assert_eq!(safes, 0);
                // Measurements return: running again.
                run(&mut e, &mut w, 60, 2);
                assert_eq!(e.snapshot().mode, Mode::Running);
            }
            PoseLossPolicy::MakeSafe => {
                assert_eq!(s.mode, Mode::PoseLost { safe: true });
                assert_eq!(safes, 1);
                run(&mut e, &mut w, 60, 2);
                assert_eq!(e.snapshot().mode, Mode::PoseLost { safe: true });
                cmd(&mut e, 1.3, Command::Resume, &mut out);
                assert_eq!(e.snapshot().mode, Mode::Running);
            }
        }
    }
}

#[test]
fn a_label_dropout_holds_the_attractor_and_says_so() {
    let (mut e, mut w, _) = free_control(ParticipantLevel::Label, 4, None);
    run(&mut e, &mut w, 0, 50);
    assert!(!e.snapshot().holds.no_labels);
    // The label stream stops: only configuration + ticks (a world without participant).
    let mut quiet = world(ParticipantLevel::None, 4);
    let mut out = Vec::new();
    for k in 50..80 {
        quiet.step(&mut e, k as f64 * DT, &mut out, None).unwrap();
    }
    let s = e.snapshot();
    assert!(s.holds.no_labels, "{:?}", s.holds);
    assert!(out.iter().any(|o| matches!(
        o,
        Output::Marker(m) if matches!(m.kind, MarkerKind::Hold { active: true, .. })
    )));
}

#[test]
fn a_calibration_run_emits_every_cue_and_keeps_the_attractor_still() {
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let mut w = world(ParticipantLevel::Label, 1);
    let mut out = Vec::new();
    let config = GrazConfig {
        trials_per_class: 3,
        ..GrazConfig::default()
    };
    e.handle(
        0.0,
        Event::Command(Command::Start(Protocol::Calibration {
            graz: GrazKind::Imagery,
            config,
            seed: 9,
        })),
        &mut out,
    )
    .unwrap();
    let a0 = e.snapshot().attractor_m;
    out.extend(run(&mut e, &mut w, 0, 4000));
    let cues: Vec<CueClass> = out
        .iter()
        .filter_map(|o| match o {
            Output::Marker(m) => match m.kind {
                MarkerKind::Graz {
                    event: GrazEvent::Cue { class, .. },
                } => Some(class),
                _ => None,
            },
            _ => None,
        })
        .collect();
    assert_eq!(cues.len(), 6);
    assert_eq!(cues.iter().filter(|c| **c == CueClass::Imagery).count(), 3);
    assert!(out.iter().any(|o| matches!(
        o,
        Output::Marker(m) if matches!(m.kind, MarkerKind::ProtocolEnded { completed: true, .. })
    )));
    assert_eq!(e.snapshot().attractor_m, a0);
    assert!(!e.protocol_running());
}

#[test]
fn the_privileged_baseline_reaches_the_paper_setpoints() {
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let mut w = world(ParticipantLevel::None, 1);
    let mut out = Vec::new();
    let steps: Vec<SetpointStep> = paper_sequence(5.0).into_iter().take(4).collect();
    e.handle(
        0.0,
        Event::Command(Command::Start(Protocol::Setpoint {
            steps,
            privileged: true,
        })),
        &mut out,
    )
    .unwrap();
    run(&mut e, &mut w, 0, 1001);
    let r = e.snapshot().setpoint_report.expect("report after the run");
    assert_eq!(r.steps.len(), 4);
    for s in &r.steps {
        assert!(s.success, "{s:?}");
        assert!(s.response_time_secs.unwrap() < 2.0, "{s:?}");
        assert!(s.final_distance_m < 5e-4, "{s:?}");
    }
    assert!((r.success_rate - 1.0).abs() < 1e-12);
}

#[test]
fn keyboard_input_needs_the_operator_and_moves_one_step() {
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let mut w = world(ParticipantLevel::None, 1);
    let mut out = Vec::new();
    run(&mut e, &mut w, 0, 5);
    let t = 0.1;
    assert!(matches!(
        e.handle(
            t,
            Event::Command(Command::Key(softbci_core::engine::KeyInput::Positive)),
            &mut out
        ),
        Err(EngineError::Conflict(_))
    ));
    cmd(&mut e, t, Command::SetAttractor([0.0, 0.15]), &mut out);
    cmd(&mut e, t, Command::SetKeyboard(true), &mut out);
    let a = e.snapshot().attractor_m;
    cmd(
        &mut e,
        t,
        Command::Key(softbci_core::engine::KeyInput::Positive),
        &mut out,
    );
    let b = e.snapshot().attractor_m;
    // Right on the screen = −x in the base frame, 0.2 mm.
    assert!(
        (b[0] - (a[0] - 2e-4)).abs() < 1e-12 && b[1] == a[1],
        "{a:?} -> {b:?}"
    );
}

#[test]
fn the_signal_level_participant_trained_decoder_drives_the_attractor() {
    // 1. A simulated Graz calibration (imagery, 20 trials per class) and a jaw run (10 per class).
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let mut w = world(ParticipantLevel::Signal, 21);
    let mut recordings = Vec::new();
    let mut t = 0.0;
    for (graz, trials, seed) in [(GrazKind::Imagery, 20, 1u64), (GrazKind::Jaw, 10, 2)] {
        let config = GrazConfig {
            trials_per_class: trials,
            ..GrazConfig::default()
        };
        let (rec, t_end) =
            simulated_calibration(&mut e, &mut w, t, DT, graz, config, seed).unwrap();
        assert_eq!(rec.cues.len(), 2 * trials);
        recordings.push(rec);
        t = t_end;
    }
    let k = (t / DT).round() as usize + 1;
    // The paper's pipeline, as the experiment runner trains it: the signal-level participant's
    // synthetic EEG is the paper's band-power model.
    let config = DecoderConfig {
        pipeline: decode::PipelineChoice::Paper,
        ..DecoderConfig::paper()
    };
    let (model, report) = decode::train(&recordings, &config).unwrap();
    let imagery = report.imagery.as_ref().unwrap();
    let jaw = report.jaw.as_ref().unwrap();
    assert!(
        imagery.trialwise_cv.window_metrics.balanced_accuracy > 0.75,
        "imagery CV {:?}",
        imagery.trialwise_cv.window_metrics
    );
    assert!(
        jaw.trialwise_cv.window_metrics.balanced_accuracy > 0.85,
        "jaw CV {:?}",
        jaw.trialwise_cv.window_metrics
    );
    // 2. Free control with the trained decoder on the participant's live EEG.
    let mut out = Vec::new();
    let t = k as f64 * DT;
    cmd(&mut e, t, Command::LoadDecoder(Box::new(model)), &mut out);
    cmd(&mut e, t, Command::Start(Protocol::FreeControl), &mut out);
    let goal = [-0.015, 0.15];
    cmd(&mut e, t, Command::SetGoal(Some(goal)), &mut out);
    let d0 = dist(e.snapshot().attractor_m, goal);
    run(&mut e, &mut w, k, 60 * 50);
    let s = e.snapshot();
    assert!(s.decoding && s.counters.labels > 900, "{:?}", s.counters);
    let d1 = dist(s.attractor_m, goal);
    assert!(
        d1 < 0.5 * d0,
        "attractor went from {d0} to {d1} m from the goal"
    );
    assert!(
        s.latency.end_to_end.p99_secs <= DT + 1e-3,
        "{:?}",
        s.latency
    );
}

#[test]
fn label_participants_with_other_error_models_still_run() {
    // Sanity of the configuration path used by the paper-fit experiments.
    let cfg = WorldConfig {
        level: ParticipantLevel::Label,
        label: LabelParticipantConfig {
            imagery: ConfusionModel {
                accuracy: 0.6,
                error_correlation: 0.7,
            },
            ..LabelParticipantConfig::default()
        },
        ..WorldConfig::default()
    };
    let mut w = SimWorld::new(cfg).unwrap();
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let mut out = Vec::new();
    cmd(&mut e, 0.0, Command::Start(Protocol::FreeControl), &mut out);
    run(&mut e, &mut w, 0, 100);
    assert!(e.snapshot().counters.labels > 30);
}

#[test]
fn the_simulated_participant_follows_cues_independent_of_the_step_size() {
    // A loaded live loop steps the world at uneven, coarse intervals; the participant's response
    // to the cues must not depend on that (it follows the cue schedule sample by sample).
    let mut accuracies = Vec::new();
    for dt in [DT, 0.25] {
        let mut e = Engine::new(EngineConfig::default()).unwrap();
        let mut w = world(ParticipantLevel::Signal, 21);
        let config = GrazConfig {
            trials_per_class: 20,
            ..GrazConfig::default()
        };
        let (rec, _) =
            simulated_calibration(&mut e, &mut w, 0.0, dt, GrazKind::Imagery, config, 1).unwrap();
        let (_, report) = decode::train(&[rec], &DecoderConfig::paper()).unwrap();
        accuracies.push(
            report
                .imagery
                .unwrap()
                .trialwise_cv
                .window_metrics
                .balanced_accuracy,
        );
    }
    assert!(accuracies.iter().all(|a| *a > 0.75), "{accuracies:?}");
    assert!(
        (accuracies[0] - accuracies[1]).abs() < 0.05,
        "{accuracies:?}"
    );
}

/// A privileged run toward (20, 150) mm with the robot held at rest (measured q = 0 every tick,
/// as if stuck): the integral action's shift at each tick.
fn stuck_robot_offsets(engine: &mut Engine, ticks: usize, out: &mut Vec<Output>) -> Vec<[f64; 2]> {
    let step = SetpointStep {
        p_m: [0.02, 0.15],
        duration_secs: 60.0,
        phi_ss_rad: None,
    };
    cmd(
        engine,
        0.0,
        Command::Start(Protocol::Setpoint {
            steps: vec![step],
            privileged: true,
        }),
        out,
    );
    (1..=ticks)
        .map(|k| {
            let t = k as f64 * DT;
            let rest = Event::Configuration {
                q: [0.0; 3],
                q_dot: [0.0; 3],
            };
            engine.handle(t, rest, out).unwrap();
            engine.handle(t, Event::Tick, out).unwrap();
            engine.snapshot().integral_offset_m
        })
        .collect()
}

#[test]
fn integral_action_grows_at_its_gain_stops_at_its_bound_and_is_cleared_on_e_stop_and_in_contact() {
    let integral = IntegralConfig {
        gain_per_s: 2.0,
        max_offset_m: 0.005,
    };
    let mut e = Engine::new(EngineConfig {
        integral,
        ..EngineConfig::default()
    })
    .unwrap();
    let mut out = Vec::new();
    let offsets = stuck_robot_offsets(&mut e, 250, &mut out);
    // First tick: gain × period × (setpoint − end effector at rest), to rounding.
    let rest = e.snapshot().ee.unwrap();
    let want = [2.0 * DT * (0.02 - rest.x_m), 2.0 * DT * (0.15 - rest.y_m)];
    for i in 0..2 {
        assert!(
            (offsets[0][i] - want[i]).abs() < 1e-15,
            "{:?} vs {want:?}",
            offsets[0]
        );
    }
    // Monotone while the error persists, then held at the bound on both axes (anti-windup).
    assert!(
        offsets
            .windows(2)
            .all(|w| w[1][0] >= w[0][0] && w[1][1] >= w[0][1])
    );
    assert_eq!(offsets[249], [0.005, 0.005]);
    cmd(&mut e, 250.5 * DT, Command::EStop, &mut out);
    assert_eq!(e.snapshot().integral_offset_m, [0.0, 0.0]);

    // With contact estimation on, the same held-off robot reads as a press: the shift is
    // cleared once contact is estimated and stays zero while it lasts.
    let mut e = Engine::new(EngineConfig {
        integral,
        contact: ContactConfig {
            enabled: true,
            ..ContactConfig::default()
        },
        ..EngineConfig::default()
    })
    .unwrap();
    let offsets = stuck_robot_offsets(&mut e, 250, &mut out);
    let contact = e.snapshot().contact.unwrap();
    assert!(contact.in_contact, "{contact:?}");
    let first_zero = offsets.iter().position(|o| *o == [0.0, 0.0]).unwrap();
    assert!(first_zero > 0, "it integrated before contact was seen");
    assert!(offsets[first_zero..].iter().all(|o| *o == [0.0, 0.0]));
}

/// A stiffness change keeps the integral action's force `Kp·o`, not its shift `o`: a shift grown
/// along the paper's compliant axis (50 N/m) must not pull six times harder when the stiffness
/// there rises to 300 N/m (it yanked a pressed end effector off the ADL button's cap).
#[test]
fn a_stiffness_change_keeps_the_integral_force_and_its_bound() {
    let integral = IntegralConfig {
        gain_per_s: 2.0,
        max_offset_m: 0.040,
    };
    let mut e = Engine::new(EngineConfig {
        integral,
        ..EngineConfig::default()
    })
    .unwrap();
    let mut out = Vec::new();
    let adl = ImpedanceGains::paper_adl();
    cmd(&mut e, 0.0, Command::SetGains(adl), &mut out);
    // Grows (the protocol's start clears it) for 0.2 s, well inside the 40 mm bound.
    let o = stuck_robot_offsets(&mut e, 10, &mut out)[9];
    assert!(o.iter().all(|v| v.abs() > 1e-4 && v.abs() < 0.01), "{o:?}");
    let force = |k: &ImpedanceGains, o: [f64; 2]| k.kp() * softbci_core::model::Vec2::from(o);
    let f = force(&adl, o);
    let free = ImpedanceGains::paper_bci();
    cmd(&mut e, 10.5 * DT, Command::SetGains(free), &mut out);
    let o2 = e.snapshot().integral_offset_m;
    let f2 = force(&free, o2);
    assert!((f2 - f).norm() < 1e-12 * f.norm(), "{f:?} -> {f2:?}");
    assert_ne!(o2, o, "the shift itself moved");
    // Back to the anisotropic stiffness: the force is kept while the shift fits the bound, and
    // a component that would not fit is held at it (the force then shrinks, never grows).
    cmd(&mut e, 10.7 * DT, Command::SetGains(adl), &mut out);
    let o3 = e.snapshot().integral_offset_m;
    assert!(o3.iter().all(|v| v.abs() <= 0.040), "{o3:?}");
    let unbounded = adl.kp().try_inverse().unwrap() * f2;
    if unbounded.iter().all(|v| v.abs() <= 0.040) {
        assert!((force(&adl, o3) - f).norm() < 1e-12 * f.norm());
    } else {
        assert!(force(&adl, o3).norm() < f.norm());
    }
    // With integral action off, a stiffness change leaves the shift at zero.
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let _ = stuck_robot_offsets(&mut e, 10, &mut out);
    cmd(&mut e, 10.5 * DT, Command::SetGains(adl), &mut out);
    assert_eq!(e.snapshot().integral_offset_m, [0.0, 0.0]);
}
