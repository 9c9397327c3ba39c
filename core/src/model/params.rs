//! Physical parameters of the planar HSA robot (one constant-strain segment, two virtual rods).
//!
//! Values and meaning follow `shared/spec/hsa-model.md` §2 (`PARAMS_FPU_CONTROL` of jsrm, with or
//! without the 18 g end-effector attachment). Per-rod arrays hold rod 1 (`roff < 0`) first.
//! Densities and stiffnesses of a virtual rod already include the factor 2 of the physical rod
//! pair it stands for.

use super::ModelError;

/// Parameters of the planar HSA robot, SI units (m, kg, s, rad).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct HsaParams {
    /// Length of the deformable (HSA) part of the rods, m (`l`).
    pub l_m: f64,
    /// Rigid proximal cap length, base plate → start of the backbone, m (`lpc`).
    pub lpc_m: f64,
    /// Rigid distal cap length, end of the backbone → platform, m (`ldc`).
    pub ldc_m: f64,
    /// Rod outer radius, m (`rout`).
    pub rout_m: [f64; 2],
    /// Rod inner radius, m (`rin`).
    pub rin_m: [f64; 2],
    /// Lateral offset of each virtual rod from the virtual backbone, m (`roff`).
    pub roff_m: [f64; 2],
    /// Handedness of each virtual rod in the control model (`h`, ±1).
    pub handedness: [f64; 2],
    /// Rest bending strain of each rod, 1/m (`kappa_b_eq`).
    pub kappa_b_eq: [f64; 2],
    /// Rest shear strain of each rod (`sigma_sh_eq`).
    pub sigma_sh_eq: [f64; 2],
    /// Rest axial strain of each rod (`sigma_a_eq`, 1 = unstretched).
    pub sigma_a_eq: [f64; 2],
    /// Platform cuboid: width, height, depth, m (`pcudim`).
    pub pcudim_m: [f64; 3],
    /// Rod density, kg/m³ (`rhor`).
    pub rhor_kg_m3: [f64; 2],
    /// Platform density, kg/m³ (`rhop`).
    pub rhop_kg_m3: f64,
    /// Distal end-cap density, kg/m³ (`rhoec`).
    pub rhoec_kg_m3: f64,
    /// Gravity in the base frame, m/s² (`g`; +y points from the base towards the platform).
    pub gravity_m_s2: [f64; 2],
    /// Nominal bending stiffness, N·m² (`S_b_hat`).
    pub s_b_hat: [f64; 2],
    /// Nominal shear stiffness, N (`S_sh_hat`).
    pub s_sh_hat: [f64; 2],
    /// Nominal axial stiffness, N (`S_a_hat`).
    pub s_a_hat: [f64; 2],
    /// Bending–shear coupling stiffness, N·m (`S_b_sh`).
    pub s_b_sh: [f64; 2],
    /// Change of bending stiffness per twist strain, N·m³/rad (`C_S_b`).
    pub c_s_b: [f64; 2],
    /// Change of shear stiffness per twist strain, N·m/rad (`C_S_sh`).
    pub c_s_sh: [f64; 2],
    /// Change of axial stiffness per twist strain, N·m/rad (`C_S_a`).
    pub c_s_a: [f64; 2],
    /// Rest-length elongation per twist strain, m/rad (`C_varepsilon`).
    pub c_varepsilon: [f64; 2],
    /// Bending damping, N·m²·s (`zetab`).
    pub zeta_b: [f64; 2],
    /// Shear damping, N·s (`zetash`).
    pub zeta_sh: [f64; 2],
    /// Axial damping, N·s (`zetaa`).
    pub zeta_a: [f64; 2],
    /// Maximum twist angle of each virtual rod, rad; the actuation range is `[0, phi_max]`.
    pub phi_max_rad: [f64; 2],
    /// Rigid offset distal platform surface → end effector: x (m), y (m), θ (rad) (`chiee_off`).
    pub chiee_off: [f64; 3],
    /// Payload (end-effector attachment) point mass, kg (`mpl`).
    pub mpl_kg: f64,
    /// Payload centre of gravity in the end-effector frame, m (`CoGpl`).
    pub cog_pl_m: [f64; 2],
}

