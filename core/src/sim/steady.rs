//! Steady state for a constant actuation φ (spec §7.2).
//!
//! * [`solve_static`]: the exact equilibrium `G(q) + K(q) = α(q, φ)` by damped Newton with
//!   the analytic Jacobian (∂G/∂q from the second derivatives of the body points). This is
//!   what the workspace, the setpoint generator and `Plant::steady_state` use.
//! * [`steady_state_rollout`]: the original's procedure, integrating from rest with φ held
//!   and taking the final state (not fully settled after 2 s for bent poses).

use super::SimError;
use super::plant::{Integrator, Plant, PlantConfig, PlantState};
use crate::model::{HsaModel, HsaParams, ModelNumerics, Pose, Vec2, Vec3};

/// Options of the static Newton solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticOptions {
    /// Iteration limit.
    pub max_iterations: u32,
    /// Converged when the max-abs residual (N·m / N) is at most this.
    pub residual_tol: f64,
    /// Starting configuration; `None` starts from the linearized solution about q = 0.
    pub initial: Option<Vec3>,
}

impl Default for StaticOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            residual_tol: 1e-13,
            initial: None,
        }
    }
}

/// A static equilibrium.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticSolution {
    /// Equilibrium configuration.
    pub q: Vec3,
    /// End-effector pose there.
    pub pose: Pose,
    /// Max-abs residual `|G + K − α|∞` at q.
    pub residual: f64,
    /// Newton iterations taken.
    pub iterations: u32,
}

/// Solves `G(q) + K(q) = α(q, φ)` for q with `model`'s dynamics numerics.
///
/// # Errors
///
/// [`SimError::NonFinite`] for a non-finite φ, [`SimError::NoConvergence`] if the residual
/// does not reach the tolerance, [`SimError::Singular`] if the Jacobian is singular.
pub fn solve_static(
    model: &HsaModel,
    phi: &Vec2,
    opts: &StaticOptions,
) -> Result<StaticSolution, SimError> {
    if !phi.iter().all(|v| v.is_finite()) {
        return Err(SimError::NonFinite { field: "phi" });
    }
    let norm = |r: &Vec3| r.abs().max();
    let mut q = match opts.initial {
        Some(q0) => q0,
        None => {
            let s = model.static_jacobian(&Vec3::zeros(), phi);
            let lu = s.jacobian.lu();
            -lu.solve(&s.residual).ok_or(SimError::Singular {
                what: "static Jacobian",
            })?
        }
    };
    let mut s = model.static_jacobian(&q, phi);
    let mut iterations = 0;
    while norm(&s.residual) > opts.residual_tol && iterations < opts.max_iterations {
        iterations += 1;
        let step = s
            .jacobian
            .lu()
            .solve(&(-s.residual))
            .ok_or(SimError::Singular {
                what: "static Jacobian",
            })?;
        // Backtrack until the residual decreases (full Newton steps near the root).
        let r0 = norm(&s.residual);
        let mut lambda = 1.0;
        loop {
            let candidate = q + step * lambda;
            let sc = model.static_jacobian(&candidate, phi);
            if norm(&sc.residual) < r0 || lambda < 1e-4 {
                q = candidate;
                s = sc;
                break;
            }
            lambda *= 0.5;
        }
    }
    let residual = norm(&s.residual);
    if residual.is_nan() || residual > opts.residual_tol {
        return Err(SimError::NoConvergence {
            residual,
            iterations,
        });
    }
    Ok(StaticSolution {
        q,
        pose: model.fk_ee(&q),
        residual,
        iterations,
    })
}

/// Settings of a steady-state rollout (the original's `simulate_steady_state`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutSettings {
    /// Integrator.
    pub integrator: Integrator,
    /// Fixed step, s.
    pub dt_secs: f64,
    /// Duration from rest, s.
    pub duration_secs: f64,
    /// Factor on the nominal damping.
    pub damping_multiplier: f64,
    /// Plant numerics.
    pub numerics: ModelNumerics,
}

impl RolloutSettings {
    /// The workspace figure: Tsit5 at 7e-5 s, 2 s, damping ×5, dynamics ε = 1e-2.
    pub const WORKSPACE_FIGURE: Self = Self {
        integrator: Integrator::Tsit5,
        dt_secs: 7e-5,
        duration_secs: 2.0,
        damping_multiplier: 5.0,
        numerics: ModelNumerics::REFERENCE_PLANT,
    };
    /// The BCI setpoint node: Tsit5 at 8e-5 s, 30 s, damping ×10.
    pub const SETPOINT_NODE: Self = Self {
        integrator: Integrator::Tsit5,
        dt_secs: 8e-5,
        duration_secs: 30.0,
        damping_multiplier: 10.0,
        numerics: ModelNumerics::REFERENCE_PLANT,
    };
}

/// Integrates from rest with φ held for the whole duration and returns the final state.
///
/// # Errors
///
/// [`SimError`] for invalid settings or a numerical failure.
pub fn steady_state_rollout(
    params: &HsaParams,
    phi: &Vec2,
    settings: &RolloutSettings,
) -> Result<PlantState, SimError> {
    let mut plant = Plant::new(
        params.clone(),
        PlantConfig {
            numerics: settings.numerics,
            damping_multiplier: settings.damping_multiplier,
            integrator: settings.integrator,
            internal_dt_secs: settings.dt_secs,
        },
    )?;
    plant.step(phi, settings.duration_secs)?;
    Ok(*plant.state())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_solution_is_an_equilibrium_of_the_dynamics() {
        let model = HsaModel::new(HsaParams::default(), ModelNumerics::EXACT).unwrap();
        for phi in [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(0.2, 3.4),
        ] {
            let sol = solve_static(&model, &phi, &StaticOptions::default()).unwrap();
            let qdd = model
                .forward_dynamics(
                    &sol.q,
                    &Vec3::zeros(),
                    &phi,
                    &model.damping_matrix(),
                    &Vec3::zeros(),
                )
                .unwrap();
            assert!(qdd.abs().max() < 1e-6, "q̈ = {qdd:?} at {phi:?}");
            assert!(sol.iterations < 20);
        }
        assert!(
            solve_static(&model, &Vec2::new(f64::NAN, 0.0), &StaticOptions::default()).is_err()
        );
    }
}
