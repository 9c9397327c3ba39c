//! Latency from a window's end to the actuation and the stages it adds up from.

use softbci_core::bmi::{ImageryClass, LabelPair};
use softbci_core::engine::{Command, Engine, EngineConfig, Event, Output, Protocol};
use softbci_core::offline::world::ParticipantLevel;

use super::{DT, cmd, free_control, run};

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
