//! `steady_state_workspace_grid.json` and `bci_target_sequence.json`: static solves, rollouts,
//! the workspace grid and the BCI targets.

use serde_json::Value;
use softbci_core::model::{HsaParams, ModelNumerics, Vec2};
use softbci_core::sim::plant::{Integrator, PlantConfig};
use softbci_core::sim::steady::{
    RolloutSettings, StaticOptions, solve_static, steady_state_rollout,
};
use softbci_core::sim::workspace::Workspace;

use crate::support::*;

// steady_state_workspace_grid.json and bci_target_sequence.json

pub fn check_steady_state(ck: &mut Checker, file: &str, doc: &Value) {
    let params = HsaParams::fpu_with_end_effector();
    let exact = model(&params, ModelNumerics::EXACT);
    let plant_model = model(&params, ModelNumerics::REFERENCE_PLANT);
    let settings = doc.get("settings");
    let integrator = settings
        .and_then(|s| s["integrator"].as_str())
        .map_or(Some(Integrator::Tsit5), |name| {
            Integrator::from_name(name.split_whitespace().next().unwrap_or(name))
        })
        .unwrap_or(Integrator::Tsit5);
    let rollout = RolloutSettings {
        integrator,
        dt_secs: settings.map_or(7e-5, |s| num(&s["sim_dt"])),
        duration_secs: settings.map_or(2.0, |s| num(&s["duration"])),
        damping_multiplier: settings.map_or(5.0, |s| num(&s["damping_multiplier"])),
        numerics: ModelNumerics::REFERENCE_PLANT,
    };
    // The original's 2 s Tsit5 rollouts are re-run with the fast integrator (the replica at
    // 7e-5 s would take ~25 s per file); both must land within the README's 0.25 mm.
    let fast_rollout = RolloutSettings {
        integrator: Integrator::Rosenbrock,
        dt_secs: PlantConfig::FAST.internal_dt_secs,
        ..rollout
    };
    // Every steady state lies in the operational workspace built from the actuation sweeps
    // (on its boundary for the sweeps themselves): outside by at most the chord sagitta of the
    // 101-vertex boundary (segments ≈ 1.5 mm, radius of curvature ≥ 1 cm → < 3e-5 m).
    let workspace = Workspace::from_actuation_sweeps(&params, 101).unwrap();
    for (set_name, set) in doc.as_object().unwrap() {
        let Some(phis) = set.get("phi_ss").and_then(|p| p.as_array()) else {
            continue;
        };
        for (i, phi) in phis.iter().enumerate() {
            let ctx = format!("{file} {set_name}[{i}]");
            ck.cases += 1;
            let phi = vec2(phi);
            let field = |k: &str| set.get(k).map(|v| &v.as_array().unwrap()[i]);
            let sol = solve_static(&exact, &phi, &StaticOptions::default()).unwrap();
            let x_static = Vec2::new(sol.pose.x_m, sol.pose.y_m);
            let outside = if workspace.contains(&x_static) {
                0.0
            } else {
                (workspace.nearest_boundary_point(&x_static) - x_static).norm()
            };
            ck.record(
                &ctx,
                "static pose inside sweep workspace",
                outside,
                3e-5,
                format!("{outside:.3e} m outside"),
            );
            // Reference Newton may not have converged (symmetric φ: the ε-snap leaves no root);
            // its iterate is then only known up to ‖J_p (∂r/∂q)⁻¹‖·residual.
            let sj = exact.static_jacobian(&sol.q, &phi);
            let jinv = sj.jacobian.try_inverse().unwrap();
            let jp = exact.jacobian(&sol.q).fixed_rows::<2>(0).into_owned();
            let ref_residual = field("static_newton_max_abs_residual").map_or(0.0, num);
            let x_tol = TOL_STATIC_M.max(3.0 * (jp * jinv).abs().row_sum().max() * ref_residual);
            let q_tol = 1e-9_f64.max(3.0 * jinv.abs().row_sum().max() * ref_residual);
            if let Some(x) = field("x_ee_static_newton") {
                ck.abs(
                    &ctx,
                    "static x_ee",
                    x_static.as_slice(),
                    &nums(x)[..2],
                    x_tol,
                );
            }
            if let Some(q) = field("q_static_newton") {
                ck.abs(&ctx, "static q", sol.q.as_slice(), &nums(q), q_tol);
                let r = plant_model
                    .static_jacobian(&vec3(q), &phi)
                    .residual
                    .abs()
                    .max();
                ck.abs(
                    &ctx,
                    "static residual at reference q",
                    &[r],
                    &[ref_residual],
                    1e-12 + 1e-6 * ref_residual,
                );
            }
            if let (Some(q_ss), Some(res)) =
                (field("q_ss"), field("static_residual_G_plus_K_minus_alpha"))
            {
                let q_ss = vec3(q_ss);
                let r = plant_model.static_jacobian(&q_ss, &phi).residual;
                let scale = plant_model
                    .elastic_force(&q_ss)
                    .abs()
                    .max()
                    .max(plant_model.actuation(&q_ss, &phi).abs().max());
                // In the snap band the original's G (eps 1e-2) carries the README's κ≈0 error.
                let g_noise = if q_ss[0].abs() < 1e-2 {
                    TOL_EPS001_KIN * plant_model.gravity(&q_ss).abs().max()
                } else {
                    0.0
                };
                ck.abs(
                    &ctx,
                    "static residual at q_ss",
                    r.as_slice(),
                    &nums(res),
                    (TOL_FORCES * scale).max(g_noise),
                );
            }
            let settled =
                field("qdot_at_end").is_some_and(|v| nums(v).iter().all(|x| x.abs() < 1e-9));
            if let Some(x) = field("x_ee_ss") {
                let want = nums(x);
                if settled {
                    // A settled rollout is a static solution itself.
                    ck.abs(
                        &ctx,
                        "settled x_ee_ss vs static",
                        x_static.as_slice(),
                        &want[..2],
                        TOL_STATIC_M,
                    );
                } else {
                    ck.abs(
                        &ctx,
                        "rollout x_ee_ss vs static",
                        x_static.as_slice(),
                        &want[..2],
                        TOL_ROLLOUT_M,
                    );
                    let st = steady_state_rollout(&params, &phi, &fast_rollout).unwrap();
                    let p = plant_model.fk_ee(&st.q);
                    ck.abs(
                        &ctx,
                        "rollout x_ee_ss, fast rollout",
                        &[p.x_m, p.y_m],
                        &want[..2],
                        TOL_ROLLOUT_M,
                    );
                }
            }
            if let (true, Some(q)) = (settled, field("q_ss")) {
                ck.abs(
                    &ctx,
                    "settled q_ss vs static",
                    sol.q.as_slice(),
                    &nums(q),
                    1e-9,
                );
            }
        }
    }
}

pub fn check_targets(ck: &mut Checker, file: &str, doc: &Value) {
    let exact = model(&HsaParams::fpu_with_end_effector(), ModelNumerics::EXACT);
    for (i, t) in doc["targets"].as_array().unwrap().iter().enumerate() {
        let ctx = format!("{file} target {i}");
        ck.cases += 1;
        let phi = vec2(&t["phi_ss"]);
        let sol = solve_static(&exact, &phi, &StaticOptions::default()).unwrap();
        let settled = t
            .get("qdot_at_end")
            .is_none_or(|v| nums(v).iter().all(|x| x.abs() < 1e-9));
        let tol = if settled { TOL_STATIC_M } else { TOL_ROLLOUT_M };
        if let Some(x) = t.get("x_ee_ss") {
            ck.abs(&ctx, "target x_ee_ss", &pose_vec(&sol.pose), &nums(x), tol);
        }
        if let Some(q) = t.get("q_ss") {
            ck.abs(
                &ctx,
                "target q_ss",
                sol.q.as_slice(),
                &nums(q),
                if settled { 1e-9 } else { 1e-2 },
            );
        }
    }
}
