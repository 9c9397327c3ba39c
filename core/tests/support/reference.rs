//! The reference vectors' reader for `reference.rs`: where they are, JSON → model types, the
//! `Checker` that collects every comparison, the tolerances (README table) and the noise bounds
//! where the original's own values carry rounding noise, and the original's parameters.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;
use softbci_core::control::ControlInput;
use softbci_core::model::{
    HsaModel, HsaParams, Mat2, Mat3, ModelNumerics, Numerics, Pose, Vec2, Vec3,
};

// ------------------------------------------------------------------------------------------------
// Tolerances (README table). Relative errors are against the largest absolute reference entry.

/// FK, J, backbone/rod/platform poses.
pub const TOL_KINEMATICS: f64 = 1e-12;
/// IK round trip, absolute.
pub const TOL_IK_ABS: f64 = 1e-9;
/// M at |κ| ≥ 0.8 (Reference, eps 1e-2).
pub const TOL_M: f64 = 1e-10;
/// C, C q̇, J̇.
pub const TOL_C: f64 = 1e-8;
/// G, K q, D q̇, α, ∂α/∂φ.
pub const TOL_FORCES: f64 = 1e-12;
/// Forward dynamics.
pub const TOL_QDDOT: f64 = 1e-8;
/// `exact_mpmath` values (Exact mode): M, G, J, x_ee.
pub const TOL_EXACT: f64 = 1e-9;
/// `exact_mpmath` C.
pub const TOL_EXACT_C: f64 = 1e-8;
/// κ≈0 cases at eps 0.1.
pub const TOL_EPS01: f64 = 1e-5;
/// κ≈0 cases at eps 1e-2: M, C (and μ, built from them).
pub const TOL_EPS001_MC: f64 = 5e-3;
/// κ≈0 cases at eps 1e-2: G, x_ee, J (and J̇).
pub const TOL_EPS001_KIN: f64 = 1e-6;
/// Controller τ, f, e (both laws).
pub const TOL_TAU: f64 = 1e-9;
/// LM φ and optimality error, absolute.
pub const TOL_PHI_ABS: f64 = 1e-8;
/// Closed loop ×30 damping, reference integrator, m at every sample.
pub const TOL_LOOP_REF_M: f64 = 1e-6;
/// Closed loop ×30 damping, fast integrator, m at every sample.
pub const TOL_LOOP_FAST_M: f64 = 1e-4;
/// Nominal damping: mean position over the last second, m.
pub const TOL_LOOP_NOMINAL_MEAN_M: f64 = 0.2e-3;
/// Nominal damping: RMS position deviation over the run, m.
pub const TOL_LOOP_NOMINAL_RMS_M: f64 = 1e-3;
/// Exact static solve vs `x_ee_static_newton`, m.
pub const TOL_STATIC_M: f64 = 1e-9;
/// Static solve vs the 2 s rollouts `x_ee_ss`, m.
pub const TOL_ROLLOUT_M: f64 = 0.25e-3;

// ------------------------------------------------------------------------------------------------
// Reference-value noise where the README does not give a number.
//
// The original evaluates closed forms with 1/κ, 1/κ², 1/κ³ in float64. Where κ is near 0 its
// own values carry cancellation noise far above the README's tolerances (e.g. J₀₀ at κ = 1e-6
// is −0.0048828125 instead of −0.0049236: a quantised value). Those values are compared
// with a bound on that noise instead: the rounding error of a term of size |ξ|/κⁿ is about
// u·|ξ|/κⁿ, u = 2.2e-16; we allow 8× that (n = 1 for positions, 2 for J, 3 for J̇), and
// never less than the README tolerance. M, C, G, μ at eps 1e-6 are not compared (README).
// Measured on the visible vectors: c = 1.1 (x), 0.6 (J), 2.3 (J̇) — 8 keeps a margin of 3.5
// over the worst without allowing more than a few roundings of each 1/κⁿ term.

pub const U: f64 = f64::EPSILON;
/// Unit roundoff of the 80-digit mpmath evaluations.
pub const U_MPMATH: f64 = 1e-80;

/// How many roundings of a 1/κⁿ term the κ ≈ 0 kinematics bound allows (see above).
pub const KINEMATICS_NOISE_ROUNDINGS: f64 = 8.0;

pub fn noise_abs(kappa_eff: f64, order: i32, scale: f64) -> f64 {
    KINEMATICS_NOISE_ROUNDINGS * U * scale / kappa_eff.abs().powi(order)
}

