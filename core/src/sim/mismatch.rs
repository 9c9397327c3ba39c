//! Parameter mismatch: the plant's robot differs from the controller's model by named factors
//! and offsets on its physical parameters (per rod where the parameter is per rod).
//!
//! The neutral value of every field (scales 1, offsets 0) leaves the parameters untouched;
//! [`ParamMismatch::apply`] then returns an identical copy.

use super::effects::EffectsError;
use crate::model::HsaParams;

fn one() -> f64 {
    1.0
}

fn ones() -> [f64; 2] {
    [1.0, 1.0]
}

#[cfg(feature = "serde")]
fn is_ones(v: &[f64; 2]) -> bool {
    *v == ones()
}

/// How the plant's robot differs from the nominal parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ParamMismatch {
    /// Factor on every elastic constant of each rod (`S_b_hat`, `S_sh_hat`, `S_a_hat`, `S_b_sh`,
    /// `C_S_b`, `C_S_sh`, `C_S_a`): a stiffer or softer rod pair.
    #[cfg_attr(feature = "serde", serde(default = "ones"))]
    pub stiffness_scale: [f64; 2],
    /// Factor on the change of stiffness with twist of each rod (`C_S_b`, `C_S_sh`, `C_S_a`),
    /// on top of `stiffness_scale`: how much more (> 1) or less the rods stiffen as they twist.
    /// Leaves the robot at φ = 0 untouched.
    #[cfg_attr(feature = "serde", serde(default = "ones"))]
    pub twist_stiffness_scale: [f64; 2],
    /// Factor on the shear stiffness of each rod (`S_sh_hat`, `C_S_sh`), on top of
    /// `stiffness_scale`, with the bending–shear coupling `S_b_sh` scaled by its square root
    /// (so the coupling keeps its share): a rod pair that resists sideways shear more (> 1) or
    /// less than its axial and bending stiffness say. Left out of a written file when neutral.
    #[cfg_attr(
        feature = "serde",
        serde(default = "ones", skip_serializing_if = "is_ones")
    )]
    pub shear_stiffness_scale: [f64; 2],
    /// Factor on the twist–elongation coupling `C_varepsilon` of each rod.
    #[cfg_attr(feature = "serde", serde(default = "ones"))]
    pub elongation_scale: [f64; 2],
    /// Added to the rest bending strain of each rod, 1/m.
    #[cfg_attr(feature = "serde", serde(default))]
    pub kappa_b_eq_offset_per_m: [f64; 2],
    /// Added to the rest shear strain of each rod.
    #[cfg_attr(feature = "serde", serde(default))]
    pub sigma_sh_eq_offset: [f64; 2],
    /// Added to the rest axial strain of each rod (0.01 = 1 % longer at rest).
    #[cfg_attr(feature = "serde", serde(default))]
    pub sigma_a_eq_offset: [f64; 2],
    /// Factor on every mass: rod, platform and end-cap densities and the payload.
    #[cfg_attr(feature = "serde", serde(default = "one"))]
    pub mass_scale: f64,
}

impl Default for ParamMismatch {
    fn default() -> Self {
        Self {
            stiffness_scale: ones(),
            twist_stiffness_scale: ones(),
            shear_stiffness_scale: ones(),
            elongation_scale: ones(),
            kappa_b_eq_offset_per_m: [0.0; 2],
            sigma_sh_eq_offset: [0.0; 2],
            sigma_a_eq_offset: [0.0; 2],
            mass_scale: 1.0,
        }
    }
}

impl ParamMismatch {
    /// True if every field is neutral.
    pub fn is_neutral(&self) -> bool {
        *self == Self::default()
    }

