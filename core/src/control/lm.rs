//! Actuation inversion `φ_d = argmin_φ ½‖α(q, φ) − τ‖²` by Levenberg–Marquardt
//! (spec §6): 3 residuals, 2 unknowns, fixed-size and allocation-free.
//!
//! * [`LmVariant::Reference`] replays jaxopt's `LevenbergMarquardt` with its defaults
//!   (Madsen–Nielsen damping update, gradient-norm stop, first iteration always taken, no
//!   bounds) so φ_d and the iteration count equal the original's; the controller then clips.
//! * [`LmVariant::Bounded`] is a projected LM on the box `[0, φ_max]²`: iterates never leave
//!   the box, the step is solved on the free variables only (a variable at a bound whose
//!   gradient pushes outwards is held), and it stops on the projected-gradient norm.

use crate::model::{HsaModel, Mat2, Mat3x2, Vec2, Vec3};

/// Which LM the controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LmVariant {
    /// jaxopt's unbounded LM, then clip (the original).
    #[default]
    Reference,
    /// Projected LM that stays in `[0, φ_max]`.
    Bounded,
}

/// Stopping settings of the LM.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LmSettings {
    /// Iteration limit (jaxopt default 30).
    pub max_iterations: u32,
    /// Stop when `‖J_rᵀ r‖₂` (bounded: projected gradient) is at most this (jaxopt 1e-3).
    pub gradient_tol: f64,
    /// Initial damping `μ₀ = damping_parameter · max diag(J_rᵀ J_r)` (jaxopt 1e-6).
    pub damping_parameter: f64,
}

impl LmSettings {
    /// jaxopt's defaults (what the original ran).
    pub const REFERENCE: Self = Self {
        max_iterations: 30,
        gradient_tol: 1e-3,
        damping_parameter: 1e-6,
    };
    /// Tight settings for the bounded solver: the problem is tiny, so converge fully.
    pub const TIGHT: Self = Self {
        max_iterations: 30,
        gradient_tol: 1e-10,
        damping_parameter: 1e-6,
    };
}

impl Default for LmSettings {
    fn default() -> Self {
        Self::REFERENCE
    }
}

/// Why the LM stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LmStop {
    /// The (projected) gradient norm reached the tolerance.
    GradientTolerance,
    /// The iteration limit was reached first.
    MaxIterations,
    /// The predicted decrease fell below the floating-point resolution of the objective: a
    /// (constrained) stationary point to machine precision (bounded variant only).
    Stationary,
}

/// What one actuation inversion did.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LmReport {
    /// LM iterations performed.
    pub iterations: u32,
    /// `‖α(q, φ_d) − τ‖₂` at the returned φ_d (N·m / N mixed, as the original).
    pub residual_norm: f64,
    /// `‖J_rᵀ r‖₂` at φ_d: the original's `l2_optimality_error` (bounded: projected gradient).
    pub gradient_norm: f64,
    /// Why it stopped.
    pub stop: LmStop,
}

/// Residual `r(φ) = α(q, φ) − τ` and its Jacobian `∂α/∂φ`.
struct Problem<'a> {
    model: &'a HsaModel,
    q: &'a Vec3,
    tau: &'a Vec3,
}

impl Problem<'_> {
    #[inline]
    fn residual(&self, phi: &Vec2) -> Vec3 {
        self.model.actuation(self.q, phi) - self.tau
    }

    #[inline]
    fn jacobian(&self, phi: &Vec2) -> Mat3x2 {
        self.model.actuation_jacobian(self.q, phi)
    }
}

/// Solves `A h = b` for a symmetric 2×2 `A` directly; `None` if singular or non-finite.
#[inline]
fn solve2(a: &Mat2, b: &Vec2) -> Option<Vec2> {
    let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
    let h = Vec2::new(
        (a[(1, 1)] * b[0] - a[(0, 1)] * b[1]) / det,
        (a[(0, 0)] * b[1] - a[(1, 0)] * b[0]) / det,
    );
    (det != 0.0 && h.iter().all(|v| v.is_finite())).then_some(h)
}

const FACTOR_MAX: f64 = 4_294_967_296.0; // 2³², jaxopt's cap on μ and ν

