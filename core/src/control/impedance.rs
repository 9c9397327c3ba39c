//! The Cartesian impedance controller with nonlinear actuation inversion (spec §5).

use super::ControlError;
use super::gains::ImpedanceGains;
use super::lm::{self, LmReport, LmSettings, LmVariant};
use crate::model::{HsaModel, HsaParams, Mat2x3, Mat3, ModelNumerics, Numerics, Vec2, Vec3};

/// Which impedance law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LawVariant {
    /// As the original code: Λ, μ, J_B⁺ from the square 3×3 pose Jacobian, then sliced.
    #[default]
    Reference3x3,
    /// The paper's equation with the 2×3 positional Jacobian throughout.
    Paper2x3,
}

/// Controller options.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ControllerConfig {
    /// Impedance law.
    pub law: LawVariant,
    /// Actuation inversion.
    pub lm: LmVariant,
    /// LM stopping settings.
    pub lm_settings: LmSettings,
    /// How J, J̇, M, C, G are evaluated (the original: `Reference { eps: 0.1 }`).
    pub numerics: Numerics,
    /// μ is set to zero for `|κ| <` this, 1/m (the original: 0.1).
    pub mu_zero_below_per_m: f64,
}

impl ControllerConfig {
    /// The original controller (3×3 law, jaxopt LM then clip, ε = 0.1, μ zeroed below 0.1).
    pub const REFERENCE: Self = Self {
        law: LawVariant::Reference3x3,
        lm: LmVariant::Reference,
        lm_settings: LmSettings::REFERENCE,
        numerics: Numerics::Reference { eps: 0.1 },
        mu_zero_below_per_m: 0.1,
    };

    /// The reference law with the box-bounded LM, converged tightly.
    pub const BOUNDED: Self = Self {
        lm: LmVariant::Bounded,
        lm_settings: LmSettings::TIGHT,
        ..Self::REFERENCE
    };
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self::REFERENCE
    }
}

/// One control tick's input (base frame, SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput {
    /// Configuration q.
    pub q: Vec3,
    /// Configuration velocity q̇.
    pub q_dot: Vec3,
    /// End-effector pose χ_ee = (x, y, θ) (m, m, rad).
    pub x_ee: Vec3,
    /// End-effector velocity χ̇_ee.
    pub x_ee_dot: Vec3,
    /// Present actuation φ (rad): the LM's starting point.
    pub phi_rad: Vec2,
    /// Attractor position p_des (m).
    pub p_des_m: Vec2,
}

/// One control tick's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Command `clip(h ⊙ φ_d, 0, φ_max)`, rad.
    pub phi_cmd_rad: Vec2,
    /// LM result before saturation, rad.
    pub phi_unsat_rad: Vec2,
    /// Generalized torque τ = J_pᵀ f + G + K (+ law terms).
    pub tau: Vec3,
    /// Cartesian force f, N.
    pub f_n: Vec2,
    /// Position error e = p_des − p, m.
    pub e_m: Vec2,
    /// LM report.
    pub lm: LmReport,
    /// Whether μ was zeroed (|κ| below the threshold).
    pub mu_zeroed: bool,
}

/// Steps 1–6 of the law: torque, Cartesian force and error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueOutput {
    /// Generalized torque τ.
    pub tau: Vec3,
    /// Cartesian force f, N (τ = J_pᵀ f + G + K).
    pub f_n: Vec2,
    /// Position error e = p_des − p, m.
    pub e_m: Vec2,
    /// Whether μ was zeroed.
    pub mu_zeroed: bool,
}

/// The Cartesian impedance controller. Stateless between ticks apart from its settings; the
/// tick is allocation-free.
#[derive(Debug, Clone, PartialEq)]
pub struct ImpedanceController {
    model: HsaModel,
    gains: ImpedanceGains,
    config: ControllerConfig,
    lo: Vec2,
    hi: Vec2,
    handedness: Vec2,
}

fn check(field: &'static str, v: &[f64]) -> Result<(), ControlError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ControlError::NonFinite { field })
    }
}

impl ImpedanceController {
    /// Builds a controller for the robot `params`.
    ///
    /// # Errors
    ///
    /// [`ControlError::Model`] for invalid parameters or ε, [`ControlError::BadConfig`] for a
    /// negative or non-finite μ threshold or LM tolerance.
    pub fn new(
        params: HsaParams,
        gains: ImpedanceGains,
        config: ControllerConfig,
    ) -> Result<Self, ControlError> {
        if !(config.mu_zero_below_per_m.is_finite() && config.mu_zero_below_per_m >= 0.0) {
            return Err(ControlError::BadConfig {
                field: "mu_zero_below_per_m",
            });
        }
        if !(config.lm_settings.gradient_tol.is_finite()
            && config.lm_settings.gradient_tol >= 0.0
            && config.lm_settings.damping_parameter.is_finite()
            && config.lm_settings.damping_parameter > 0.0)
        {
            return Err(ControlError::BadConfig {
                field: "lm_settings",
            });
        }
        let numerics = ModelNumerics {
            kinematics: config.numerics,
            dynamics: config.numerics,
        };
        let lo = Vec2::zeros();
        let hi = Vec2::from(params.phi_max_rad);
        let handedness = Vec2::from(params.handedness);
        let model = HsaModel::new(params, numerics)?;
        Ok(Self {
            model,
            gains,
            config,
            lo,
            hi,
            handedness,
        })
    }

