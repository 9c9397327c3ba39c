//! Invariants of the robot model, controller and simulator that hold whatever the reference
//! says: derivatives against finite differences, mass-matrix and Coriolis structure, energy
//! balance, FK∘IK, actuation at zero twist, integrator orders, typed errors for bad input, and
//! the paper's setpoint sequence.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use softbci_core::control::{
    ControlError, ControlInput, ControllerConfig, ImpedanceController, ImpedanceGains, LmStop, lm,
};
use softbci_core::model::{
    HsaModel, HsaParams, Mat2, Mat3, ModelError, ModelNumerics, Pose, Vec2, Vec3,
};
use softbci_core::rng::Rng;
use softbci_core::sim::SimError;
use softbci_core::sim::plant::{EndEffectorForce, Integrator, Plant, PlantConfig, PlantState};

fn exact() -> HsaModel {
    HsaModel::new(HsaParams::default(), ModelNumerics::EXACT).unwrap()
}

/// Configurations over (beyond) the reachable range, including κ ≈ 0, seeded.
fn configurations(n: usize) -> Vec<Vec3> {
    let mut rng = Rng::seed_from_u64(7);
    let mut qs = vec![
        Vec3::zeros(),
        Vec3::new(1e-12, 0.0, 0.0),
        Vec3::new(-1e-7, 0.01, 0.1),
        Vec3::new(12.0, -0.08, 0.3),
    ];
    qs.extend((0..n).map(|_| {
        Vec3::new(
            rng.uniform_in(-15.0, 15.0),
            rng.uniform_in(-0.05, 0.05),
            rng.uniform_in(0.0, 0.6),
        )
    }));
    qs
}

fn velocity(rng: &mut Rng) -> Vec3 {
    Vec3::new(
        rng.uniform_in(-20.0, 20.0),
        rng.uniform_in(-0.2, 0.2),
        rng.uniform_in(-1.0, 1.0),
    )
}

/// `configurations(n)`, each with a velocity drawn from a generator seeded `seed`.
fn states(n: usize, seed: u64) -> Vec<(Vec3, Vec3)> {
    let mut rng = Rng::seed_from_u64(seed);
    configurations(n)
        .into_iter()
        .map(|q| (q, velocity(&mut rng)))
        .collect()
}

