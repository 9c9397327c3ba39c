//! `controller_evals.json`: both impedance laws (τ, f, e, their intermediates) and the LM
//! actuation inversion.

use serde_json::Value;
use softbci_core::control::{
    ControllerConfig, ImpedanceController, ImpedanceGains, LawVariant, LmSettings, lm,
};
use softbci_core::model::{HsaModel, HsaParams, Mat3, Numerics, Vec2, Vec3};

use crate::edge::edge_kin_tol;
use crate::support::*;

// controller_evals.json

/// How the reference's Coriolis noise ([`coriolis_noise`]) reaches τ of the paper's 2×3 law,
/// abs: τ = J_pᵀ f with f ∋ μ (I − J_pB⁺ J_p) q̇ and μ = Λ_p (M⁻¹J_pᵀ)ᵀ C − …, so an error δC
/// (entries bounded by the noise) moves τ by at most ‖J_pᵀ Λ_p (M⁻¹J_pᵀ)ᵀ‖∞ · noise ·
/// ‖(I − J_pB⁺ J_p) q̇‖₁. Zero where the law zeroes μ (|κ| < 0.1) and where C has no
/// cancellation (|κ_eff| ≥ 0.8). Just outside the snap band (κ = 0.101: 1/κ⁵ ≈ 1e5) this is
/// the conditioning that decides the comparison.
pub fn paper_tau_noise(m: &HsaModel, q: &Vec3, qd: &Vec3) -> f64 {
    let kappa = m.numerics().dynamics.effective_kappa(q[0]);
    if q[0].abs() < 0.1 || kappa.abs() >= 0.8 {
        return 0.0;
    }
    let t = m.dynamics(q, qd);
    let k = m.ee_kinematics(q, qd);
    let jp: nalgebra::Matrix2x3<f64> = k.j.fixed_rows::<2>(0).into_owned();
    let x = t.m.cholesky().unwrap().solve(&jp.transpose());
    let lambda = (jp * x).try_inverse().unwrap();
    let v = (Mat3::identity() - x * lambda * jp) * qd;
    let gain = (jp.transpose() * lambda * x.transpose())
        .abs()
        .row_sum()
        .max();
    gain * coriolis_noise(kappa, qd, U) * v.abs().sum()
}

pub fn controller(
    gains: ImpedanceGains,
    eps: f64,
    config: ControllerConfig,
) -> ImpedanceController {
    let config = ControllerConfig {
        numerics: Numerics::Reference { eps },
        ..config
    };
    ImpedanceController::new(HsaParams::fpu_with_end_effector(), gains, config).unwrap()
}

pub fn check_controller_evals(ck: &mut Checker, file: &str, doc: &Value) {
    for (i, s) in doc["samples"].as_array().unwrap().iter().enumerate() {
        let inp = &s["inputs"];
        let ctx = format!("{file} sample {i} (kappa {:e})", nums(&inp["q"])[0]);
        ck.cases += 1;
        let eps = inp.get("eps").map_or(0.1, num);
        let gains = ImpedanceGains::new(mat2(&inp["Kp"]), mat2(&inp["Kd"])).unwrap();
        let ctl = controller(gains, eps, ControllerConfig::REFERENCE);
        let input = control_input(inp);
        let (q, qd) = (input.q, input.q_dot);
        let out = ctl.step(&input).unwrap();
        let m = ctl.model();
        let phi_max = Vec2::from(m.params().phi_max_rad);
        let tau_scale = out.tau.abs().max();
        let dadp = m.actuation_jacobian(&q, &out.phi_unsat_rad).abs().max();
        // A residual α(q, φ) − τ inherits the φ and τ tolerances.
        let tol_res = TOL_PHI_ABS * 2.0 * dadp + 2.0 * TOL_TAU * tau_scale;
        let tight = lm::solve_reference(
            m,
            &q,
            &out.tau,
            &input.phi_rad,
            &LmSettings {
                gradient_tol: 1e-13,
                ..LmSettings::REFERENCE
            },
        );
        let res_at = |phi: &Vec2| m.actuation(&q, phi) - out.tau;
        // Invariant: converging the same LM fully never ends above the original's residual.
        if let Some(r) = s["outputs"].get("residual_norm_at_phi_des") {
            let excess = (tight.1.residual_norm - num(r)).max(0.0);
            ck.record(
                &ctx,
                "tight LM residual <= reference LM residual",
                excess,
                1e-12,
                format!("{} vs {}", tight.1.residual_norm, num(r)),
            );
        }
        for (key, value) in s["outputs"].as_object().unwrap() {
            let w = || nums(value);
            let what = format!("controller {key}");
            match key.as_str() {
                "e_pee" => ck.rel(&ctx, &what, out.e_m.as_slice(), &w(), TOL_TAU),
                "f" => ck.rel(&ctx, &what, out.f_n.as_slice(), &w(), TOL_TAU),
                "tau" => ck.rel(&ctx, &what, out.tau.as_slice(), &w(), TOL_TAU),
                "phi_des_unsat" | "lm_rerun_phi" => {
                    ck.abs(&ctx, &what, out.phi_unsat_rad.as_slice(), &w(), TOL_PHI_ABS)
                }
                "phi_des_sat" => ck.abs(&ctx, &what, out.phi_cmd_rad.as_slice(), &w(), TOL_PHI_ABS),
                "lm_l2_optimality_error" => {
                    ck.abs(&ctx, &what, &[out.lm.gradient_norm], &w(), TOL_PHI_ABS)
                }
                "lm_iterations" => ck.abs(&ctx, &what, &[f64::from(out.lm.iterations)], &w(), 0.0),
                "residual_alpha_minus_tau_at_phi_des" => ck.abs(
                    &ctx,
                    &what,
                    res_at(&out.phi_unsat_rad).as_slice(),
                    &w(),
                    tol_res,
                ),
                "residual_norm_at_phi_des" => {
                    ck.abs(&ctx, &what, &[out.lm.residual_norm], &w(), tol_res)
                }
                "phi_lm_tight_tol" => ck.abs(&ctx, &what, tight.0.as_slice(), &w(), TOL_PHI_ABS),
                // Informational: their tight solve runs a different LM to 1e-13, where the
                // count is decided by rounding (often their 500-iteration cap); the tight
                // minimizer itself is compared above (`phi_lm_tight_tol`).
                "lm_tight_iterations" => {}
                "residual_norm_at_phi_lm_tight" => {
                    ck.abs(&ctx, &what, &[tight.1.residual_norm], &w(), tol_res)
                }
                "residual_norm_at_phi_sat" => ck.abs(
                    &ctx,
                    &what,
                    &[res_at(&out.phi_cmd_rad).norm()],
                    &w(),
                    tol_res,
                ),
                "tau_paper_variant_2x3" => {
                    let paper = controller(
                        gains,
                        eps,
                        ControllerConfig {
                            law: LawVariant::Paper2x3,
                            ..ControllerConfig::REFERENCE
                        },
                    );
                    let t = paper.torque(&input).unwrap().tau;
                    let want = w();
                    let tol = (TOL_TAU * max_abs(&want)).max(paper_tau_noise(m, &q, &qd));
                    ck.abs(&ctx, &what, t.as_slice(), &want, tol);
                }
                other => ck.failures.push(format!("{ctx}: unknown output {other}")),
            }
        }
        // The bounded LM never leaves [0, φ_max] and does at least as well as clipping the
        // original's unbounded result.
        let bounded = controller(gains, eps, ControllerConfig::BOUNDED)
            .step(&input)
            .unwrap();
        let inside = (0..2).all(|k| (0.0..=phi_max[k]).contains(&bounded.phi_unsat_rad[k]));
        ck.record(
            &ctx,
            "bounded LM inside box",
            if inside { 0.0 } else { 1.0 },
            0.0,
            format!("{:?}", bounded.phi_unsat_rad),
        );
        if let Some(clipped) = s["outputs"].get("residual_norm_at_phi_sat") {
            let excess = bounded.lm.residual_norm - num(clipped);
            ck.record(
                &ctx,
                "bounded LM residual <= clipped reference",
                excess.max(0.0),
                1e-12,
                format!("{} vs {}", bounded.lm.residual_norm, num(clipped)),
            );
        }
        if let Some(inter) = s.get("intermediates") {
            check_intermediates(ck, &ctx, m, &q, &qd, inter);
        }
    }
}