/// jaxopt's `LevenbergMarquardt.run(φ₀)` with `solver = solve_cg` replaced by the exact 2×2
/// solve (CG on a 2×2 SPD system converges in two steps to the same h).
pub fn solve_reference(
    model: &HsaModel,
    q: &Vec3,
    tau: &Vec3,
    phi0: &Vec2,
    settings: &LmSettings,
) -> (Vec2, LmReport) {
    let pb = Problem { model, q, tau };
    let mut phi = *phi0;
    let mut r = pb.residual(&phi);
    let mut jr = pb.jacobian(&phi);
    let mut g = jr.transpose() * r;
    let jtj = jr.transpose() * jr;
    let mut mu = settings.damping_parameter * jtj[(0, 0)].max(jtj[(1, 1)]);
    let mut nu = 2.0;
    let mut value = 0.5 * r.norm_squared();
    let mut error = g.norm();
    let mut iterations = 0;
    // The first iteration always runs; then while error > tol and iter < maxiter.
    while iterations == 0 || (error > settings.gradient_tol && iterations < settings.max_iterations)
    {
        let jtj = jr.transpose() * jr;
        let a = jtj + Mat2::identity() * mu;
        let h = solve2(&a, &g).unwrap_or_else(Vec2::zeros);
        let delta = -h;
        let phi_new = phi + delta;
        let r_new = pb.residual(&phi_new);
        let value_new = 0.5 * r_new.norm_squared();
        let denom = 0.5 * delta.dot(&(delta * mu - g));
        let rho = (value - value_new) / denom;
        if rho > 0.0 {
            phi = phi_new;
            r = r_new;
            jr = pb.jacobian(&phi);
            g = jr.transpose() * r;
            mu *= (1.0 / 3.0_f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
        } else {
            mu = (mu * nu).min(FACTOR_MAX);
            nu = (2.0 * nu).min(FACTOR_MAX);
        }
        value = 0.5 * r.norm_squared();
        error = g.norm();
        iterations += 1;
    }
    let stop = if error <= settings.gradient_tol {
        LmStop::GradientTolerance
    } else {
        LmStop::MaxIterations
    };
    (
        phi,
        LmReport {
            iterations,
            residual_norm: r.norm(),
            gradient_norm: error,
            stop,
        },
    )
}

#[inline]
fn clip(phi: &Vec2, lo: &Vec2, hi: &Vec2) -> Vec2 {
    Vec2::new(phi[0].clamp(lo[0], hi[0]), phi[1].clamp(lo[1], hi[1]))
}

/// Projected LM on the box `[lo, hi]`, started at `phi0` clipped into the box.
pub fn solve_bounded(
    model: &HsaModel,
    q: &Vec3,
    tau: &Vec3,
    phi0: &Vec2,
    lo: &Vec2,
    hi: &Vec2,
    settings: &LmSettings,
) -> (Vec2, LmReport) {
    let pb = Problem { model, q, tau };
    let mut phi = clip(phi0, lo, hi);
    let mut r = pb.residual(&phi);
    let mut jr = pb.jacobian(&phi);
    let mut g = jr.transpose() * r;
    let jtj0 = jr.transpose() * jr;
    let mut mu = settings.damping_parameter * jtj0[(0, 0)].max(jtj0[(1, 1)]).max(f64::MIN_POSITIVE);
    let mut nu = 2.0;
    let projected_gradient = |phi: &Vec2, g: &Vec2| (phi - clip(&(phi - g), lo, hi)).norm();
    let mut pg = projected_gradient(&phi, &g);
    let mut iterations = 0;
    let mut stop = LmStop::MaxIterations;
    while iterations < settings.max_iterations {
        if pg <= settings.gradient_tol {
            stop = LmStop::GradientTolerance;
            break;
        }
        iterations += 1;
        let jtj = jr.transpose() * jr;
        // Hold variables at a bound whose descent direction points out of the box, then also
        // those the LM step would push through their bound (projected-Newton active set).
        let mut free =
            [0, 1].map(|i| !((phi[i] <= lo[i] && g[i] > 0.0) || (phi[i] >= hi[i] && g[i] < 0.0)));
        let mut h = Vec2::zeros();
        for _pass in 0..2 {
            let mut a = jtj + Mat2::identity() * mu;
            let mut b = g;
            for i in 0..2 {
                if !free[i] {
                    a[(i, 1 - i)] = 0.0;
                    a[(1 - i, i)] = 0.0;
                    a[(i, i)] = 1.0;
                    b[i] = 0.0;
                }
            }
            h = solve2(&a, &b).unwrap_or_else(Vec2::zeros);
            let mut changed = false;
            for i in 0..2 {
                let next = phi[i] - h[i];
                if free[i]
                    && ((phi[i] <= lo[i] && next < lo[i]) || (phi[i] >= hi[i] && next > hi[i]))
                {
                    free[i] = false;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let candidate = clip(&(phi - h), lo, hi);
        let delta = candidate - phi;
        let predicted = -(g.dot(&delta) + 0.5 * delta.dot(&(jtj * delta)));
        let step_vanished = delta.norm() <= f64::EPSILON * (1.0 + phi.norm());
        if predicted.is_nan() || step_vanished {
            stop = LmStop::Stationary;
            break;
        }
        if predicted <= 0.0 {
            // The projection bent the step out of descent: shorten it (towards the projected
            // gradient) by raising μ.
            mu = (mu * nu).min(FACTOR_MAX);
            nu = (2.0 * nu).min(FACTOR_MAX);
            continue;
        }
        // Below this the decrease cannot be verified in floating point: converged to the
        // resolution of the objective.
        if predicted <= 8.0 * f64::EPSILON * 0.5 * r.norm_squared() {
            stop = LmStop::Stationary;
            break;
        }
        let r_new = pb.residual(&candidate);
        // ½(|r|² − |r⁺|²) as a product: no cancellation between two nearly equal squares, so
        // the ratio test still works when the decrease is below F's rounding (near the optimum
        // of a non-zero-residual problem).
        let actual = 0.5 * (r - r_new).dot(&(r + r_new));
        let rho = actual / predicted;
        if rho > 0.0 {
            phi = candidate;
            r = r_new;
            jr = pb.jacobian(&phi);
            g = jr.transpose() * r;
            pg = projected_gradient(&phi, &g);
            mu *= (1.0 / 3.0_f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
        } else {
            mu = (mu * nu).min(FACTOR_MAX);
            nu = (2.0 * nu).min(FACTOR_MAX);
        }
    }
    if stop == LmStop::MaxIterations && pg <= settings.gradient_tol {
        stop = LmStop::GradientTolerance;
    }
    (
        phi,
        LmReport {
            iterations,
            residual_norm: r.norm(),
            gradient_norm: pg,
            stop,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{HsaParams, ModelNumerics};

    fn model() -> HsaModel {
        HsaModel::new(HsaParams::default(), ModelNumerics::EXACT).unwrap()
    }

    #[test]
    fn reference_lm_recovers_an_exactly_reachable_torque() {
        let m = model();
        let q = Vec3::new(2.0, -0.01, 0.3);
        let phi_true = Vec2::new(1.3, 2.1);
        let tau = m.actuation(&q, &phi_true);
        let (phi, rep) = solve_reference(&m, &q, &tau, &Vec2::new(1.0, 1.0), &LmSettings::TIGHT);
        assert!((phi - phi_true).norm() < 1e-9, "{phi:?}");
        assert_eq!(rep.stop, LmStop::GradientTolerance);
        assert!(rep.residual_norm < 1e-9);
    }

    #[test]
    fn bounded_lm_stays_in_the_box_and_beats_clipping() {
        let m = model();
        let q = Vec3::new(6.0, -0.04, 0.4);
        let phi_max = m.params().phi_max_rad[0];
        // A torque that asks for φ₂ beyond φ_max.
        let tau = m.actuation(&q, &Vec2::new(1.5, 4.0)) + Vec3::new(0.0, 0.01, 0.0);
        let (lo, hi) = (Vec2::zeros(), Vec2::new(phi_max, phi_max));
        let (phi_b, rep) = solve_bounded(
            &m,
            &q,
            &tau,
            &Vec2::new(3.0, 3.0),
            &lo,
            &hi,
            &LmSettings::TIGHT,
        );
        assert!(phi_b.iter().all(|&p| (0.0..=phi_max).contains(&p)));
        assert!(
            (phi_b[1] - phi_max).abs() < 1e-15,
            "upper bound active: {phi_b:?}"
        );
        let (phi_u, _) = solve_reference(&m, &q, &tau, &Vec2::new(3.0, 3.0), &LmSettings::TIGHT);
        let clipped = clip(&phi_u, &lo, &hi);
        let res_clip = (m.actuation(&q, &clipped) - tau).norm();
        assert!(
            rep.residual_norm <= res_clip + 1e-12,
            "{} vs {res_clip}",
            rep.residual_norm
        );
        assert_ne!(rep.stop, LmStop::MaxIterations);
    }
}
