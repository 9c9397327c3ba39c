//! `model_edge_cases_kappa0.json`: the model near κ = 0 at each ε.

use serde_json::Value;
use softbci_core::model::{HsaParams, ModelNumerics, Numerics, Vec2, Vec3};

use crate::model::check_exact;
use crate::support::*;

// model_edge_cases_kappa0.json

pub fn check_edge_cases(ck: &mut Checker, file: &str, doc: &Value) {
    let params = HsaParams::fpu_with_end_effector();
    let exact = model(&params, ModelNumerics::EXACT);
    for (i, s) in doc["samples"].as_array().unwrap().iter().enumerate() {
        let q = vec3(&s["q"]);
        let qd = vec3(&s["qdot"]);
        let phi = vec2(&s["phi"]);
        let ctx = format!("{file} sample {i} (kappa {:e})", q[0]);
        ck.cases += 1;
        for (key, value) in s.as_object().unwrap() {
            match key.as_str() {
                "q" | "qdot" | "phi" => {}
                "exact_mpmath" => check_exact(ck, &ctx, &exact, &q, &qd, value),
                "x_ee_default_fk" | "J_default" | "ik_q_roundtrip_default" => {
                    check_edge_kinematics(ck, &ctx, &params, 1e-6, &q, key, value)
                }
                k if k.starts_with("eps=") => {
                    let eps: f64 = k["eps=".len()..].parse().unwrap();
                    check_edge_eps(ck, &ctx, &params, eps, &q, &qd, &phi, value);
                }
                other => ck.failures.push(format!("{ctx}: unknown field {other}")),
            }
        }
    }
}

/// FK, J, IK of an edge case with kinematics eps `eps` (the README's row for that eps, or the
/// cancellation-noise bound where the original's value is noise).
pub fn check_edge_kinematics(
    ck: &mut Checker,
    ctx: &str,
    params: &HsaParams,
    eps: f64,
    q: &Vec3,
    key: &str,
    value: &Value,
) {
    let m = model(
        params,
        ModelNumerics {
            kinematics: kin(eps),
            dynamics: kin(eps),
        },
    );
    let want = nums(value);
    let kappa = Numerics::Reference { eps }.effective_kappa(q[0]);
    let sigma = m.strain(q).abs().max();
    let what = format!("{key} eps {eps:e}");
    let readme_tol = edge_kin_tol(eps);
    match key {
        "x_ee" | "x_ee_default_fk" => {
            let got = pose_vec(&m.fk_ee(q));
            let tol = (readme_tol * max_abs(&want)).max(noise_abs(kappa, 1, sigma));
            ck.abs(ctx, &what, &got, &want, tol);
        }
        "J" | "J_default" => {
            let got = rows(&m.jacobian(q));
            let tol = (readme_tol * max_abs(&want)).max(noise_abs(kappa, 2, sigma));
            ck.abs(ctx, &what, &got, &want, tol);
        }
        "ik_q_roundtrip_default" => {
            // The original's IK divides by cos ϑ − 1 ≈ −ϑ²/2 (ϑ ≈ κ l + 1e-6): its σ carries
            // noise of about u·|p|/ϑ² on top of the noise of its FK input.
            let back = m.ik_ee(&m.fk_ee(q)).unwrap();
            let theta = (kappa * params.l_m).abs() + eps;
            let p_scale = pose_vec(&m.fk_ee(q))[..2]
                .iter()
                .fold(0.0_f64, |a, b| a.max(b.abs()));
            let ik_noise = 64.0 * U * p_scale / (params.l_m * theta * theta)
                + noise_abs(kappa, 1, sigma) / (params.l_m * theta);
            let tol = [
                TOL_IK_ABS,
                TOL_IK_ABS.max(ik_noise),
                TOL_IK_ABS.max(ik_noise),
            ];
            ck.abs_each(ctx, "ik_q_roundtrip_default", back.as_slice(), &want, &tol);
        }
        other => ck
            .failures
            .push(format!("{ctx}: unknown kinematics field {other}")),
    }
}

pub fn edge_kin_tol(eps: f64) -> f64 {
    if eps >= 0.1 {
        TOL_EPS01
    } else if eps >= 1e-2 {
        TOL_EPS001_KIN
    } else {
        TOL_KINEMATICS
    }
}

#[allow(clippy::too_many_arguments)]
pub fn check_edge_eps(
    ck: &mut Checker,
    ctx: &str,
    params: &HsaParams,
    eps: f64,
    q: &Vec3,
    qd: &Vec3,
    phi: &Vec2,
    v: &Value,
) {
    let m = model(params, ModelNumerics::reference(eps));
    let t = m.dynamics(q, qd);
    let kappa = Numerics::Reference { eps }.effective_kappa(q[0]);
    let sigma = m.strain(q).abs().max();
    // README: eps 0.1 → 1e-5 for everything; eps 1e-2 → M, C 5e-3, G/x/J 1e-6; eps 1e-6 → M,
    // C, G (and μ, built from M and C) are noise and not compared.
    let (tol_mc, tol_g) = if eps >= 0.1 {
        (Some(TOL_EPS01), Some(TOL_EPS01))
    } else if eps >= 1e-2 {
        (Some(TOL_EPS001_MC), Some(TOL_EPS001_KIN))
    } else {
        (None, None)
    };
    for (key, value) in v.as_object().unwrap() {
        let want = nums(value);
        let what = format!("{key} eps {eps:e}");
        match key.as_str() {
            "M" | "G" => {
                let tol = if key == "G" { tol_g } else { tol_mc };
                let Some(tol) = tol else { continue };
                let got = if key == "M" {
                    rows(&t.m)
                } else {
                    t.g.as_slice().to_vec()
                };
                ck.rel(ctx, &what, &got, &want, tol);
            }
            "C" | "mu" => {
                let Some(tol) = tol_mc else { continue };
                let mut noise = coriolis_noise(kappa, qd, U);
                let got = if key == "C" {
                    rows(&t.c)
                } else {
                    // μ = J⁻ᵀ(C − M J⁻¹ J̇): the C noise enters through J⁻ᵀ.
                    let jinv = m.jacobian(q).try_inverse().unwrap();
                    noise *= jinv.transpose().abs().row_sum().max();
                    rows(&op_space_mu(&m, q, qd))
                };
                ck.abs(ctx, &what, &got, &want, (tol * max_abs(&want)).max(noise));
            }
            "K_q" => ck.rel(ctx, &what, m.elastic_force(q).as_slice(), &want, TOL_FORCES),
            "alpha" => ck.rel(
                ctx,
                &what,
                m.actuation(q, phi).as_slice(),
                &want,
                TOL_FORCES,
            ),
            "x_ee" | "J" => check_edge_kinematics(ck, ctx, params, eps, q, key, value),
            "Jdot" => {
                let got = rows(&m.jacobian_dot(q, qd));
                let scale = sigma * qd.abs().max();
                let tol = (edge_kin_tol(eps) * max_abs(&want)).max(noise_abs(kappa, 3, scale));
                ck.abs(ctx, &what, &got, &want, tol);
            }
            other => ck.failures.push(format!("{ctx}: unknown field {other}")),
        }
    }
}
