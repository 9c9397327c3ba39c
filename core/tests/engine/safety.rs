//! Safety and refusals: rejected events change nothing, the e-stop, pose loss and label dropout
//! holds, and keyboard input only for the operator.

use softbci_core::bmi::{ImageryClass, LabelPair};
use softbci_core::engine::{
    Command, Engine, EngineConfig, EngineError, Event, MarkerKind, Mode, Output, PoseLossPolicy,
};
use softbci_core::model::Pose;
use softbci_core::offline::world::ParticipantLevel;

use super::{DT, cmd, dist, free_control, run, world};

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
