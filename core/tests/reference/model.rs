//! `model_random_configs.json`: kinematics, dynamics and forces at random configurations, and
//! the 80-digit `exact_mpmath` values.

use serde_json::Value;
use softbci_core::model::{HsaModel, HsaParams, ModelNumerics, Vec3};

use crate::edge::check_edge_kinematics;
use crate::support::*;

// model_random_configs.json

pub fn check_random_configs(ck: &mut Checker, file: &str, doc: &Value) {
    let consts = &doc["constants"];
    let params = match consts.get("params") {
        Some(p) => {
            let parsed = params_from_json(p);
            ck.rel(
                file,
                "params vs HsaParams::fpu_with_end_effector",
                &param_values(&parsed),
                &param_values(&HsaParams::fpu_with_end_effector()),
                1e-15,
            );
            parsed
        }
        None => HsaParams::fpu_with_end_effector(),
    };
    let plant = model(&params, ModelNumerics::REFERENCE_PLANT);
    let opspace = model(&params, ModelNumerics::reference(1e-2));
    let exact = model(&params, ModelNumerics::EXACT);

    for (key, got) in [
        ("K_matrix", plant.stiffness_matrix()),
        ("D_matrix", plant.damping_matrix()),
    ] {
        if let Some(want) = consts.get(key) {
            ck.rel(file, key, &rows(&got), &nums(want), TOL_FORCES);
        }
    }
    if let Some(x) = consts.get("xi_eq") {
        ck.abs(file, "xi_eq", plant.xi_eq().as_slice(), &nums(x), 1e-15);
    }
    if let Some(at) = consts.get("at_q0") {
        let ctx = format!("{file} at_q0");
        let q0 = Vec3::zeros();
        ck.cases += 1;
        for (key, value) in at.as_object().unwrap() {
            let want = nums(value);
            match key.as_str() {
                "x_ee" => check_edge_kinematics(ck, &ctx, &params, 1e-6, &q0, "x_ee", value),
                "M_exact" => ck.rel(
                    &ctx,
                    "M exact",
                    &rows(&exact.mass_matrix(&q0)),
                    &want,
                    TOL_EXACT,
                ),
                "G_exact" => ck.rel(
                    &ctx,
                    "G exact",
                    exact.gravity(&q0).as_slice(),
                    &want,
                    TOL_EXACT,
                ),
                // q = 0 is a κ≈0 case at eps 1e-2.
                "M_jsrm_eps_0p01" => ck.rel(
                    &ctx,
                    "M eps1e-2 k~0",
                    &rows(&plant.mass_matrix(&q0)),
                    &want,
                    TOL_EPS001_MC,
                ),
                "G_jsrm_eps_0p01" => ck.rel(
                    &ctx,
                    "G eps1e-2 k~0",
                    plant.gravity(&q0).as_slice(),
                    &want,
                    TOL_EPS001_KIN,
                ),
                other => ck.failures.push(format!("{ctx}: unknown field {other}")),
            }
        }
    }

    for (i, s) in doc["samples"].as_array().unwrap().iter().enumerate() {
        let ctx = format!("{file} sample {i}");
        ck.cases += 1;
        let q = vec3(&s["q"]);
        let qd = vec3(&s["qdot"]);
        let phi = vec2(&s["phi"]);
        // M's tolerance: the README's 1e-10 holds for |κ| ≥ 0.8; below, the original's own
        // cancellation error grows like κ⁻³ (spec §3.5: 2e-3 at 0.01, 1.3e-6 at 0.1).
        let k = q[0].abs().max(1e-2);
        let tol_m = if k >= 0.8 {
            TOL_M
        } else {
            (6e-3 * (1e-2 / k).powi(3)).max(TOL_M)
        };
        let tol_c = if k >= 0.8 { TOL_C } else { tol_m.max(TOL_C) };
        let dyn_t = plant.dynamics(&q, &qd);
        for (key, value) in s.as_object().unwrap() {
            let w = || nums(value);
            match key.as_str() {
                "q" | "qdot" | "phi" => {}
                "x_ee" => ck.rel(
                    &ctx,
                    "x_ee",
                    &pose_vec(&plant.fk_ee(&q)),
                    &w(),
                    TOL_KINEMATICS,
                ),
                "J" => ck.rel(&ctx, "J", &rows(&plant.jacobian(&q)), &w(), TOL_KINEMATICS),
                "Jdot" => ck.rel(
                    &ctx,
                    "Jdot",
                    &rows(&opspace.jacobian_dot(&q, &qd)),
                    &w(),
                    tol_c,
                ),
                "ik_q_roundtrip" => {
                    let back = plant.ik_ee(&plant.fk_ee(&q)).unwrap();
                    ck.abs(&ctx, "ik_q_roundtrip", back.as_slice(), &w(), TOL_IK_ABS);
                }
                "ik_roundtrip_err" => {
                    let back = plant.ik_ee(&plant.fk_ee(&q)).unwrap() - q;
                    ck.abs(&ctx, "ik_roundtrip_err", back.as_slice(), &w(), TOL_IK_ABS);
                }
                "backbone_pose_at_s" => {
                    for (s_key, pose) in value.as_object().unwrap() {
                        let s_m: f64 = s_key.parse().unwrap();
                        let got = pose_vec(&plant.backbone_pose(&q, s_m));
                        ck.rel(
                            &ctx,
                            "backbone_pose_at_s",
                            &got,
                            &nums(pose),
                            TOL_KINEMATICS,
                        );
                    }
                }
                "rod_pose_at_s_l" => {
                    for (rod_key, pose) in value.as_object().unwrap() {
                        let rod: usize = rod_key.trim_start_matches("rod").parse().unwrap();
                        let got = pose_vec(&plant.rod_pose(&q, rod, params.l_m).unwrap());
                        ck.rel(&ctx, "rod_pose_at_s_l", &got, &nums(pose), TOL_KINEMATICS);
                    }
                }
                "platform_center_pose" => ck.rel(
                    &ctx,
                    "platform_center_pose",
                    &pose_vec(&plant.platform_pose(&q)),
                    &w(),
                    TOL_KINEMATICS,
                ),
                "M" => ck.rel(&ctx, "M", &rows(&dyn_t.m), &w(), tol_m),
                "C" => ck.rel(&ctx, "C", &rows(&dyn_t.c), &w(), tol_c),
                "C_qdot" => ck.rel(&ctx, "C_qdot", (dyn_t.c * qd).as_slice(), &w(), tol_c),
                "G" => ck.rel(&ctx, "G", dyn_t.g.as_slice(), &w(), TOL_FORCES),
                "K_q" => ck.rel(
                    &ctx,
                    "K_q",
                    plant.elastic_force(&q).as_slice(),
                    &w(),
                    TOL_FORCES,
                ),
                "D_qdot" => ck.rel(
                    &ctx,
                    "D_qdot",
                    (plant.damping_matrix() * qd).as_slice(),
                    &w(),
                    TOL_FORCES,
                ),
                "alpha" => ck.rel(
                    &ctx,
                    "alpha",
                    plant.actuation(&q, &phi).as_slice(),
                    &w(),
                    TOL_FORCES,
                ),
                "dalpha_dphi" => ck.rel(
                    &ctx,
                    "dalpha_dphi",
                    &rows(&plant.actuation_jacobian(&q, &phi)),
                    &w(),
                    TOL_FORCES,
                ),
                "qddot" => {
                    let qdd = plant
                        .forward_dynamics(&q, &qd, &phi, &plant.damping_matrix(), &Vec3::zeros())
                        .unwrap();
                    ck.rel(&ctx, "qddot", qdd.as_slice(), &w(), TOL_QDDOT.max(tol_m));
                }
                "exact_mpmath" => check_exact(ck, &ctx, &exact, &q, &qd, value),
                other => ck.failures.push(format!("{ctx}: unknown field {other}")),
            }
        }
    }
}