#[test]
fn jacobian_and_its_derivative_match_finite_differences() {
    let m = exact();
    for (q, qd) in states(40, 1) {
        let k = m.ee_kinematics(&q, &qd);
        let h = 1e-6;
        for c in 0..3 {
            let mut dq = Vec3::zeros();
            dq[c] = h;
            let fd = (m.fk_ee(&(q + dq)).to_vector() - m.fk_ee(&(q - dq)).to_vector()) / (2.0 * h);
            // Central differences: error O(h²·|p'''|) ≈ 1e-12 plus rounding 1e-16/h ≈ 1e-10.
            assert!(
                (fd - k.j.column(c)).abs().max() < 1e-9,
                "J column {c} at {q:?}"
            );
        }
        let h = 1e-7;
        let fd = (m.jacobian(&(q + qd * h)) - m.jacobian(&(q - qd * h))) / (2.0 * h);
        let scale = k.jdot.abs().max().max(1e-3);
        assert!((fd - k.jdot).abs().max() < 1e-6 * scale, "J̇ at {q:?}");
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    for numerics in [ModelNumerics::EXACT, ModelNumerics::REFERENCE_PLANT] {
        let m = HsaModel::new(HsaParams::default(), numerics).unwrap();
        for q in configurations(60) {
            let mm = m.mass_matrix(&q);
            assert!(
                (mm - mm.transpose()).abs().max() <= 1e-15 * mm.abs().max(),
                "symmetry at {q:?}"
            );
            let eig = mm.symmetric_eigenvalues();
            assert!(eig.min() > 0.0, "eigenvalues {eig:?} at {q:?}");
            assert!(mm.cholesky().is_some());
        }
    }
}

#[test]
fn coriolis_makes_mdot_minus_2c_skew_symmetric() {
    let m = exact();
    for (q, qd) in states(40, 2) {
        let h = 1e-6;
        let mm = m.mass_matrix(&q);
        let mdot = (m.mass_matrix(&(q + qd * h)) - m.mass_matrix(&(q - qd * h))) / (2.0 * h);
        let n = mdot - m.coriolis(&q, &qd) * 2.0;
        let asym = (n + n.transpose()).abs().max();
        // Central differences: truncation ~1e-10 relative, rounding ~u·|M|/h.
        let tol = 1e-7 * mdot.abs().max() + 100.0 * f64::EPSILON * mm.abs().max() / h;
        assert!(
            asym < tol,
            "Ṁ − 2C not skew at {q:?}: {asym:e} (tol {tol:e})"
        );
        // And C is the Christoffel form: C q̇ = Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂q.
        let mut grad = Vec3::zeros();
        for c in 0..3 {
            let mut dq = Vec3::zeros();
            dq[c] = 1e-7;
            let ke = |q: &Vec3| qd.dot(&(m.mass_matrix(q) * qd));
            grad[c] = (ke(&(q + dq)) - ke(&(q - dq))) / 2e-7;
        }
        let lhs = m.coriolis(&q, &qd) * qd;
        let rhs = mdot * qd - grad * 0.5;
        assert!(
            (lhs - rhs).abs().max() < 1e-6 * rhs.abs().max().max(1e-9),
            "Christoffel at {q:?}"
        );
    }
}

fn energy(m: &HsaModel, s: &PlantState) -> f64 {
    0.5 * s.q_dot.dot(&(m.mass_matrix(&s.q) * s.q_dot))
        + m.gravity_potential(&s.q)
        + m.elastic_potential(&s.q)
}

#[test]
fn unactuated_undamped_plant_conserves_energy() {
    let config = PlantConfig {
        numerics: ModelNumerics::EXACT,
        damping_multiplier: 0.0,
        integrator: Integrator::Dopri5,
        internal_dt_secs: 2e-5,
    };
    let mut plant = Plant::new(HsaParams::default(), config).unwrap();
    plant
        .set_state(PlantState {
            q: Vec3::new(2.0, 0.01, 0.05),
            q_dot: Vec3::new(-5.0, 0.1, 0.2),
        })
        .unwrap();
    let m = plant.model().clone();
    let e0 = energy(&m, plant.state());
    let scale = 0.5
        * plant
            .state()
            .q_dot
            .dot(&(m.mass_matrix(&plant.state().q) * plant.state().q_dot))
        + m.elastic_potential(&plant.state().q);
    for _ in 0..10 {
        plant.step(&Vec2::zeros(), 0.02).unwrap();
        let drift = (energy(&m, plant.state()) - e0).abs();
        // Dopri5 at 2e-5 s: local error ~(hω)⁶; the drift over 0.2 s stays below 1e-8 of the
        // exchanged energy.
        assert!(drift < 1e-8 * scale, "energy drift {drift:e} of {scale:e}");
    }
    // With the nominal damping the energy can only decrease.
    let mut damped = Plant::new(
        HsaParams::default(),
        PlantConfig {
            damping_multiplier: 1.0,
            ..config
        },
    )
    .unwrap();
    damped
        .set_state(PlantState {
            q: Vec3::new(2.0, 0.01, 0.05),
            q_dot: Vec3::new(-5.0, 0.1, 0.2),
        })
        .unwrap();
    let mut last = energy(&m, damped.state());
    for _ in 0..10 {
        damped.step(&Vec2::zeros(), 0.02).unwrap();
        let e = energy(&m, damped.state());
        assert!(e < last, "damped energy rose from {last} to {e}");
        last = e;
    }
}

#[test]
fn fk_and_ik_are_inverse() {
    let m = exact();
    for q in configurations(60) {
        let back = m.ik_ee(&m.fk_ee(&q)).unwrap();
        assert!(
            (back - q).abs().max() < 1e-11,
            "IK(FK(q)) at {q:?}: {back:?}"
        );
    }
    // And FK(IK(pose)) for poses of the workspace.
    let mut rng = Rng::seed_from_u64(3);
    for _ in 0..50 {
        let pose = Pose {
            x_m: rng.uniform_in(-0.06, 0.06),
            y_m: rng.uniform_in(0.13, 0.17),
            theta_rad: rng.uniform_in(-0.7, 0.7),
        };
        let q = m.ik_ee(&pose).unwrap();
        let p = m.fk_ee(&q);
        assert!(
            (p.to_vector() - pose.to_vector()).abs().max() < 1e-14,
            "FK(IK) at {pose:?}"
        );
    }
}

#[test]
fn actuation_vanishes_without_twist() {
    let m = exact();
    let mut rng = Rng::seed_from_u64(4);
    for q in configurations(30) {
        assert_eq!(m.actuation(&q, &Vec2::zeros()), Vec3::zeros());
        let phi = Vec2::new(rng.uniform_in(0.0, 3.49), rng.uniform_in(0.0, 3.49));
        // Handedness: flipping both h and φ gives the same twist strain, hence the same α.
        let p = HsaParams {
            handedness: [-1.0, -1.0],
            ..HsaParams::default()
        };
        let flipped = HsaModel::new(p, ModelNumerics::EXACT).unwrap();
        let a = m.actuation(&q, &phi);
        let b = flipped.actuation(&q, &(-phi));
        assert!((a - b).abs().max() <= 1e-15 * a.abs().max());
    }
}

#[test]
fn bounded_lm_stays_in_the_box_and_never_loses_to_clipping() {
    let m = exact();
    let phi_max = m.params().phi_max_rad[0];
    let (lo, hi) = (Vec2::zeros(), Vec2::new(phi_max, phi_max));
    let mut rng = Rng::seed_from_u64(5);
    for _ in 0..200 {
        let q = Vec3::new(
            rng.uniform_in(-12.0, 12.0),
            rng.uniform_in(-0.05, 0.05),
            rng.uniform_in(0.0, 0.6),
        );
        // Torques from twists partly outside the box plus an unreachable part.
        let phi_t = Vec2::new(rng.uniform_in(-1.0, 4.5), rng.uniform_in(-1.0, 4.5));
        let tau = m.actuation(&q, &phi_t)
            + Vec3::new(
                rng.normal() * 1e-3,
                rng.normal() * 1e-2,
                rng.normal() * 1e-2,
            );
        let phi0 = Vec2::new(rng.uniform_in(0.0, phi_max), rng.uniform_in(0.0, phi_max));
        let (pb, rep) = lm::solve_bounded(&m, &q, &tau, &phi0, &lo, &hi, &lm::LmSettings::TIGHT);
        assert!(
            pb.iter()
                .zip(hi.iter())
                .all(|(&p, &h)| (0.0..=h).contains(&p)),
            "{pb:?}"
        );
        assert_ne!(
            rep.stop,
            LmStop::MaxIterations,
            "did not converge for q {q:?} τ {tau:?}"
        );
        let (pu, _) = lm::solve_reference(&m, &q, &tau, &phi0, &lm::LmSettings::TIGHT);
        let clipped = Vec2::new(pu[0].clamp(0.0, phi_max), pu[1].clamp(0.0, phi_max));
        let res_clip = (m.actuation(&q, &clipped) - tau).norm();
        assert!(
            rep.residual_norm <= res_clip + 1e-12,
            "{} > {res_clip}",
            rep.residual_norm
        );
    }
}

/// Final state after one 20 ms interval with the given integrator and step.
fn interval(integrator: Integrator, dt: f64) -> PlantState {
    let mut plant = Plant::new(
        HsaParams::default(),
        PlantConfig {
            numerics: ModelNumerics::EXACT,
            damping_multiplier: 1.0,
            integrator,
            internal_dt_secs: dt,
        },
    )
    .unwrap();
    plant
        .set_state(PlantState {
            q: Vec3::new(3.0, -0.02, 0.2),
            q_dot: Vec3::new(40.0, -0.5, 1.0),
        })
        .unwrap();
    plant.step(&Vec2::new(1.0, 2.5), 0.02).unwrap();
    *plant.state()
}

fn state_error(a: &PlantState, b: &PlantState) -> f64 {
    (a.q - b.q).abs().max()
}

#[test]
fn integrators_converge_at_their_order() {
    let truth = interval(Integrator::Dopri5, 1e-6);
    for (integrator, order, dt) in [
        (Integrator::Euler, 1.0, 1e-5),
        (Integrator::Dopri5, 5.0, 1e-3),
        (Integrator::Tsit5, 5.0, 1e-3),
        (Integrator::Rosenbrock, 3.0, 2.5e-4),
    ] {
        let e1 = state_error(&interval(integrator, dt), &truth);
        let e2 = state_error(&interval(integrator, dt / 2.0), &truth);
        let observed = (e1 / e2).log2();
        // A wrong coefficient drops the order to 1–2; pre-asymptotic steps may show a little more.
        assert!(
            observed > order - 0.5 && observed < order + 1.0,
            "{integrator:?}: observed order {observed:.2} ({e1:e} → {e2:e})"
        );
    }
}

#[test]
fn fast_plant_tracks_the_reference_integrator() {
    // Same closed loop, ×30 damping, attractor away from κ = 0: ROS34PW2 at 2 ms vs Dopri5 at
    // 6e-5 s (the reference setting) within 0.1 mm at every tick.
    let run = |config: PlantConfig| {
        let plant = Plant::new(HsaParams::default(), config).unwrap();
        let mut lp = softbci_core::sim::closed_loop::ClosedLoop::new(
            ImpedanceController::reference().unwrap(),
            plant,
            Vec2::zeros(),
        );
        (0..100)
            .map(|_| lp.tick(&Vec2::new(0.04, 0.142), 0.02).unwrap().x_ee)
            .collect::<Vec<_>>()
    };
    let a = run(PlantConfig::REFERENCE_ROS_SIM);
    let b = run(PlantConfig::FAST);
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).fixed_rows::<2>(0).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "fast plant deviates {worst:e} m");
}