/// Noise of the original's Coriolis matrix near κ = 0 (its closed form has 1/κ⁵ terms).
///
/// The README's 5e-3 for C at eps 1e-2 cannot be met by a correct implementation: there the
/// original's C₀₀ is 7.98e-7 while the true value at κ = 0.01 is 5.4579e-8 (checked with an
/// independent 60-digit quadrature + Christoffel evaluation, which agrees with ours to 12
/// digits). The error behaves like `c·u·|q̇|/κ⁵` with c ≈ 0.7 (κ = 0.01) … 2 (κ = 0.1); the
/// same holds for the 80-digit `exact_mpmath` C at κ = 1e-15. We allow c = 64.
pub fn coriolis_noise(kappa_eff: f64, qd: &Vec3, unit_roundoff: f64) -> f64 {
    64.0 * unit_roundoff * qd.abs().max() / kappa_eff.abs().powi(5)
}

// ------------------------------------------------------------------------------------------------

/// `$SOFTBCI_REFERENCE_DIR` (a relative path from the workspace root), else `reference/` in
/// `$SOFTBCI_SHARED_DIR` (the shared folder every other data test reads, taken as they take it:
/// a relative path from the test's working directory), else `../shared/reference` beside the
/// workspace root (as in CI).
pub fn reference_dir() -> PathBuf {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    reference_dir_from(
        &workspace,
        std::env::var_os("SOFTBCI_REFERENCE_DIR"),
        std::env::var_os("SOFTBCI_SHARED_DIR"),
    )
}

/// [`reference_dir`] with the workspace root and the two variables given.
pub fn reference_dir_from(
    workspace: &Path,
    reference: Option<std::ffi::OsString>,
    shared: Option<std::ffi::OsString>,
) -> PathBuf {
    let from_workspace = |d: std::ffi::OsString| {
        if Path::new(&d).is_absolute() {
            PathBuf::from(d)
        } else {
            workspace.join(d)
        }
    };
    let dir = match (reference, shared) {
        (Some(d), _) => from_workspace(d),
        (None, Some(s)) => PathBuf::from(s).join("reference"),
        (None, None) => workspace.join("../shared/reference"),
    };
    dir.canonicalize().unwrap_or(dir)
}

pub fn nums(v: &Value) -> Vec<f64> {
    match v {
        Value::Number(n) => vec![n.as_f64().unwrap()],
        Value::Array(a) => a.iter().flat_map(nums).collect(),
        other => panic!("expected numbers, got {other}"),
    }
}

pub fn num(v: &Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("expected a number, got {v}"))
}

pub fn vec2(v: &Value) -> Vec2 {
    let n = nums(v);
    assert_eq!(n.len(), 2, "expected 2 numbers, got {v}");
    Vec2::new(n[0], n[1])
}

pub fn vec3(v: &Value) -> Vec3 {
    let n = nums(v);
    assert_eq!(n.len(), 3, "expected 3 numbers, got {v}");
    Vec3::new(n[0], n[1], n[2])
}

/// The `inputs` of a `controller_evals.json` sample.
pub fn control_input(i: &Value) -> ControlInput {
    ControlInput {
        q: vec3(&i["q"]),
        q_dot: vec3(&i["qdot"]),
        x_ee: vec3(&i["x_ee"]),
        x_ee_dot: vec3(&i["xdot_ee"]),
        phi_rad: vec2(&i["phi_current"]),
        p_des_m: vec2(&i["x_at"]),
    }
}

pub fn mat2(v: &Value) -> Mat2 {
    let n = nums(v);
    assert_eq!(n.len(), 4, "expected 2×2, got {v}");
    Mat2::from_row_slice(&n)
}

/// Row-major flattening of a matrix (reference files are row-major nested lists).
pub fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<f64> {
    (0..R)
        .flat_map(|i| (0..C).map(move |j| m[(i, j)]))
        .collect()
}

pub fn pose_vec(p: &Pose) -> Vec<f64> {
    vec![p.x_m, p.y_m, p.theta_rad]
}

pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Collects comparisons, failures and the worst error per quantity.
#[derive(Default)]
pub struct Checker {
    pub cases: usize,
    pub comparisons: usize,
    pub failures: Vec<String>,
    /// quantity → (worst error / tolerance, context).
    pub worst: BTreeMap<String, (f64, String)>,
}

impl Checker {
    pub fn record(&mut self, ctx: &str, what: &str, err: f64, tol: f64, detail: String) {
        self.comparisons += 1;
        let ratio = if err.is_nan() {
            f64::INFINITY
        } else {
            err / tol
        };
        let entry = self
            .worst
            .entry(what.to_string())
            .or_insert((0.0, String::new()));
        if ratio > entry.0 {
            *entry = (ratio, ctx.to_string());
        }
        if err.is_nan() || err > tol {
            self.failures.push(format!(
                "{ctx}: {what} error {err:.3e} > tolerance {tol:.1e} ({detail})"
            ));
        }
    }