pub fn check_exact(ck: &mut Checker, ctx: &str, exact: &HsaModel, q: &Vec3, qd: &Vec3, v: &Value) {
    let t = exact.dynamics(q, qd);
    // κ = 0 was evaluated at κ = 1e-15 by the reference.
    let kappa_mp = q[0].abs().max(1e-15);
    for (key, value) in v.as_object().unwrap() {
        let want = nums(value);
        match key.as_str() {
            "x_ee" => ck.rel(
                ctx,
                "exact x_ee",
                &pose_vec(&exact.fk_ee(q)),
                &want,
                TOL_EXACT,
            ),
            "J" => ck.rel(ctx, "exact J", &rows(&exact.jacobian(q)), &want, TOL_EXACT),
            "M" => ck.rel(ctx, "exact M", &rows(&t.m), &want, TOL_EXACT),
            "G" => ck.rel(ctx, "exact G", t.g.as_slice(), &want, TOL_EXACT),
            "C" => {
                let tol =
                    (TOL_EXACT_C * max_abs(&want)).max(coriolis_noise(kappa_mp, qd, U_MPMATH));
                ck.abs(ctx, "exact C", &rows(&t.c), &want, tol);
            }
            other => ck
                .failures
                .push(format!("{ctx}: unknown exact_mpmath field {other}")),
        }
    }
}
