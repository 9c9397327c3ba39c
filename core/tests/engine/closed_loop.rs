//! Closed-loop behaviour: free control reaches the goal, runs are deterministic per seed, the
//! calibration and setpoint protocols run, and the trained decoder drives the attractor.

use std::hash::{Hash, Hasher};

use softbci_core::decode::Classifier;
use softbci_core::decode::{self, DecoderConfig};
use softbci_core::engine::{
    Command, Engine, EngineConfig, Event, MarkerKind, Mode, Output, Protocol,
};
use softbci_core::experiment::graz::{CueClass, GrazConfig, GrazEvent};
use softbci_core::experiment::setpoint::{SetpointStep, paper_sequence};
use softbci_core::offline::world::{
    ParticipantLevel, SimWorld, WorldConfig, simulated_calibration,
};
use softbci_core::sim::participant::{ConfusionModel, LabelParticipantConfig};

use super::{DT, cmd, dist, ee, free_control, run, world};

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
            graz: Classifier::Imagery,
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
fn the_signal_level_participant_trained_decoder_drives_the_attractor() {
    // 1. A simulated Graz calibration (imagery, 20 trials per class) and a jaw run (10 per class).
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let mut w = world(ParticipantLevel::Signal, 21);
    let mut recordings = Vec::new();
    let mut t = 0.0;
    for (graz, trials, seed) in [(Classifier::Imagery, 20, 1u64), (Classifier::Jaw, 10, 2)] {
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
            simulated_calibration(&mut e, &mut w, 0.0, dt, Classifier::Imagery, config, 1).unwrap();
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