    /// Relative to the largest absolute entry of `want` (absolute if that is 0).
    pub fn rel(&mut self, ctx: &str, what: &str, got: &[f64], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len(), "{ctx}: {what} length");
        let scale = max_abs(want);
        let diff = got
            .iter()
            .zip(want)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        let err = if scale > 0.0 { diff / scale } else { diff };
        self.record(ctx, what, err, tol, format!("got {got:?}, want {want:?}"));
    }

    /// Absolute, largest entry.
    pub fn abs(&mut self, ctx: &str, what: &str, got: &[f64], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len(), "{ctx}: {what} length");
        let diff = got
            .iter()
            .zip(want)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        self.record(ctx, what, diff, tol, format!("got {got:?}, want {want:?}"));
    }

    /// Each entry within its own absolute bound.
    pub fn abs_each(&mut self, ctx: &str, what: &str, got: &[f64], want: &[f64], tol: &[f64]) {
        assert_eq!(got.len(), want.len(), "{ctx}: {what} length");
        let ratio = got
            .iter()
            .zip(want)
            .zip(tol)
            .fold(0.0_f64, |m, ((a, b), t)| m.max((a - b).abs() / t));
        self.record(
            ctx,
            what,
            ratio,
            1.0,
            format!("got {got:?}, want {want:?}, tol {tol:?}"),
        );
    }
}

// ------------------------------------------------------------------------------------------------
// Parameters

/// Builds `HsaParams` from the original's parameter dict (per-rod arrays of shape (1, 2)).
pub fn params_from_json(p: &Value) -> HsaParams {
    let s = |k: &str| nums(&p[k])[0];
    let pair = |k: &str| {
        let n = nums(&p[k]);
        [n[0], n[1]]
    };
    let n3 = |k: &str| {
        let n = nums(&p[k]);
        [n[0], n[1], n[2]]
    };
    assert_eq!(s("th0"), 0.0, "only th0 = 0 is supported");
    HsaParams {
        l_m: s("l"),
        lpc_m: s("lpc"),
        ldc_m: s("ldc"),
        rout_m: pair("rout"),
        rin_m: pair("rin"),
        roff_m: pair("roff"),
        handedness: pair("h"),
        kappa_b_eq: pair("kappa_b_eq"),
        sigma_sh_eq: pair("sigma_sh_eq"),
        sigma_a_eq: pair("sigma_a_eq"),
        pcudim_m: n3("pcudim"),
        rhor_kg_m3: pair("rhor"),
        rhop_kg_m3: s("rhop"),
        rhoec_kg_m3: s("rhoec"),
        gravity_m_s2: pair("g"),
        s_b_hat: pair("S_b_hat"),
        s_sh_hat: pair("S_sh_hat"),
        s_a_hat: pair("S_a_hat"),
        s_b_sh: pair("S_b_sh"),
        c_s_b: pair("C_S_b"),
        c_s_sh: pair("C_S_sh"),
        c_s_a: pair("C_S_a"),
        c_varepsilon: pair("C_varepsilon"),
        zeta_b: pair("zetab"),
        zeta_sh: pair("zetash"),
        zeta_a: pair("zetaa"),
        phi_max_rad: pair("phi_max"),
        chiee_off: n3("chiee_off"),
        mpl_kg: s("mpl"),
        cog_pl_m: pair("CoGpl"),
    }
}

pub fn param_values(p: &HsaParams) -> Vec<f64> {
    let v = serde_json::to_value(p).unwrap();
    let obj = v.as_object().unwrap();
    obj.values().flat_map(nums).collect()
}

pub fn model(params: &HsaParams, numerics: ModelNumerics) -> HsaModel {
    HsaModel::new(params.clone(), numerics).unwrap()
}

pub fn kin(eps: f64) -> Numerics {
    Numerics::Reference { eps }
}

/// μ = Λ(J M⁻¹ C − J̇) of the operational-space formulation, computed as J⁻ᵀ(C − M J⁻¹ J̇).
pub fn op_space_mu(m: &HsaModel, q: &Vec3, qd: &Vec3) -> Mat3 {
    let t = m.dynamics(q, qd);
    let k = m.ee_kinematics(q, qd);
    let jinv = k.j.try_inverse().unwrap();
    jinv.transpose() * (t.c - t.m * jinv * k.jdot)
}
