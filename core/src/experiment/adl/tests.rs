use super::*;

fn button() -> PushButton {
    PushButton::new(ButtonConfig::default()).unwrap()
}

fn at(depth: f64, offset: f64) -> Vec2 {
    let c = ButtonConfig::default();
    Vec2::from(c.centre_m) + c.normal() * depth + c.tangent() * offset
}

#[test]
fn the_frame_is_orthonormal_and_at_the_paper_angle() {
    let c = ButtonConfig::default();
    let (n, t) = (c.normal(), c.tangent());
    assert!((n.norm() - 1.0).abs() < 1e-15 && (t.norm() - 1.0).abs() < 1e-15);
    assert!(n.dot(&t).abs() < 1e-15);
    assert!((n[1].atan2(n[0]) - 1.31).abs() < 1e-12);
    let (d, s) = c.local(&at(0.002, -0.001));
    assert!((d - 0.002).abs() < 1e-12 && (s + 0.001).abs() < 1e-12);
}

#[test]
fn the_spring_then_the_stop_push_back_along_the_normal() {
    let b = button();
    let c = *b.config();
    let v0 = Vec2::zeros();
    assert_eq!(b.force_n(&at(-0.001, 0.0), &v0), Vec2::zeros());
    // 2 mm into the 3 mm travel: 300 N/m × 2 mm = 0.6 N, along −n.
    let f = b.force_n(&at(0.002, 0.0), &v0);
    assert!((f + c.normal() * 0.6).norm() < 1e-9, "{f}");
    // 1 mm past the stop: 0.9 N + 5 N.
    let k = b.contact(&at(0.004, 0.0), &v0);
    assert!((k.normal_n - 5.9).abs() < 1e-9, "{k:?}");
    // Pressing in adds damping; pulling out never makes the button pull.
    let pressing = b.contact(&at(0.002, 0.0), &(c.normal() * 0.01));
    assert!((pressing.normal_n - 0.65).abs() < 1e-9);
    let leaving = b.contact(&at(0.0001, 0.0), &(c.normal() * -1.0));
    assert_eq!(leaving.normal_n, 0.0);
}

#[test]
fn the_cap_edge_fades_contact_smoothly() {
    let b = button();
    let c = *b.config();
    let v0 = Vec2::zeros();
    let f = |s: f64| b.contact(&at(0.002, s), &v0).normal_n;
    assert!((f(c.cap_half_width_m) - 0.6).abs() < 1e-12);
    assert_eq!(f(c.cap_half_width_m + c.edge_m), 0.0);
    let mid = f(c.cap_half_width_m + 0.5 * c.edge_m);
    assert!((mid - 0.3).abs() < 1e-9, "{mid}");
    // Monotone over the edge.
    let mut prev = f64::INFINITY;
    for i in 0..=20 {
        let v = f(c.cap_half_width_m + c.edge_m * i as f64 / 20.0);
        assert!(v <= prev + 1e-15);
        prev = v;
    }
}

#[test]
fn friction_sticks_below_the_coulomb_limit_and_slips_above_it() {
    let mut b = button();
    let v0 = Vec2::zeros();
    // First touch: the anchor is set where the end effector is.
    b.after_step(&at(0.002, 0.0), &v0);
    // 0.1 mm sideways: stick force 2000 × 1e-4 = 0.2 N ≤ μ N = 0.3 N, pulling back.
    let k = b.contact(&at(0.002, 1e-4), &v0);
    assert!(k.sticking && (k.friction_n + 0.2).abs() < 1e-9, "{k:?}");
    // 1 mm sideways: slips at the limit.
    let k = b.contact(&at(0.002, 1e-3), &v0);
    assert!(!k.sticking && (k.friction_n + 0.3).abs() < 1e-9, "{k:?}");
    // After the step the anchor follows to the limit stretch.
    b.after_step(&at(0.002, 1e-3), &v0);
    let k = b.contact(&at(0.002, 1e-3), &v0);
    assert!(k.sticking && (k.friction_n + 0.3).abs() < 1e-9, "{k:?}");
    // Leaving the cap releases the anchor.
    b.after_step(&at(-0.001, 0.0), &v0);
    assert!(b.anchor_m.is_none());
}