    /// Checks that the factors are positive and the offsets small enough to be a robot.
    ///
    /// # Errors
    /// [`EffectsError::Invalid`] naming the key (`mismatch.<field>`).
    pub fn validate(&self) -> Result<(), EffectsError> {
        let bad =
            |key: &'static str, problem: &'static str| Err(EffectsError::Invalid { key, problem });
        let scales: [(&'static str, &[f64]); 5] = [
            ("mismatch.stiffness_scale", &self.stiffness_scale),
            (
                "mismatch.twist_stiffness_scale",
                &self.twist_stiffness_scale,
            ),
            (
                "mismatch.shear_stiffness_scale",
                &self.shear_stiffness_scale,
            ),
            ("mismatch.elongation_scale", &self.elongation_scale),
            (
                "mismatch.mass_scale",
                std::slice::from_ref(&self.mass_scale),
            ),
        ];
        for (key, v) in scales {
            if v.iter().any(|s| !(s.is_finite() && *s > 0.0 && *s <= 10.0)) {
                return bad(key, "must be a factor in (0, 10]");
            }
        }
        let offsets: [(&'static str, &[f64; 2], f64); 3] = [
            (
                "mismatch.kappa_b_eq_offset_per_m",
                &self.kappa_b_eq_offset_per_m,
                50.0,
            ),
            ("mismatch.sigma_sh_eq_offset", &self.sigma_sh_eq_offset, 0.5),
            ("mismatch.sigma_a_eq_offset", &self.sigma_a_eq_offset, 0.5),
        ];
        for (key, v, limit) in offsets {
            if v.iter().any(|o| !(o.is_finite() && o.abs() <= limit)) {
                return bad(key, "must be finite and small (|κ| ≤ 50 1/m, |σ| ≤ 0.5)");
            }
        }
        Ok(())
    }

    /// The plant's parameters: `nominal` with the mismatch applied (an identical copy when
    /// neutral).
    pub fn apply(&self, nominal: &HsaParams) -> HsaParams {
        let mut p = nominal.clone();
        if self.is_neutral() {
            return p;
        }
        for j in 0..2 {
            let s = self.stiffness_scale[j];
            let sh = self.shear_stiffness_scale[j];
            p.s_b_hat[j] *= s;
            p.s_sh_hat[j] *= s * sh;
            p.s_a_hat[j] *= s;
            p.s_b_sh[j] *= s * sh.sqrt();
            let st = s * self.twist_stiffness_scale[j];
            p.c_s_b[j] *= st;
            p.c_s_sh[j] *= st * sh;
            p.c_s_a[j] *= st;
            p.c_varepsilon[j] *= self.elongation_scale[j];
            p.kappa_b_eq[j] += self.kappa_b_eq_offset_per_m[j];
            p.sigma_sh_eq[j] += self.sigma_sh_eq_offset[j];
            p.sigma_a_eq[j] += self.sigma_a_eq_offset[j];
            p.rhor_kg_m3[j] *= self.mass_scale;
        }
        p.rhop_kg_m3 *= self.mass_scale;
        p.rhoec_kg_m3 *= self.mass_scale;
        p.mpl_kg *= self.mass_scale;
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{HsaModel, ModelNumerics, Vec2};
    use crate::sim::steady::{StaticOptions, solve_static};

    fn equilibrium(p: &HsaParams, phi: Vec2) -> (crate::model::Vec3, crate::model::Pose) {
        let m = HsaModel::new(p.clone(), ModelNumerics::EXACT).unwrap();
        let s = solve_static(&m, &phi, &StaticOptions::default()).unwrap();
        (s.q, m.fk_ee(&s.q))
    }

    /// The equilibrium strains of two parameter sets at the same twist.
    fn equilibria(
        a: &HsaParams,
        b: &HsaParams,
        phi: Vec2,
    ) -> (crate::model::Vec3, crate::model::Vec3) {
        (equilibrium(a, phi).0, equilibrium(b, phi).0)
    }

    #[test]
    fn neutral_mismatch_is_an_identical_copy() {
        let p = HsaParams::default();
        assert_eq!(ParamMismatch::default().apply(&p), p);
    }

    #[test]
    fn stiffer_rods_sag_less_under_gravity_by_the_stiffness_factor() {
        // At φ = 0 (no twist, κ = σ_sh = 0 by symmetry) the axial balance is S_a q_a = m g l-type
        // load that does not depend on q_a (gravity is linear in σ_a), so q_a scales by 1/s.
        let nominal = HsaParams::default();
        let stiff = ParamMismatch {
            stiffness_scale: [1.1, 1.1],
            ..ParamMismatch::default()
        }
        .apply(&nominal);
        let (q0, q1) = equilibria(&nominal, &stiff, Vec2::zeros());
        assert!(q0[2].abs() > 1e-3, "gravity should stretch the rods: {q0}");
        assert!(
            (q1[2] / q0[2] - 1.0 / 1.1).abs() < 1e-6,
            "{} vs {}",
            q1[2],
            q0[2]
        );
    }

    #[test]
    fn a_longer_rest_length_moves_the_end_effector_by_the_offset_times_the_rod_length() {
        let nominal = HsaParams::default();
        let longer = ParamMismatch {
            sigma_a_eq_offset: [0.01, 0.01],
            ..ParamMismatch::default()
        }
        .apply(&nominal);
        let (_, p0) = equilibrium(&nominal, Vec2::zeros());
        let (_, p1) = equilibrium(&longer, Vec2::zeros());
        let predicted = 0.01 * nominal.l_m;
        assert!(
            ((p1.y_m - p0.y_m) - predicted).abs() < 1e-3 * predicted,
            "Δy = {} m, predicted {predicted} m",
            p1.y_m - p0.y_m
        );
        assert!((p1.x_m - p0.x_m).abs() < 1e-9);
    }

    #[test]
    fn less_twist_stiffening_leaves_the_untwisted_robot_alone_and_sags_more_when_twisted() {
        let nominal = HsaParams::default();
        let m = ParamMismatch {
            stiffness_scale: [1.1, 1.1],
            twist_stiffness_scale: [0.5, 0.5],
            ..ParamMismatch::default()
        };
        let p = m.apply(&nominal);
        // Base stiffness scaled once, its change with twist by both factors.
        assert_eq!(p.s_a_hat[0], nominal.s_a_hat[0] * 1.1);
        assert!((p.c_s_a[1] / nominal.c_s_a[1] - 0.55).abs() < 1e-15);
        assert!((p.c_s_b[0] / nominal.c_s_b[0] - 0.55).abs() < 1e-15);
        // At φ = 0 the twist-stiffening factor changes nothing.
        let stiff_only = ParamMismatch {
            stiffness_scale: [1.1, 1.1],
            ..ParamMismatch::default()
        }
        .apply(&nominal);
        let (q_a, q_b) = equilibria(&p, &stiff_only, Vec2::zeros());
        assert!((q_a - q_b).abs().max() < 1e-12, "{q_a} vs {q_b}");
        // Twisted, the axial stiffness grows less, so gravity stretches the rods further.
        let phi = Vec2::new(3.0, 3.0);
        let (q_a, q_b) = equilibria(&p, &stiff_only, phi);
        assert!(
            q_a[2] > q_b[2] + 1e-5,
            "axial strain {} vs {}",
            q_a[2],
            q_b[2]
        );
    }

    #[test]
    fn a_stiffer_shear_leaves_the_untwisted_robot_and_the_coupling_share_alone_and_shears_less_when_bent()
     {
        let nominal = HsaParams::default();
        let m = ParamMismatch {
            stiffness_scale: [0.9, 0.9],
            shear_stiffness_scale: [2.0, 2.0],
            ..ParamMismatch::default()
        };
        let p = m.apply(&nominal);
        for j in 0..2 {
            assert!((p.s_sh_hat[j] / nominal.s_sh_hat[j] - 1.8).abs() < 1e-15);
            assert!((p.c_s_sh[j] / nominal.c_s_sh[j] - 1.8).abs() < 1e-15);
            assert!((p.s_b_sh[j] / nominal.s_b_sh[j] - 0.9 * 2f64.sqrt()).abs() < 1e-15);
            assert_eq!(p.s_a_hat[j], nominal.s_a_hat[j] * 0.9);
            assert_eq!(p.s_b_hat[j], nominal.s_b_hat[j] * 0.9);
            // The coupling's share S_b_sh / √(S_b S_sh) is kept.
            let share = |q: &HsaParams| q.s_b_sh[j] / (q.s_b_hat[j] * q.s_sh_hat[j]).sqrt();
            assert!((share(&p) / share(&nominal) - 1.0).abs() < 1e-12);
        }
        let stiff_only = ParamMismatch {
            stiffness_scale: [0.9, 0.9],
            ..ParamMismatch::default()
        }
        .apply(&nominal);
        // Untwisted, the robot does not shear, so the shear stiffness changes nothing.
        let (q_a, q_b) = equilibria(&p, &stiff_only, Vec2::zeros());
        assert!((q_a - q_b).abs().max() < 1e-12, "{q_a} vs {q_b}");
        // Bent by unequal twists, the stiffer-shear robot shears less.
        let phi = Vec2::new(3.0, 0.5);
        let (q_a, q_b) = equilibria(&p, &stiff_only, phi);
        assert!(q_b[1].abs() > 1e-4, "the bent robot should shear: {q_b}");
        assert!(
            q_a[1].abs() < 0.9 * q_b[1].abs(),
            "shear strain {} vs {}",
            q_a[1],
            q_b[1]
        );
    }

    #[test]
    fn validation_names_the_key() {
        let m = ParamMismatch {
            stiffness_scale: [1.0, 0.0],
            ..ParamMismatch::default()
        };
        assert!(matches!(
            m.validate(),
            Err(EffectsError::Invalid {
                key: "mismatch.stiffness_scale",
                ..
            })
        ));
        let m = ParamMismatch {
            twist_stiffness_scale: [1.0, -0.5],
            ..ParamMismatch::default()
        };
        assert!(matches!(
            m.validate(),
            Err(EffectsError::Invalid {
                key: "mismatch.twist_stiffness_scale",
                ..
            })
        ));
        let m = ParamMismatch {
            shear_stiffness_scale: [f64::INFINITY, 1.0],
            ..ParamMismatch::default()
        };
        assert!(matches!(
            m.validate(),
            Err(EffectsError::Invalid {
                key: "mismatch.shear_stiffness_scale",
                ..
            })
        ));
        let m = ParamMismatch {
            sigma_a_eq_offset: [f64::NAN, 0.0],
            ..ParamMismatch::default()
        };
        assert!(matches!(
            m.validate(),
            Err(EffectsError::Invalid {
                key: "mismatch.sigma_a_eq_offset",
                ..
            })
        ));
    }
}