pub fn check_intermediates(
    ck: &mut Checker,
    ctx: &str,
    m: &HsaModel,
    q: &Vec3,
    qd: &Vec3,
    v: &Value,
) {
    let t = m.dynamics(q, qd);
    let k = m.ee_kinematics(q, qd);
    let jinv = k.j.try_inverse().unwrap();
    let mu = jinv.transpose() * (t.c - t.m * jinv * k.jdot);
    let Numerics::Reference { eps } = m.numerics().dynamics else {
        unreachable!()
    };
    let kappa = m.numerics().dynamics.effective_kappa(q[0]);
    // Away from κ = 0 the random-configuration tolerances apply; in the snap band the
    // README's eps-0.1 rule (1e-5), with the Coriolis noise bound for C and μ.
    let near0 = kappa.abs() < 0.8;
    let c_noise = if near0 {
        coriolis_noise(kappa, qd, U)
    } else {
        0.0
    };
    let jinv_norm = jinv.transpose().abs().row_sum().max();
    let pick = |far: f64| {
        if near0 {
            edge_kin_tol(eps).max(far)
        } else {
            far
        }
    };
    for (key, value) in v.as_object().unwrap() {
        let want = nums(value);
        let what = format!("intermediate {key}");
        match key.as_str() {
            "M" => ck.rel(ctx, &what, &rows(&t.m), &want, pick(TOL_M)),
            "Lambda" => {
                let lambda = jinv.transpose() * t.m * jinv;
                ck.rel(ctx, &what, &rows(&lambda), &want, pick(TOL_M));
            }
            "C" => ck.abs(
                ctx,
                &what,
                &rows(&t.c),
                &want,
                (pick(TOL_C) * max_abs(&want)).max(c_noise),
            ),
            "G" => ck.rel(ctx, &what, t.g.as_slice(), &want, pick(TOL_FORCES)),
            "K_q" => ck.rel(ctx, &what, m.elastic_force(q).as_slice(), &want, TOL_FORCES),
            "D" => ck.rel(ctx, &what, &rows(&m.damping_matrix()), &want, TOL_FORCES),
            "J" => ck.rel(ctx, &what, &rows(&k.j), &want, pick(TOL_KINEMATICS)),
            // The original forms J_B⁺ = M⁻¹JᵀΛ through the ill-conditioned M⁻¹.
            "JB_pinv" => ck.rel(ctx, &what, &rows(&jinv), &want, pick(TOL_TAU)),
            "Jdot" => ck.rel(ctx, &what, &rows(&k.jdot), &want, pick(TOL_C)),
            "mu_raw" | "mu_used" => {
                let zeroed = key == "mu_used" && q[0].abs() < 0.1;
                let got = if zeroed { vec![0.0; 9] } else { rows(&mu) };
                let tol = (pick(TOL_TAU) * max_abs(&want)).max(c_noise * jinv_norm);
                ck.abs(ctx, &what, &got, &want, tol);
            }
            other => ck
                .failures
                .push(format!("{ctx}: unknown intermediate {other}")),
        }
    }
}
