//! Impedance presets in the Engine: a switch takes effect on the next control tick, moves the
//! stiffness at the rate limit through SPD matrices without jumping the actuation, and is
//! refused (nothing changed) while e-stopped, locked, or for an unknown name; the sustained jaw
//! clench switches presets and leaves the axis as it was; contact estimation on the simulated
//! push button measures the contact force and aims the stiff axis along it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use softbci_core::bmi::{Axis, ImageryClass, LabelPair};
use softbci_core::control::presets::{PresetBank, PresetError, StiffnessPreset};
use softbci_core::control::{ContactConfig, ImpedanceGains};
use softbci_core::engine::{
    Command, Engine, EngineConfig, EngineError, Event, MarkerKind, Output, Protocol,
};
use softbci_core::experiment::adl::{ButtonConfig, PAPER_PUSH_DIR_RAD, PushButton};
use softbci_core::model::{Mat2, Vec2};
use softbci_core::offline::world::{ParticipantLevel, SimWorld, WorldConfig};

const DT: f64 = 0.02;

fn min_eig(k: &Mat2) -> f64 {
    let tr = k[(0, 0)] + k[(1, 1)];
    let det = k[(0, 0)] * k[(1, 1)] - k[(0, 1)] * k[(1, 0)];
    0.5 * (tr - (tr * tr - 4.0 * det).max(0.0).sqrt())
}

fn cmd(e: &mut Engine, t: f64, c: Command, out: &mut Vec<Output>) -> Result<(), EngineError> {
    e.handle(t, Event::Command(c), out)
}

/// A scripted press on the default button with no participant: the attractor goes to the
/// task's goal (6 mm past the hard stop on the nozzle axis) at 3.6 mm/s and stays. Returns the
/// Engine, the world, the button and the tick index reached.
struct Press {
    e: Engine,
    w: SimWorld,
    button: PushButton,
    k: u64,
    target: Vec2,
    goal: Vec2,
}

impl Press {
    fn new(config: EngineConfig) -> Self {
        let mut config = config;
        config.planner.clamp_to_workspace = false;
        let mut e = Engine::new(config).unwrap();
        let w = SimWorld::new(WorldConfig {
            level: ParticipantLevel::None,
            ..WorldConfig::default()
        })
        .unwrap();
        let b = ButtonConfig::default();
        let mut out = Vec::new();
        cmd(&mut e, 0.0, Command::Start(Protocol::FreeControl), &mut out).unwrap();
        let target = Vec2::from(e.snapshot().attractor_m);
        Self {
            e,
            w,
            button: PushButton::new(b).unwrap(),
            k: 0,
            target,
            goal: Vec2::from(b.goal_m(0.006)),
        }
    }

    /// One control period; returns the actuation commanded on this tick.
    fn step(&mut self, out: &mut Vec<Output>) -> [f64; 2] {
        let d = self.goal - self.target;
        if d.norm() > 1e-12 {
            self.target += d * ((3.6e-3 * DT).min(d.norm()) / d.norm());
        }
        self.k += 1;
        let t = self.t();
        out.clear();
        cmd(
            &mut self.e,
            t,
            Command::SetAttractor([self.target[0], self.target[1]]),
            out,
        )
        .unwrap();
        self.w
            .step_with_force(&mut self.e, t, out, None, &self.button)
            .unwrap();
        let pose = self.w.plant().ee_pose();
        let v = self.w.plant().ee_velocity();
        self.button
            .after_step(&Vec2::new(pose.x_m, pose.y_m), &Vec2::new(v[0], v[1]));
        out.iter()
            .find_map(|o| match o {
                Output::Actuation { phi_rad, .. } => Some(*phi_rad),
                _ => None,
            })
            .expect("an actuation every tick")
    }

    fn t(&self) -> f64 {
        self.k as f64 * DT
    }

    /// Runs `secs`; returns the largest per-tick actuation change (max over both motors).
    fn run(&mut self, secs: f64) -> f64 {
        let mut out = Vec::new();
        let mut prev = self.e.snapshot().phi_cmd_rad;
        let mut worst: f64 = 0.0;
        for _ in 0..(secs / DT).round() as usize {
            let phi = self.step(&mut out);
            worst = worst.max((phi[0] - prev[0]).abs().max((phi[1] - prev[1]).abs()));
            prev = phi;
        }
        worst
    }

    fn normal_force(&self) -> f64 {
        let pose = self.w.plant().ee_pose();
        let v = self.w.plant().ee_velocity();
        self.button
            .contact(&Vec2::new(pose.x_m, pose.y_m), &Vec2::new(v[0], v[1]))
            .normal_n
    }
}