    /// The original controller with the paper's BCI gains for the paper's robot.
    pub fn reference() -> Result<Self, ControlError> {
        Self::new(
            HsaParams::fpu_with_end_effector(),
            ImpedanceGains::paper_bci(),
            ControllerConfig::REFERENCE,
        )
    }

    /// The controller's model (its numerics are the controller's).
    pub fn model(&self) -> &HsaModel {
        &self.model
    }

    /// Current gains.
    pub fn gains(&self) -> &ImpedanceGains {
        &self.gains
    }

    /// Replaces the gains (already validated SPD by construction of [`ImpedanceGains`]).
    pub fn set_gains(&mut self, gains: ImpedanceGains) {
        self.gains = gains;
    }

    /// Options.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Generalized torque τ, Cartesian force f and error e (steps 1–6 of spec §5.1).
    ///
    /// # Errors
    ///
    /// [`ControlError::NonFinite`] for non-finite inputs, [`ControlError::Singular`] if J or M
    /// cannot be inverted.
    pub fn torque(&self, input: &ControlInput) -> Result<TorqueOutput, ControlError> {
        check("q", input.q.as_slice())?;
        check("q_dot", input.q_dot.as_slice())?;
        check("x_ee", input.x_ee.as_slice())?;
        check("x_ee_dot", input.x_ee_dot.as_slice())?;
        check("p_des_m", input.p_des_m.as_slice())?;
        let (q, qd) = (&input.q, &input.q_dot);
        let p = input.x_ee.fixed_rows::<2>(0).into_owned();
        let pd = input.x_ee_dot.fixed_rows::<2>(0).into_owned();
        let e = input.p_des_m - p;
        let dy = self.model.dynamics(q, qd);
        let kin = self.model.ee_kinematics(q, qd);
        let d = self.model.damping_matrix();
        let dqd = d * qd;
        let mu_zeroed = q[0].abs() < self.config.mu_zero_below_per_m;
        let jp: Mat2x3 = kin.j.fixed_rows::<2>(0).into_owned();
        let kp_e = self.gains.kp() * e - self.gains.kd() * pd;
        let (tau, f) = match self.config.law {
            LawVariant::Reference3x3 => {
                // With J square, Λ = J⁻ᵀ M J⁻¹, J_B⁺ = M⁻¹JᵀΛ = J⁻¹ and
                // μ = Λ(J M⁻¹ C − J̇) = J⁻ᵀ(C − M J⁻¹ J̇): no M⁻¹ is needed.
                let jinv = kin
                    .j
                    .try_inverse()
                    .ok_or(ControlError::Singular { what: "J" })?;
                let jinv_t = jinv.transpose();
                let mut f = kp_e + jinv_t.fixed_rows::<2>(0) * dqd;
                if !mu_zeroed {
                    let mu = jinv_t * (dy.c - dy.m * jinv * kin.jdot);
                    let proj = Mat3::identity() - jinv.fixed_columns::<2>(0) * jp;
                    f += mu.fixed_rows::<2>(0) * (proj * qd);
                }
                (jp.transpose() * f, f)
            }
            LawVariant::Paper2x3 => {
                let chol =
                    dy.m.cholesky()
                        .ok_or(ControlError::Singular { what: "M" })?;
                let x = chol.solve(&jp.transpose()); // M⁻¹ J_pᵀ, 3×2
                let lambda = (jp * x)
                    .try_inverse()
                    .ok_or(ControlError::Singular { what: "Λ_p" })?;
                let jb = x * lambda; // J_pB⁺, 3×2
                let mut f = kp_e + jb.transpose() * dqd;
                if !mu_zeroed {
                    let jdp: Mat2x3 = kin.jdot.fixed_rows::<2>(0).into_owned();
                    let mu = lambda * (x.transpose() * dy.c - jdp);
                    f += mu * ((Mat3::identity() - jb * jp) * qd);
                }
                (jp.transpose() * f, f)
            }
        };
        let tau = tau + dy.g + self.model.elastic_force(q);
        check("tau", tau.as_slice())?;
        Ok(TorqueOutput {
            tau,
            f_n: f,
            e_m: e,
            mu_zeroed,
        })
    }

    /// One control tick: τ, then the actuation inversion, then saturation.
    ///
    /// # Errors
    ///
    /// [`ControlError`] for non-finite inputs or a singular model; the previous command
    /// should then stay in force.
    pub fn step(&self, input: &ControlInput) -> Result<ControlOutput, ControlError> {
        check("phi_rad", input.phi_rad.as_slice())?;
        let TorqueOutput {
            tau,
            f_n,
            e_m,
            mu_zeroed,
        } = self.torque(input)?;
        let (phi, report) = match self.config.lm {
            LmVariant::Reference => lm::solve_reference(
                &self.model,
                &input.q,
                &tau,
                &input.phi_rad,
                &self.config.lm_settings,
            ),
            LmVariant::Bounded => lm::solve_bounded(
                &self.model,
                &input.q,
                &tau,
                &input.phi_rad,
                &self.lo,
                &self.hi,
                &self.config.lm_settings,
            ),
        };
        check("phi_unsat", phi.as_slice())?;
        let signed = self.handedness.component_mul(&phi);
        let phi_cmd = Vec2::new(
            signed[0].clamp(self.lo[0], self.hi[0]),
            signed[1].clamp(self.lo[1], self.hi[1]),
        );
        Ok(ControlOutput {
            phi_cmd_rad: phi_cmd,
            phi_unsat_rad: phi,
            tau,
            f_n,
            e_m,
            lm: report,
            mu_zeroed,
        })
    }
}
