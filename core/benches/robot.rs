//! Robot model, controller and simulator benchmarks (`cargo bench -p softbci-core --bench robot`).
//!
//! Controller inputs are cycled over the states of `shared/reference/controller_evals.json`
//! when it is present (as the original's timing did), else over seeded random states.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use softbci_core::control::{
    ControlInput, ControllerConfig, ImpedanceController, ImpedanceGains, LawVariant, lm,
};
use softbci_core::model::{HsaModel, HsaParams, ModelNumerics, Vec2, Vec3};
use softbci_core::rng::Rng;
use softbci_core::sim::closed_loop::ClosedLoop;
use softbci_core::sim::plant::{Integrator, Plant, PlantConfig, PlantState};

// The reference tests' reader of the JSON vectors (the bench uses one part of it).
#[path = "../tests/support/reference.rs"]
#[allow(dead_code)]
mod reference;

fn inputs() -> Vec<ControlInput> {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/controller_evals.json");
    if let Ok(text) = std::fs::read_to_string(&path) {
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        return doc["samples"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| reference::control_input(&s["inputs"]))
            .collect();
    }
    let m = HsaModel::new(HsaParams::default(), ModelNumerics::REFERENCE_PLANT).unwrap();
    let mut rng = Rng::seed_from_u64(11);
    (0..24)
        .map(|_| {
            let q = Vec3::new(
                rng.uniform_in(-12.0, 12.0),
                rng.uniform_in(-0.05, 0.05),
                rng.uniform_in(0.0, 0.6),
            );
            let qd = Vec3::new(
                rng.uniform_in(-2.0, 2.0),
                rng.uniform_in(-0.05, 0.05),
                rng.uniform_in(-0.3, 0.3),
            );
            let x = m.fk_ee(&q).to_vector();
            ControlInput {
                q,
                q_dot: qd,
                x_ee: x,
                x_ee_dot: m.ee_velocity(&q, &qd),
                phi_rad: Vec2::new(rng.uniform_in(0.0, 3.49), rng.uniform_in(0.0, 3.49)),
                p_des_m: Vec2::new(
                    x[0] + rng.uniform_in(-0.01, 0.01),
                    x[1] + rng.uniform_in(-0.01, 0.01),
                ),
            }
        })
        .collect()
}

fn controller(c: &mut Criterion) {
    let inputs = inputs();
    let params = HsaParams::fpu_with_end_effector();
    let make = |config| {
        ImpedanceController::new(params.clone(), ImpedanceGains::paper_bci(), config).unwrap()
    };
    let variants = [
        (
            "controller step (reference: tau + jaxopt LM + clip)",
            make(ControllerConfig::REFERENCE),
        ),
        (
            "controller step (bounded LM)",
            make(ControllerConfig::BOUNDED),
        ),
        (
            "controller step (paper 2x3 law)",
            make(ControllerConfig {
                law: LawVariant::Paper2x3,
                ..ControllerConfig::REFERENCE
            }),
        ),
    ];
    for (name, ctl) in &variants {
        let mut k = 0;
        c.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % inputs.len();
                black_box(ctl.step(black_box(&inputs[k])).unwrap())
            })
        });
    }
    let ctl = &variants[0].1;
    let mut k = 0;
    c.bench_function("controller tau only", |b| {
        b.iter(|| {
            k = (k + 1) % inputs.len();
            black_box(ctl.torque(black_box(&inputs[k])).unwrap())
        })
    });
    let taus: Vec<Vec3> = inputs.iter().map(|i| ctl.torque(i).unwrap().tau).collect();
    let mut k = 0;
    c.bench_function("controller LM only (jaxopt replica)", |b| {
        b.iter(|| {
            k = (k + 1) % inputs.len();
            let i = &inputs[k];
            black_box(lm::solve_reference(
                ctl.model(),
                &i.q,
                &taus[k],
                &i.phi_rad,
                &lm::LmSettings::REFERENCE,
            ))
        })
    });
}

fn model(c: &mut Criterion) {
    let m = HsaModel::new(HsaParams::default(), ModelNumerics::REFERENCE_PLANT).unwrap();
    let q = Vec3::new(3.0, -0.02, 0.3);
    let qd = Vec3::new(1.0, 0.1, -0.2);
    let d = m.damping_matrix();
    c.bench_function("model M, C, G", |b| {
        b.iter(|| black_box(m.dynamics(black_box(&q), black_box(&qd))))
    });
    c.bench_function("model M only", |b| {
        b.iter(|| black_box(m.mass_matrix(black_box(&q))))
    });
    c.bench_function("model forward dynamics (plant RHS)", |b| {
        b.iter(|| {
            black_box(m.forward_dynamics(
                black_box(&q),
                &qd,
                &Vec2::new(1.0, 2.0),
                &d,
                &Vec3::zeros(),
            ))
        })
    });
    c.bench_function("model FK + J + Jdot", |b| {
        b.iter(|| black_box(m.ee_kinematics(black_box(&q), &qd)))
    });
}

fn plant(c: &mut Criterion) {
    let start = PlantState {
        q: Vec3::new(2.0, -0.01, 0.25),
        q_dot: Vec3::new(1.0, 0.01, -0.1),
    };
    for (name, config) in [
        (
            "plant 20 ms interval, Euler 5e-5 (400 steps)",
            PlantConfig {
                integrator: Integrator::Euler,
                internal_dt_secs: 5e-5,
                ..PlantConfig::REFERENCE_ROS_SIM
            },
        ),
        (
            "plant 20 ms interval, Dopri5 6e-5 (334 steps)",
            PlantConfig::REFERENCE_ROS_SIM,
        ),
        (
            "plant 20 ms interval, fast Rosenbrock 2e-3 (10 steps)",
            PlantConfig::FAST,
        ),
    ] {
        let mut plant = Plant::new(HsaParams::default(), config).unwrap();
        c.bench_function(name, |b| {
            b.iter(|| {
                plant.set_state(start).unwrap();
                plant.step(black_box(&Vec2::new(1.0, 2.0)), 0.02).unwrap();
                black_box(plant.state().q[0])
            })
        });
    }
}

fn closed_loop(c: &mut Criterion) {
    let mut group = c.benchmark_group("closed loop");
    group.sample_size(10);
    group.bench_function("540 s at 50 Hz, fast plant (27000 ticks)", |b| {
        b.iter(|| {
            let plant = Plant::new(HsaParams::default(), PlantConfig::FAST).unwrap();
            let mut lp = ClosedLoop::new(
                ImpedanceController::reference().unwrap(),
                plant,
                Vec2::zeros(),
            );
            // A new attractor every 60 s, like the setpoint experiment.
            let targets = [
                (0.018, 0.154),
                (-0.013, 0.154),
                (-0.002, 0.142),
                (-0.010, 0.158),
                (-0.011, 0.148),
                (-0.004, 0.145),
                (0.006, 0.149),
                (-0.034, 0.146),
                (0.027, 0.147),
            ];
            for k in 0..27_000 {
                let (x, y) = targets[(k / 3000) % targets.len()];
                black_box(lp.tick(&Vec2::new(x, y), 0.02).unwrap());
            }
            black_box(lp.plant().state().q[0])
        })
    });
    group.finish();
}

criterion_group!(benches, controller, model, plant, closed_loop);
criterion_main!(benches);