#[test]
fn a_switch_moves_the_stiffness_from_the_next_tick_at_the_rate_limit_through_spd_matrices() {
    let mut p = Press::new(EngineConfig::default());
    p.run(8.0);
    assert_eq!(
        p.e.active_preset(),
        Some("free"),
        "the default gains are `free`"
    );
    let before = p.e.snapshot().gains;
    let mut out = Vec::new();
    let t = p.t() + 0.005;
    cmd(&mut p.e, t, Command::SelectPreset("press".into()), &mut out).unwrap();
    assert!(out.iter().any(|o| matches!(o,
        Output::Marker(m) if m.kind == MarkerKind::PresetChanged { name: "press".into(), by_jaw: false })));
    // Nothing changes before the tick…
    assert_eq!(p.e.snapshot().gains, before);
    assert_eq!(p.e.snapshot().presets.active.as_deref(), Some("press"));
    let rate = EngineConfig::default().stiffness_rate_n_per_m_per_s;
    let target = ImpedanceGains::paper_adl();
    let mut prev = before;
    let mut ticks = 0;
    loop {
        p.step(&mut out);
        ticks += 1;
        let g = p.e.snapshot().gains;
        let dk = (g.kp() - prev.kp()).norm();
        // …the first tick already moves it, and no tick moves it more than rate·dt.
        assert!(dk > 0.0 || g == target, "tick {ticks} did not move");
        assert!(dk <= rate * DT + 1e-9, "tick {ticks}: ΔK = {dk} N/m");
        // λ_min of (1 − s)·300·I + s·Kp_adl is at least 50 N/m.
        assert!(min_eig(g.kp()) >= 50.0 - 1e-9, "tick {ticks}");
        prev = g;
        if (g.kp() - target.kp()).norm() < 1e-9 {
            break;
        }
        assert!(ticks < 100, "never arrived");
    }
    // ‖300·I − Kp_adl‖_F = 320.2 N/m at 20 N/m per tick.
    assert_eq!(ticks, 17);
    assert!(p.e.snapshot().presets.transition.is_none());
}

#[test]
fn a_rate_limited_switch_while_pressing_does_not_jump_the_actuation_and_an_instant_one_does() {
    // Pressing the nozzle with `free` (300·I), then switching to `press`.
    // Two identical (deterministic) simulations up to the switch.
    let mut limited = Press::new(EngineConfig::default());
    let mut instant = Press::new(EngineConfig::default());
    limited.run(8.0);
    instant.run(8.0);
    let settle_jitter = limited.run(2.0);
    instant.run(2.0);
    assert_eq!(
        limited.e.snapshot().phi_cmd_rad,
        instant.e.snapshot().phi_cmd_rad
    );
    assert!(limited.normal_force() > 0.8, "pressing before the switch");
    let mut out = Vec::new();
    let t = limited.t() + 0.005;
    cmd(
        &mut limited.e,
        t,
        Command::SelectPreset("press".into()),
        &mut out,
    )
    .unwrap();
    cmd(
        &mut instant.e,
        t,
        Command::SetGains(ImpedanceGains::paper_adl()),
        &mut out,
    )
    .unwrap();
    let jump_limited = limited.run(1.0);
    let jump_instant = instant.run(1.0);
    println!(
        "largest per-tick Δφ: settled {settle_jitter:.2e} rad, rate-limited switch \
         {jump_limited:.2e} rad, instant switch {jump_instant:.2e} rad"
    );
    assert!(
        jump_limited < 0.25 * jump_instant,
        "rate-limited {jump_limited} vs instant {jump_instant} rad per tick"
    );
    // Both end at the same stiffness and keep spraying.
    assert_eq!(limited.e.snapshot().gains, instant.e.snapshot().gains);
    assert!(limited.normal_force() > 0.8);
}

#[test]
fn refused_switches_change_nothing() {
    let mut p = Press::new(EngineConfig::default());
    p.run(1.0);
    let mut out = Vec::new();
    let before = p.e.snapshot();
    let t = p.t() + 0.005;

    // Unknown name.
    let err = cmd(&mut p.e, t, Command::SelectPreset("stiff".into()), &mut out).unwrap_err();
    assert!(err.to_string().contains("no preset named `stiff`"), "{err}");
    assert!(out.is_empty());

    // Locked.
    cmd(&mut p.e, t, Command::SetPresetLock(true), &mut out).unwrap();
    out.clear();
    let err = cmd(&mut p.e, t, Command::SelectPreset("press".into()), &mut out).unwrap_err();
    assert!(err.to_string().contains("locked"), "{err}");
    assert!(cmd(&mut p.e, t, Command::CyclePreset, &mut out).is_err());
    assert!(out.is_empty());
    cmd(&mut p.e, t, Command::SetPresetLock(false), &mut out).unwrap();

    // E-stopped.
    cmd(&mut p.e, t, Command::EStop, &mut out).unwrap();
    out.clear();
    let err = cmd(&mut p.e, t, Command::SelectPreset("press".into()), &mut out).unwrap_err();
    assert!(matches!(err, EngineError::Conflict(_)));
    assert!(err.to_string().contains("resume"), "{err}");
    assert!(out.is_empty());
    let after = p.e.snapshot();
    assert_eq!(after.gains, before.gains);
    assert_eq!(after.presets.active, before.presets.active);
    assert_eq!(after.presets.transition, None);
}