#[test]
fn bad_input_is_a_typed_error() {
    let ctl = ImpedanceController::reference().unwrap();
    let good = ControlInput {
        q: Vec3::new(1.0, 0.0, 0.1),
        q_dot: Vec3::zeros(),
        x_ee: ctl.model().fk_ee(&Vec3::new(1.0, 0.0, 0.1)).to_vector(),
        x_ee_dot: Vec3::zeros(),
        phi_rad: Vec2::new(1.0, 1.0),
        p_des_m: Vec2::new(0.0, 0.14),
    };
    assert!(ctl.step(&good).is_ok());
    type Spoil = fn(&mut ControlInput);
    let cases: [(&str, Spoil); 6] = [
        ("q", |i| i.q[0] = f64::NAN),
        ("q_dot", |i| i.q_dot[2] = f64::INFINITY),
        ("x_ee", |i| i.x_ee[1] = f64::NAN),
        ("x_ee_dot", |i| i.x_ee_dot[0] = f64::NEG_INFINITY),
        ("phi_rad", |i| i.phi_rad[1] = f64::NAN),
        ("p_des_m", |i| i.p_des_m[0] = f64::NAN),
    ];
    for (field, spoil) in cases {
        let mut bad = good;
        spoil(&mut bad);
        assert_eq!(ctl.step(&bad), Err(ControlError::NonFinite { field }));
    }
    // Gains: non-finite and non-SPD are refused.
    assert!(matches!(
        ImpedanceGains::isotropic(f64::NAN, 1.5),
        Err(ControlError::NonFinite { .. })
    ));
    assert!(matches!(
        ImpedanceGains::new(Mat2::new(300.0, 0.0, 0.0, -1.0), Mat2::identity()),
        Err(ControlError::NotSpd { .. })
    ));
    assert!(matches!(
        ImpedanceGains::new(Mat2::identity(), Mat2::new(1.0, 0.2, 0.1, 1.0)),
        Err(ControlError::NotSpd { .. })
    ));
    assert!(ImpedanceGains::oriented(500.0, -50.0, 1.31, 1.5).is_err());
    // Model and plant.
    let m = exact();
    let nan3 = Vec3::new(f64::NAN, 0.0, 0.0);
    assert_eq!(
        m.forward_dynamics(
            &nan3,
            &Vec3::zeros(),
            &Vec2::zeros(),
            &Mat3::zeros(),
            &Vec3::zeros()
        ),
        Err(ModelError::NonFinite { field: "q" })
    );
    assert!(
        m.ik_ee(&Pose {
            theta_rad: f64::INFINITY,
            ..Pose::default()
        })
        .is_err()
    );
    let mut plant = Plant::new(HsaParams::default(), PlantConfig::FAST).unwrap();
    plant.step(&Vec2::new(1.0, 1.0), 0.02).unwrap();
    let before = *plant.state();
    assert_eq!(
        plant.step(&Vec2::new(f64::NAN, 1.0), 0.02),
        Err(SimError::NonFinite { field: "phi" })
    );
    assert!(matches!(
        plant.step(&Vec2::new(1.0, 1.0), -0.02),
        Err(SimError::BadStep { .. })
    ));
    assert_eq!(
        *plant.state(),
        before,
        "a refused step leaves the state unchanged"
    );
    assert!(
        plant
            .set_state(PlantState {
                q: nan3,
                q_dot: Vec3::zeros()
            })
            .is_err()
    );
    let p = HsaParams {
        l_m: -1.0,
        ..HsaParams::default()
    };
    assert!(matches!(
        Plant::new(p, PlantConfig::FAST),
        Err(SimError::Model(ModelError::InvalidParameter { .. }))
    ));
    // A force hook that produces NaN is caught, not propagated into the state.
    let nan_force = |_: &Vec3, _: &Vec3| Vec3::new(f64::NAN, 0.0, 0.0);
    assert!(
        plant
            .step_with_force(&Vec2::new(1.0, 1.0), 0.02, &nan_force)
            .is_err()
    );
    assert_eq!(*plant.state(), before);
    // Controller options.
    let cfg = ControllerConfig {
        mu_zero_below_per_m: f64::NAN,
        ..ControllerConfig::REFERENCE
    };
    assert!(
        ImpedanceController::new(HsaParams::default(), ImpedanceGains::paper_bci(), cfg).is_err()
    );
}

