//! The experiment driver end to end on a virtual clock: determinism, the privileged baseline, the
//! ADL push button (contact through the Jacobian, the force balance, misalignment tolerance), the
//! workspace clamp and the dead band, and a signal-level run with a decoder trained on a simulated
//! calibration. Runs are kept short (seconds of wall time in the dev profile).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hash::{Hash, Hasher};

use softbci_core::bmi::ImageryClass;
use softbci_core::control::ImpedanceGains;
use softbci_core::engine::{EngineConfig, IntegralConfig, WORKSPACE_SWEEP_SAMPLES};
use softbci_core::experiment::adl::ButtonConfig;
use softbci_core::experiment::setpoint::paper_sequence;
use softbci_core::model::{HsaParams, Vec2};
use softbci_core::offline::runner::{
    AdlTask, CalibrationPlan, RunConfig, Task, misalignment_sweep, run,
};
use softbci_core::offline::world::{ParticipantLevel, WorldConfig};
use softbci_core::sim::effects::PlantEffects;
use softbci_core::sim::mismatch::ParamMismatch;
use softbci_core::sim::mocap::MocapConfig;
use softbci_core::sim::participant::{Intent, LabelParticipant, LabelParticipantConfig};
use softbci_core::sim::servo::{BacklashConfig, ServoConfig};
use softbci_core::sim::workspace::Workspace;

fn setpoint(steps: usize, secs: f64, privileged: bool) -> Task {
    Task::Setpoint {
        steps: paper_sequence(secs).into_iter().take(steps).collect(),
        privileged,
    }
}

fn digest(cfg: &RunConfig) -> u64 {
    let r = run(cfg, &mut |_| {}).unwrap();
    let json = serde_json::to_string(&r).unwrap();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    json.hash(&mut h);
    h.finish()
}

#[test]
fn the_same_seed_gives_a_bit_identical_result_and_other_seeds_differ() {
    let cfg = |seed| RunConfig::new(setpoint(2, 8.0, false), ParticipantLevel::Label, seed);
    assert_eq!(digest(&cfg(4)), digest(&cfg(4)));
    assert_ne!(digest(&cfg(4)), digest(&cfg(5)));
}

#[test]
fn the_privileged_baseline_reaches_every_setpoint_within_seconds() {
    let cfg = RunConfig::new(setpoint(3, 6.0, true), ParticipantLevel::Label, 0);
    assert_eq!(cfg.world.level, ParticipantLevel::None);
    let mut last_task_t = f64::NEG_INFINITY;
    let r = run(&cfg, &mut |p| last_task_t = p.task_t_secs).unwrap();
    let sp = r.setpoint.unwrap();
    assert_eq!(sp.steps.len(), 3);
    for s in &sp.steps {
        assert!(s.success, "{s:?}");
        assert!(s.response_time_secs.unwrap() < 2.0, "{s:?}");
        assert!(s.final_distance_m < 5e-4, "{s:?}");
    }
    assert!(
        (last_task_t - 18.0).abs() < 0.03,
        "progress ended at {last_task_t}"
    );
    // Trace: one sample every 5 ticks (0.1 s) and a marker per step.
    assert_eq!(r.trace.step_starts_secs.len(), 3);
    assert!((r.trace.samples.len() as f64 - 180.0).abs() <= 1.0);
    assert_eq!(r.axis_switches, 0);
}

#[test]
fn a_label_participant_presses_the_button_until_it_sprays() {
    let task = Task::Adl(AdlTask {
        duration_secs: 45.0,
        ..AdlTask::default()
    });
    let cfg = RunConfig::new(task, ParticipantLevel::Label, 2);
    let r = run(&cfg, &mut |_| {}).unwrap();
    let a = r.adl.unwrap();
    let b = ButtonConfig::default();
    // Start (0, 135) mm → goal ≈ (7.3, 158.7) mm at ≤ 3.6 mm/s with a switch: ≥ 8 s.
    let t_spray = a.time_to_first_spray_secs.expect("it sprayed");
    assert!((8.0..40.0).contains(&t_spray), "{a:?}");
    assert!(a.time_to_contact_secs.unwrap() < t_spray);
    assert!(a.spray_duration_secs > 1.0 && a.spray_duration_secs <= 45.0 - t_spray + 0.05);
    // The goal is 6 mm past the stop: Kp⊥ = 500 N/m can push at most ≈ 500 × 9 mm.
    assert!(
        a.peak_force_n > b.spray_force_n && a.peak_force_n < 5.0,
        "{a:?}"
    );
    assert!(a.max_depth_m > b.travel_m * 0.8 && a.max_depth_m < b.travel_m + 0.001);
    assert!(r.axis_switches >= 1);
    // The trace marks the spraying samples.
    assert!(
        r.trace
            .samples
            .iter()
            .any(|s| s.spraying && s.force_n >= b.spray_force_n)
    );
}