#[test]
fn presets_out_of_range_or_not_spd_are_refused_when_the_bank_is_built() {
    let cycle = ["free".to_string()];
    let bank = |p: StiffnessPreset| {
        PresetBank::new(
            vec![StiffnessPreset::isotropic("free", 300.0, 1.5), p],
            &cycle,
        )
    };
    // A rotated diag(500, 0) is singular: not SPD, and below the range anyway.
    assert!(matches!(
        bank(StiffnessPreset::oriented("flat", 500.0, 0.0, 1.31, 1.5)),
        Err(PresetError::OutOfRange {
            field: "k_par_n_per_m",
            ..
        })
    ));
    assert!(matches!(
        bank(StiffnessPreset::isotropic("hard", 1e5, 1.5)),
        Err(PresetError::OutOfRange {
            field: "k_perp_n_per_m",
            ..
        })
    ));
    assert!(matches!(
        bank(StiffnessPreset::isotropic("free", 200.0, 1.5)),
        Err(PresetError::Duplicate(_))
    ));
    assert!(bank(StiffnessPreset::isotropic("soft", 100.0, 1.5)).is_ok());
}

fn labels(clench: bool) -> LabelPair {
    LabelPair {
        imagery: ImageryClass::Rest,
        imagery_probability: Some(0.9),
        clench,
        jaw_probability: Some(0.9),
    }
}

#[test]
fn a_sustained_clench_cycles_the_presets_and_leaves_the_axis_an_axis_clench_does_not() {
    let mut p = Press::new(EngineConfig::default());
    p.run(0.5);
    let mut out = Vec::new();
    let mut t = p.t();
    fn feed(e: &mut Engine, t: &mut f64, n: usize, clench: bool, out: &mut Vec<Output>) {
        for _ in 0..n {
            *t += 0.056;
            let t = *t;
            e.handle(
                t,
                Event::Labels {
                    pair: labels(clench),
                    t_window_end_secs: Some(t),
                },
                out,
            )
            .unwrap();
        }
    }
    let preset_markers = |out: &[Output]| {
        out.iter()
            .filter_map(|o| match o {
                Output::Marker(m) => match &m.kind {
                    MarkerKind::PresetChanged { name, by_jaw } => Some((name.to_string(), *by_jaw)),
                    _ => None,
                },
                _ => None,
            })
            .collect::<Vec<_>>()
    };
    // An axis-switch clench (released ~1 s after the switch): axis y, presets untouched.
    feed(&mut p.e, &mut t, 100, false, &mut out);
    feed(&mut p.e, &mut t, 59, true, &mut out);
    feed(&mut p.e, &mut t, 100, false, &mut out);
    assert_eq!(p.e.snapshot().axis, Axis::Y);
    assert!(preset_markers(&out).is_empty());
    assert_eq!(p.e.active_preset(), Some("free"));
    // A sustained clench: the next preset of the cycle, and the axis back to y.
    out.clear();
    feed(&mut p.e, &mut t, 100, true, &mut out);
    assert_eq!(preset_markers(&out), vec![("press".to_string(), true)]);
    assert_eq!(p.e.snapshot().axis, Axis::Y);
    assert_eq!(p.e.active_preset(), Some("press"));
    // Locked: a sustained clench changes nothing.
    feed(&mut p.e, &mut t, 100, false, &mut out);
    cmd(&mut p.e, t, Command::SetPresetLock(true), &mut out).unwrap();
    out.clear();
    feed(&mut p.e, &mut t, 100, true, &mut out);
    assert!(preset_markers(&out).is_empty());
    assert_eq!(p.e.active_preset(), Some("press"));
}

/// Difference of two axis directions (lines: θ and θ + π are the same), rad, in [0, π/2].
fn line_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d)
}

