//! The integral action: its gain, bound and clearing, and a stiffness change that keeps its force.

use softbci_core::control::{ContactConfig, ImpedanceGains};
use softbci_core::engine::{
    Command, Engine, EngineConfig, Event, IntegralConfig, Output, Protocol,
};
use softbci_core::experiment::setpoint::SetpointStep;

use super::{DT, cmd};

/// A default Engine but for integral action at 2 /s up to `max_offset_m` and `contact`.
fn integrating(max_offset_m: f64, contact: ContactConfig) -> Engine {
    let integral = IntegralConfig {
        gain_per_s: 2.0,
        max_offset_m,
    };
    Engine::new(EngineConfig {
        integral,
        contact,
        ..EngineConfig::default()
    })
    .unwrap()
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
    let mut e = integrating(0.005, ContactConfig::default());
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
    let contact = ContactConfig {
        enabled: true,
        ..ContactConfig::default()
    };
    let mut e = integrating(0.005, contact);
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
    let mut e = integrating(0.040, ContactConfig::default());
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