impl Default for HsaParams {
    fn default() -> Self {
        Self::fpu_with_end_effector()
    }
}

impl HsaParams {
    /// The paper's robot: FPU rods with the 3D-printed end effector attached (the default).
    pub fn fpu_with_end_effector() -> Self {
        Self {
            chiee_off: [0.0, 0.025, 0.0],
            mpl_kg: 0.018,
            cog_pl_m: [0.0, -0.02137],
            ..Self::fpu_without_end_effector()
        }
    }

    /// FPU rods without the end-effector attachment (`PARAMS_FPU_CONTROL` as published).
    pub fn fpu_without_end_effector() -> Self {
        let two = |x: f64| [x, x];
        Self {
            l_m: 59e-3,
            lpc_m: 25e-3,
            ldc_m: 14e-3,
            rout_m: two(25.4e-3 / 2.0),
            rin_m: two(25.4e-3 / 2.0 - 2.43e-3),
            roff_m: [-24e-3, 24e-3],
            handedness: [1.0, 1.0],
            kappa_b_eq: two(0.0),
            sigma_sh_eq: two(0.0),
            sigma_a_eq: two(1.0),
            pcudim_m: [80e-3, 12e-3, 80e-3],
            rhor_kg_m3: two(2.0 * 798.38),
            rhop_kg_m3: 925.0,
            rhoec_kg_m3: 2.0 * 710.4,
            gravity_m_s2: [0.0, 9.81],
            s_b_hat: two(2.0 * 5.71346377e-4),
            s_sh_hat: two(2.0 * 5.91462074e-1),
            s_a_hat: two(2.0 * 5.66472469),
            s_b_sh: two(2.0 * 4.48419541e-3),
            c_s_b: two(2.0 * -9.67560524e-6),
            c_s_sh: two(2.0 * -4.75687961e-4),
            c_s_a: two(2.0 * 0.01508165),
            c_varepsilon: two(9.84819e-3),
            zeta_b: two(2.0 * 2e-6),
            zeta_sh: two(2.0 * 1e-5),
            zeta_a: two(2.0 * 8e-4),
            phi_max_rad: two(200.0_f64.to_radians()),
            chiee_off: [0.0, 0.0, 0.0],
            mpl_kg: 0.0,
            cog_pl_m: [0.0, 0.0],
        }
    }

    /// The same robot with the damping constants multiplied by `factor` (the reference ROS
    /// simulation uses ×30, the workspace rollouts ×5).
    pub fn with_damping_multiplier(&self, factor: f64) -> Self {
        let scale = |v: [f64; 2]| [v[0] * factor, v[1] * factor];
        Self {
            zeta_b: scale(self.zeta_b),
            zeta_sh: scale(self.zeta_sh),
            zeta_a: scale(self.zeta_a),
            ..self.clone()
        }
    }