#[test]
fn contact_estimation_measures_the_contact_force_and_turns_the_stiff_axis_along_it() {
    let contact = ContactConfig {
        enabled: true,
        orient_stiffness: true,
        ..ContactConfig::default()
    };
    let stiff_axis = |e: &Engine| {
        let k = *e.snapshot().gains.kp();
        0.5 * (2.0 * k[(0, 1)]).atan2(k[(0, 0)] - k[(1, 1)])
    };
    for theta_offset_rad in [0.0, -0.4] {
        let mut config = EngineConfig::default();
        let mut presets = StiffnessPreset::defaults();
        presets[1].theta_perp_rad = PAPER_PUSH_DIR_RAD + theta_offset_rad;
        config.presets = PresetBank::new(presets, &["free".into(), "press".into()]).unwrap();
        config.contact = contact;
        let mut p = Press::new(config);
        let mut out = Vec::new();
        cmd(
            &mut p.e,
            0.001,
            Command::SelectPreset("press".into()),
            &mut out,
        )
        .unwrap();
        p.run(2.0);
        let c = p.e.snapshot().contact.unwrap();
        assert!(
            !c.in_contact,
            "free motion at 3.6 mm/s is not contact: {c:?}"
        );
        p.run(10.0);
        let c = p.e.snapshot().contact.unwrap();
        assert!(c.in_contact);
        assert!(p.normal_force() > 0.8, "spraying");
        // What the button pushes back with (normal force and friction), from the contact model.
        let pose = p.w.plant().ee_pose();
        let v = p.w.plant().ee_velocity();
        let f_button = -p
            .button
            .force_n(&Vec2::new(pose.x_m, pose.y_m), &Vec2::new(v[0], v[1]));
        let f_est = Vec2::from(c.force_n);
        let normal = c.normal_rad.unwrap();
        let axis = stiff_axis(&p.e);
        println!(
            "θ⊥ offset {theta_offset_rad} rad: estimated force {:.3} N at {normal:.3} rad, button \
             {:.3} N at {:.3} rad; stiff axis {axis:.3} rad (nozzle normal {PAPER_PUSH_DIR_RAD} rad)",
            f_est.norm(),
            f_button.norm(),
            f_button[1].atan2(f_button[0]),
        );
        // The estimate is the contact force the model cannot otherwise explain: within 5 % and
        // 0.03 rad of what the button exerts.
        assert!((f_est - f_button).norm() < 0.05 * f_button.norm());
        assert!((normal - f_button[1].atan2(f_button[0])).abs() < 0.03);
        // Sticking friction (μ = 0.5) keeps it inside the friction cone around the normal.
        assert!(
            (normal - PAPER_PUSH_DIR_RAD).abs() < 0.5f64.atan(),
            "normal {normal}"
        );
        // The stiff axis turned along the estimate (within the 3° re-aim dead band).
        assert!(
            line_diff(axis, normal) < 0.06,
            "stiff axis {axis} vs {normal}"
        );
    }
}

#[test]
fn in_the_adl_task_a_label_participant_clenches_for_press_at_the_nozzle_and_back_to_free() {
    use softbci_core::experiment::adl::PresetPolicy;
    use softbci_core::offline::runner::{AdlTask, RunConfig, Task, run};
    let task = |presets| {
        Task::Adl(AdlTask {
            duration_secs: 60.0,
            presets,
            ..AdlTask::default()
        })
    };
    let participant = run(
        &RunConfig::new(
            task(Some(Box::new(PresetPolicy::default()))),
            ParticipantLevel::Label,
            2,
        ),
        &mut |_| {},
    )
    .unwrap();
    let paper = run(
        &RunConfig::new(task(None), ParticipantLevel::Label, 2),
        &mut |_| {},
    )
    .unwrap();
    let (a, b) = (participant.adl.unwrap(), paper.adl.unwrap());
    let changes = &participant.trace.preset_changes;
    println!("participant: {a:?}\n  presets {changes:?}\npaper: {b:?}");
    // Press once it sprays (a sustained clench through the label stream: 75 of 100 labels at
    // 85 % jaw accuracy, 5.6 s or less after asking), then free again after 10 s more spraying.
    let first_spray = a.time_to_first_spray_secs.expect("sprayed");
    assert_eq!(changes.len(), 2, "{changes:?}");
    assert_eq!((changes[0].1.as_str(), changes[0].2), ("press", true));
    assert!(changes[0].0 > first_spray && changes[0].0 < first_spray + 5.6 + 0.1);
    assert_eq!((changes[1].1.as_str(), changes[1].2), ("free", true));
    assert!(changes[1].0 >= changes[0].0 + 10.0);
    // It kept spraying through both switches.
    assert_eq!(a.sprays, 1);
    assert_eq!(a.slips, 0);
}