#[test]
fn end_effector_force_acts_through_the_jacobian_transpose() {
    // A constant push of 0.5 N along −y (towards the base) shortens the robot at steady state
    // by about f / (axial stiffness) and is the Jᵀ map of the force.
    let push = EndEffectorForce(|_: &Pose, _: &Vec3| Vec2::new(0.0, -0.5));
    let mut plant = Plant::new(HsaParams::default(), PlantConfig::FAST).unwrap();
    let mut free = plant.clone();
    for _ in 0..100 {
        plant
            .step_with_force(&Vec2::new(1.0, 1.0), 0.02, &push)
            .unwrap();
        free.step(&Vec2::new(1.0, 1.0), 0.02).unwrap();
    }
    let dy = plant.ee_pose().y_m - free.ee_pose().y_m;
    let k_axial = plant.model().stiffness_matrix()[(2, 2)] / plant.model().params().l_m.powi(2);
    let expected = -0.5 / k_axial;
    assert!(
        (dy - expected).abs() < 0.05 * expected.abs(),
        "Δy {dy:e}, expected ≈ {expected:e}"
    );
}

#[test]
fn seed0_setpoints_are_static_equilibria() {
    // shared/spec/setpoints_seed0.csv: φ (6 decimals) → steady state → x, y (mm, 4 decimals),
    // θ and q (6 decimals). The rounding of φ moves the tip by < 1e-8 m.
    // `$SOFTBCI_SHARED_DIR`, else `../shared` beside the project root (as in CI).
    let shared = std::env::var_os("SOFTBCI_SHARED_DIR").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared"),
        std::path::PathBuf::from,
    );
    let path = shared.join("spec/setpoints_seed0.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let plant = Plant::new(HsaParams::default(), PlantConfig::FAST).unwrap();
    let mut rows = 0;
    for line in text.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let v: Vec<f64> = line.split(',').map(|x| x.trim().parse().unwrap()).collect();
        let sol = plant.steady_state(&Vec2::new(v[1], v[2])).unwrap();
        assert!(
            (sol.pose.x_m * 1e3 - v[3]).abs() < 1e-4,
            "x of row {}",
            v[0]
        );
        assert!(
            (sol.pose.y_m * 1e3 - v[4]).abs() < 1e-4,
            "y of row {}",
            v[0]
        );
        assert!(
            (sol.pose.theta_rad - v[5]).abs() < 2e-6,
            "θ of row {}",
            v[0]
        );
        // ∂κ/∂φ ≈ 3 1/(m·rad) times the 5e-7 rad rounding of φ, plus the rounding of κ itself.
        let tol = [1e-5, 2e-6, 2e-6];
        for k in 0..3 {
            assert!(
                (sol.q[k] - v[6 + k]).abs() < tol[k],
                "q[{k}] of row {}",
                v[0]
            );
        }
        rows += 1;
    }
    assert!(rows >= 10, "only {rows} setpoints read");
}

#[test]
fn shape_points_lie_on_the_model() {
    let m = exact();
    let q = Vec3::new(6.0, -0.04, 0.25);
    let s = m.shape(&q, 25);
    for (j, rod) in s.rods.iter().enumerate() {
        assert_eq!(rod.len(), 27);
        let tip = m.rod_pose(&q, j, m.params().l_m).unwrap();
        assert!((rod[25][0] - tip.x_m).abs() < 1e-15 && (rod[25][1] - tip.y_m).abs() < 1e-15);
        // Proximal cap start is the base-plate point below the rod start.
        let start = m.rod_pose(&q, j, 0.0).unwrap();
        assert!((rod[0][1] - (start.y_m - m.params().lpc_m)).abs() < 1e-15);
        // Distal cap end is ldc further along the tip tangent.
        let d = ((rod[26][0] - rod[25][0]).powi(2) + (rod[26][1] - rod[25][1]).powi(2)).sqrt();
        assert!((d - m.params().ldc_m).abs() < 1e-15);
    }
    let ee = m.fk_ee(&q);
    assert_eq!(s.end_effector, ee);
    let pc = m.platform_pose(&q);
    assert_eq!(s.platform.center_m, [pc.x_m, pc.y_m]);
}