#[test]
fn sliding_off_the_cap_leaves_the_end_effector_beside_the_nozzle() {
    let mut b = button();
    let c = *b.config();
    let v0 = Vec2::zeros();
    b.after_step(&at(0.002, 0.0), &v0);
    // Off the cap at 2 mm depth: no top force any more, and the side wall now blocks the
    // way back (0.1 mm into the column: 5000 N/m × 0.1 mm outward).
    let off = c.cap_half_width_m + c.edge_m + 1e-4;
    b.after_step(&at(0.002, off), &v0);
    assert!(b.beside());
    let k = b.contact(&at(0.002, off), &v0);
    assert_eq!((k.normal_n, k.wall_n), (0.0, 0.0));
    let k = b.contact(&at(0.002, off - 2e-4), &v0);
    assert!((k.wall_n - 0.5).abs() < 1e-9 && k.normal_n == 0.0, "{k:?}");
    let f = b.force_n(&at(0.002, off - 2e-4), &v0);
    assert!((f - c.tangent() * 0.5).norm() < 1e-9);
    // Rising above the top clears it; the cap pushes again when pressed.
    b.after_step(&at(-0.001, 0.0), &v0);
    assert!(!b.beside());
    assert!(b.contact(&at(0.001, 0.0), &v0).touching());
}

#[test]
fn the_monitor_times_sprays_and_contact() {
    let c = ButtonConfig::default();
    let b = button();
    let mut m = AdlMonitor::new(c, 10.0);
    let v0 = Vec2::zeros();
    let att = at(0.01, 0.002);
    // 0..1 s free, 1..3 s pressing lightly (0.6 N, no spray), 3..5 s spraying (1.2 N), then off.
    for k in 0..=600 {
        let t = k as f64 * 0.01;
        let depth = match t {
            t if t < 1.0 => -0.001,
            t if t < 3.0 => 0.002,
            t if t < 5.0 => 0.003 + 0.3 / 5000.0,
            _ => -0.001,
        };
        m.record(10.0 + t, &b.contact(&at(depth, 0.001), &v0), &att);
    }
    let r = m.report();
    assert!(
        (r.time_to_first_spray_secs.unwrap() - 3.0).abs() < 0.011,
        "{r:?}"
    );
    assert!(
        (r.time_to_contact_secs.unwrap() - 1.0).abs() < 0.011,
        "{r:?}"
    );
    assert!((r.spray_duration_secs - 2.0).abs() < 0.011, "{r:?}");
    assert!((r.contact_duration_secs - 4.0).abs() < 0.011, "{r:?}");
    assert_eq!(r.sprays, 1);
    assert!((r.peak_force_n - 1.2).abs() < 1e-9);
    assert!((r.max_ee_offset_spraying_m - 0.001).abs() < 1e-12);
    assert!((r.max_attractor_offset_spraying_m - 0.002).abs() < 1e-12);
    assert!((r.duration_secs - 6.0).abs() < 1e-9);
}

#[test]
fn the_default_goal_lies_on_the_nozzle_axis_past_the_hard_stop() {
    let c = ButtonConfig::default();
    let (depth, offset) = c.local(&Vec2::from(default_goal_m()));
    assert!(
        (depth - (c.travel_m + DEFAULT_PRESS_DEPTH_M)).abs() < 1e-12,
        "{depth}"
    );
    assert!(offset.abs() < 1e-12, "{offset}");
}

#[test]
fn invalid_settings_are_named() {
    let bad = ButtonConfig {
        travel_m: 0.0,
        ..ButtonConfig::default()
    };
    let err = PushButton::new(bad).unwrap_err();
    assert!(err.to_string().contains("travel_m"), "{err}");
    let bad = ButtonConfig {
        centre_m: [f64::NAN, 0.15],
        ..ButtonConfig::default()
    };
    assert!(PushButton::new(bad).is_err());
}