/// At rest against the button the contact force balances the impedance force `Kp (p_at − p)`
/// along the pressing direction (the controller compensates gravity and elasticity, and the
/// plant's contact force enters through `J_pᵀ`).
#[test]
fn at_rest_on_the_button_the_contact_force_balances_the_impedance_force() {
    let task = AdlTask::default();
    let sweep = misalignment_sweep(
        &EngineConfig::default(),
        &WorldConfig::default(),
        &task,
        &[0.0],
    )
    .unwrap();
    let p = sweep.points[0];
    assert!(p.spraying_at_end, "{p:?}");
    let b = task.button;
    // EE position from its depth and offset, attractor = goal.
    let n = b.normal();
    let k_n: f64 = (n.transpose() * task.gains.kp() * n)[(0, 0)];
    assert!((k_n - 500.0).abs() < 1e-6);
    // Depth d: spring 300 N/m × 3 mm + 5000 N/m beyond; force balance F = k_n (D − d), D = 9 mm.
    let depth = b.travel_m + (p.normal_n - b.spring_n_per_m * b.travel_m) / b.stop_n_per_m;
    let expected = k_n * (b.travel_m + task.press_depth_m - depth);
    assert!(
        (p.normal_n - expected).abs() < 0.05 * expected,
        "contact {} N vs impedance {} N",
        p.normal_n,
        expected
    );
}

#[test]
fn the_compliant_direction_tolerates_more_misalignment_than_isotropic_stiffness() {
    let offsets = [0.0, 6e-3, 12e-3, -12e-3];
    let task = |gains| AdlTask {
        gains,
        ..AdlTask::default()
    };
    let (e, w) = (EngineConfig::default(), WorldConfig::default());
    let paper = misalignment_sweep(&e, &w, &task(ImpedanceGains::paper_adl()), &offsets).unwrap();
    let iso = misalignment_sweep(&e, &w, &task(ImpedanceGains::paper_bci()), &offsets).unwrap();
    // 50 N/m across the cap: 12 mm pulls with 0.6 N < μ N ≈ 1.4 N, the end effector sticks.
    assert!(paper.points.iter().all(|p| p.spraying_at_end), "{paper:?}");
    assert!(paper.tolerated_positive_m >= 0.012 && paper.tolerated_negative_m >= 0.012);
    // 300 N/m: 12 mm pulls with 3.6 N > μ N ≈ 0.9 N, the end effector slides off the cap.
    let off12 = iso.points.iter().find(|p| p.offset_m == 12e-3).unwrap();
    assert!(!off12.spraying_at_end && off12.normal_n == 0.0, "{iso:?}");
    assert!(iso.tolerated_positive_m < paper.tolerated_positive_m);
}

#[test]
fn the_workspace_clamp_keeps_the_attractor_inside_and_off_it_follows_the_goal_out() {
    // A goal 16 mm past the nozzle stop: outside the workspace (the cap is still reached on the
    // way down; much deeper goals make an x-then-y approach come down beside the nozzle).
    let task = Task::Adl(AdlTask {
        press_depth_m: 0.016,
        duration_secs: 40.0,
        ..AdlTask::default()
    });
    let params = HsaParams::fpu_with_end_effector();
    let ws = Workspace::from_actuation_sweeps(&params, WORKSPACE_SWEEP_SAMPLES).unwrap();
    let goal = ButtonConfig::default().goal_m(0.016);
    assert!(!ws.contains(&Vec2::from(goal)));
    let outside = |clamp: bool| {
        let mut cfg = RunConfig::new(task.clone(), ParticipantLevel::Label, 1);
        cfg.engine.planner.clamp_to_workspace = clamp;
        let r = run(&cfg, &mut |_| {}).unwrap();
        let n = r
            .trace
            .samples
            .iter()
            .filter(|s| {
                let a = Vec2::from(s.attractor_m);
                !ws.contains(&a) && (ws.clamp(&a) - a).norm() > 1e-6
            })
            .count();
        (n, r.adl.unwrap())
    };
    let (n_clamped, clamped) = outside(true);
    let (n_free, free) = outside(false);
    assert_eq!(n_clamped, 0);
    assert!(n_free > 10, "{n_free}");
    // Both spray; without the clamp the attractor goes deeper and pushes harder.
    assert!(clamped.time_to_first_spray_secs.is_some() && free.time_to_first_spray_secs.is_some());
    assert!(
        free.peak_force_n > clamped.peak_force_n,
        "{free:?} vs {clamped:?}"
    );
}

#[test]
fn the_dead_band_drops_mostly_wrong_labels() {
    // Calibrated probabilities: wrong labels are less confident, so a dead band raises the
    // accuracy of the labels that still move the attractor.
    let mut p = LabelParticipant::new(LabelParticipantConfig::default(), 8);
    let (mut kept, mut kept_right, n) = (0usize, 0usize, 50_000);
    for _ in 0..n {
        let l = p.label_for(Intent::Imagery);
        let prob = l.imagery_probability.unwrap();
        if (prob - 0.5).abs() >= 0.1 {
            kept += 1;
            kept_right += usize::from(l.imagery == ImageryClass::Imagery);
        }
    }
    let acc = kept_right as f64 / kept as f64;
    let share = kept as f64 / n as f64;
    // Score z ~ N(μ, 1), μ = Φ⁻¹(0.75) = 0.6745; P = σ(2μz) outside [0.4, 0.6] ⇔ |z| ≥
    // ln(1.5)/(2μ) = 0.3006: kept right Φ(μ − 0.3006) = 0.6458, kept wrong Φ(−μ − 0.3006) = 0.1648.
    let (right, wrong) = (0.6458, 0.1648);
    assert!((share - (right + wrong)).abs() < 0.01, "kept {share}");
    assert!(
        (acc - right / (right + wrong)).abs() < 0.01,
        "accuracy of kept labels {acc}"
    );
    assert!(acc > 0.78);
}