    /// Checks that every value is finite and that geometry and masses are physically meaningful.
    ///
    /// # Errors
    ///
    /// [`ModelError::InvalidParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &'static str, problem: &'static str| {
            Err(ModelError::InvalidParameter { field, problem })
        };
        let all_finite: &[(&'static str, &[f64])] = &[
            ("l_m", &[self.l_m]),
            ("lpc_m", &[self.lpc_m]),
            ("ldc_m", &[self.ldc_m]),
            ("rout_m", &self.rout_m),
            ("rin_m", &self.rin_m),
            ("roff_m", &self.roff_m),
            ("handedness", &self.handedness),
            ("kappa_b_eq", &self.kappa_b_eq),
            ("sigma_sh_eq", &self.sigma_sh_eq),
            ("sigma_a_eq", &self.sigma_a_eq),
            ("pcudim_m", &self.pcudim_m),
            ("rhor_kg_m3", &self.rhor_kg_m3),
            ("rhop_kg_m3", &[self.rhop_kg_m3]),
            ("rhoec_kg_m3", &[self.rhoec_kg_m3]),
            ("gravity_m_s2", &self.gravity_m_s2),
            ("s_b_hat", &self.s_b_hat),
            ("s_sh_hat", &self.s_sh_hat),
            ("s_a_hat", &self.s_a_hat),
            ("s_b_sh", &self.s_b_sh),
            ("c_s_b", &self.c_s_b),
            ("c_s_sh", &self.c_s_sh),
            ("c_s_a", &self.c_s_a),
            ("c_varepsilon", &self.c_varepsilon),
            ("zeta_b", &self.zeta_b),
            ("zeta_sh", &self.zeta_sh),
            ("zeta_a", &self.zeta_a),
            ("phi_max_rad", &self.phi_max_rad),
            ("chiee_off", &self.chiee_off),
            ("mpl_kg", &[self.mpl_kg]),
            ("cog_pl_m", &self.cog_pl_m),
        ];
        for &(field, values) in all_finite {
            if values.iter().any(|v| !v.is_finite()) {
                return bad(field, "must be finite");
            }
        }
        if self.l_m <= 0.0 {
            return bad("l_m", "must be positive");
        }
        if self.lpc_m < 0.0 || self.ldc_m < 0.0 {
            return bad("lpc_m/ldc_m", "must not be negative");
        }
        for j in 0..2 {
            if self.rout_m[j] <= 0.0 || self.rin_m[j] < 0.0 || self.rin_m[j] >= self.rout_m[j] {
                return bad("rin_m/rout_m", "need 0 <= rin < rout");
            }
            if self.handedness[j].abs() != 1.0 {
                return bad("handedness", "must be +1 or -1");
            }
            if self.phi_max_rad[j] <= 0.0 {
                return bad("phi_max_rad", "must be positive");
            }
            if self.rhor_kg_m3[j] <= 0.0 {
                return bad("rhor_kg_m3", "must be positive");
            }
            if self.zeta_b[j] < 0.0 || self.zeta_sh[j] < 0.0 || self.zeta_a[j] < 0.0 {
                return bad("zeta", "damping must not be negative");
            }
            if self.s_b_hat[j] <= 0.0 || self.s_sh_hat[j] <= 0.0 || self.s_a_hat[j] <= 0.0 {
                return bad("s_*_hat", "nominal stiffness must be positive");
            }
        }
        if self.pcudim_m.iter().any(|&d| d <= 0.0) {
            return bad("pcudim_m", "platform dimensions must be positive");
        }
        if self.rhop_kg_m3 <= 0.0 || self.rhoec_kg_m3 < 0.0 || self.mpl_kg < 0.0 {
            return bad(
                "rho/mpl",
                "masses must not be negative (platform density positive)",
            );
        }
        Ok(())
    }

    /// Equilibrium strain of the virtual backbone `ξ_eq` (spec §1: mean over the rods, with the
    /// rod offset's share of the axial strain removed).
    pub fn xi_eq(&self) -> [f64; 3] {
        let mean = |f: &dyn Fn(usize) -> f64| 0.5 * (f(0) + f(1));
        [
            mean(&|j| self.kappa_b_eq[j]),
            mean(&|j| self.sigma_sh_eq[j]),
            mean(&|j| self.sigma_a_eq[j] - self.roff_m[j] * self.kappa_b_eq[j]),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_match_the_spec_table() {
        let p = HsaParams::default();
        p.validate().unwrap();
        assert_eq!(p.mpl_kg, 0.018);
        assert!((p.phi_max_rad[0] - 3.490658503988659).abs() < 1e-15);
        assert!((p.rin_m[0] - 0.01027).abs() < 1e-15);
        assert_eq!(p.xi_eq(), [0.0, 0.0, 1.0]);
        HsaParams::fpu_without_end_effector().validate().unwrap();
    }

    #[test]
    fn validation_names_the_field() {
        let mut p = HsaParams::default();
        p.rin_m[1] = 0.02;
        assert!(matches!(
            p.validate(),
            Err(ModelError::InvalidParameter {
                field: "rin_m/rout_m",
                ..
            })
        ));
        let mut p = HsaParams::default();
        p.c_s_a[0] = f64::NAN;
        assert!(matches!(
            p.validate(),
            Err(ModelError::InvalidParameter { field: "c_s_a", .. })
        ));
    }
}