#[test]
fn a_signal_level_run_trains_its_decoder_on_a_simulated_calibration() {
    let mut cfg = RunConfig::new(setpoint(1, 20.0, false), ParticipantLevel::Signal, 3);
    cfg.calibration = CalibrationPlan {
        imagery_trials_per_class: 10,
        jaw_trials_per_class: 6,
        ..CalibrationPlan::default()
    };
    let r = run(&cfg, &mut |_| {}).unwrap();
    let c = r.calibration.unwrap();
    assert!(c.imagery_cv_balanced_accuracy > 0.7, "{c:?}");
    assert!(c.jaw_cv_balanced_accuracy > 0.8, "{c:?}");
    // 20 s of decoded labels at 17.9 Hz drive the attractor.
    assert!(
        r.counters.labels > 300 && r.counters.moves > 150,
        "{:?}",
        r.counters
    );
    let sp = r.setpoint.unwrap();
    let first = r.trace.samples.first().unwrap();
    let last = r.trace.samples.last().unwrap();
    let goal = Vec2::from(sp.steps[0].setpoint_m);
    let d0 = (Vec2::from(first.attractor_m) - goal).norm();
    let d1 = (Vec2::from(last.attractor_m) - goal).norm();
    assert!(d1 < d0 - 0.005, "attractor from {d0} to {d1} m");
}

/// A plant that is not the controller's model, roughly as `config/plant-fitted.toml` has it: a
/// servo with dead time and a speed limit, backlash, softer rods that rest longer.
fn mismatched_plant() -> PlantEffects {
    PlantEffects {
        mismatch: Some(ParamMismatch {
            stiffness_scale: [0.81; 2],
            sigma_a_eq_offset: [0.009; 2],
            ..ParamMismatch::default()
        }),
        backlash: Some(BacklashConfig {
            play_rad: [0.17; 2],
        }),
        servo: Some(ServoConfig {
            dead_time_secs: 0.2,
            max_speed_rad_per_s: Some(8.0),
            ticks_per_rev: Some(4096),
            ..ServoConfig::default()
        }),
        creep: None,
        mocap: None,
        calibration: None,
    }
}

fn final_distances_mm(cfg: &RunConfig) -> Vec<f64> {
    let r = run(cfg, &mut |_| {}).unwrap();
    let sp = r.setpoint.unwrap();
    sp.steps.iter().map(|s| s.final_distance_m * 1e3).collect()
}

#[test]
fn on_a_mismatched_plant_the_privileged_baseline_stops_short_and_bounded_integral_action_closes_the_gap()
 {
    let mut cfg = RunConfig::new(setpoint(3, 60.0, true), ParticipantLevel::None, 0);
    cfg.world.effects = mismatched_plant();
    let plain = final_distances_mm(&cfg);
    // The real robot's pattern: short of the setpoints by millimetres, with no integral action.
    assert!(plain.iter().filter(|d| **d > 2.0).count() >= 2, "{plain:?}");
    cfg.engine.integral = IntegralConfig {
        gain_per_s: 1.0,
        max_offset_m: 0.040,
    };
    let integral = final_distances_mm(&cfg);
    assert!(
        integral.iter().all(|d| *d < 2.0),
        "{integral:?} (plain {plain:?})"
    );
    // A bound of 1 mm per axis removes at most ~1.4 mm of any error (Kp · o is the only change).
    cfg.engine.integral.max_offset_m = 0.001;
    let bounded = final_distances_mm(&cfg);
    for (b, p) in bounded.iter().zip(&plain) {
        assert!(*b > p - 2.0, "bounded {bounded:?} vs plain {plain:?}");
    }
}

#[test]
fn with_motion_capture_the_engine_steers_from_poses_as_it_does_from_the_exact_state() {
    let mut cfg = RunConfig::new(setpoint(3, 8.0, true), ParticipantLevel::None, 0);
    cfg.world.effects.mocap = Some(MocapConfig {
        rate_hz: 200.0,
        noise_sd_m: 5e-5,
        noise_sd_rad: 1e-3,
        latency_secs: 0.004,
        dropout_probability: 0.01,
        seed: 3,
    });
    let r = run(&cfg, &mut |_| {}).unwrap();
    for s in &r.setpoint.unwrap().steps {
        // 50 µm pose noise through the Engine's inverse kinematics and Savitzky–Golay velocity.
        assert!(s.success, "{s:?}");
        assert!(s.final_distance_m < 5e-4, "{s:?}");
    }
}
