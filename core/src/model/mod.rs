//! The planar HSA robot: parameters, kinematics, dynamics and actuation
//! (`shared/spec/hsa-model.md` §1–§4).
//!
//! Generalized coordinates `q = [κ_be, σ_sh, σ_ax]` are deviations from the rest strain
//! `ξ_eq` (for the FPU sets `ξ = [κ, σ_sh, 1 + σ_ax]`). The base frame has y along the
//! undeformed robot, from the base towards the platform; gravity is +y (the robot hangs
//! platform-down). Poses are `(x, y, θ)` in that frame, θ counter-clockwise from +y.
//!
//! # Numerical modes
//!
//! Every closed form of the original contains `1/κ`, `1/κ²`, `1/κ³`. [`Numerics`] says how a
//! model evaluates them:
//!
//! * [`Numerics::Reference`] reproduces the original: κ is snapped to `±ε` when `|κ| < ε`
//!   (`sgn(0) = +1`) before M, C, G (dynamics) or FK, J, J̇ (kinematics) are evaluated, and IK
//!   adds `sgn(ϑ)·ε` to the bending angle. K(q) and α(q, φ) always use the raw strain.
//!   The functions themselves are evaluated without cancellation (Taylor series of
//!   `sin z / z`, `(1 − cos z)/z` and Gauss–Legendre quadrature of the inertia integrand), so
//!   away from κ = 0 the results equal the original's closed forms to their own float accuracy,
//!   and near κ = 0 they equal what the closed forms *should* give at the snapped κ.
//! * [`Numerics::Exact`]: no snap and no IK nudge; accurate and smooth through κ = 0.
//!
//! A model has one setting for kinematics and one for dynamics ([`ModelNumerics`]). Which
//! consumer uses which, and why:
//!
//! | consumer | setting | why |
//! | --- | --- | --- |
//! | impedance controller ([`crate::control`]) | [`ModelNumerics::REFERENCE_CONTROLLER`] (ε = 0.1 for J, J̇, M, C, G) | the snap is part of the original control law (μ is zeroed in the same band); gives the reference τ and φ |
//! | conformance plant (tests) | [`ModelNumerics::REFERENCE_PLANT`] (ε = 1e-6 kinematics, 1e-2 dynamics) | reproduces the reference closed-loop trajectories |
//! | simulated robot of the Engine ([`crate::sim::plant`]) | [`ModelNumerics::EXACT`] | no jump of M, C, G when κ crosses 0; physically the better plant |
//! | projection view, metrics, setpoints, workspace | [`ModelNumerics::EXACT`] | FK is smooth; the ε = 1e-6 snap moves the tip by < 5 nm, invisible |
//! | pose from motion capture (IK) | [`ModelNumerics::EXACT`] by default | no ±ε/l bias on κ; `REFERENCE_PLANT` reproduces the original's biased IK |

mod dynamics;
mod kinematics;
mod params;
mod series;

pub use dynamics::{DynamicsTerms, StaticJacobian};
pub use kinematics::{EeKinematics, PlatformShape, RobotShape};
pub use params::HsaParams;

use nalgebra::{SMatrix, SVector};

/// 2-vector (positions in the plane, actuation φ).
pub type Vec2 = SVector<f64, 2>;
/// 3-vector (configuration q, generalized forces, poses).
pub type Vec3 = SVector<f64, 3>;
/// 2×2 matrix (Cartesian stiffness and damping).
pub type Mat2 = SMatrix<f64, 2, 2>;
/// 3×3 matrix (M, C, K, D, pose Jacobian).
pub type Mat3 = SMatrix<f64, 3, 3>;
/// 2×3 matrix (positional Jacobian).
pub type Mat2x3 = SMatrix<f64, 2, 3>;
/// 3×2 matrix (∂α/∂φ).
pub type Mat3x2 = SMatrix<f64, 3, 2>;

/// Number of Gauss–Legendre nodes for the rod integrals. The integrand is smooth and its
/// highest frequency is `2κ`; 6 nodes integrate it to ~1e-14 relative for `|κ| ≤ 15 rad/m`
/// and ~1e-10 at 30 rad/m (the original's closed form is itself accurate to ~1e-12).
pub const QUADRATURE_NODES: usize = 6;

/// Errors of the robot model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A parameter is out of its physical range.
    #[error("invalid robot parameter `{field}`: {problem}")]
    InvalidParameter {
        /// Name of the parameter field.
        field: &'static str,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// An input contained NaN or infinity.
    #[error("non-finite value in model input `{field}`")]
    NonFinite {
        /// Name of the input.
        field: &'static str,
    },
    /// The ε of a [`Numerics::Reference`] setting is not a positive finite number.
    #[error("reference-mode epsilon must be positive and finite, got {eps}")]
    BadEpsilon {
        /// The rejected value.
        eps: f64,
    },
    /// The mass matrix is not positive definite at this configuration (a model defect or
    /// a configuration far outside the physical range).
    #[error("mass matrix is not positive definite at q = {q:?}")]
    SingularMass {
        /// The configuration.
        q: [f64; 3],
    },
    /// The requested rod index is not 0 or 1.
    #[error("rod index {index} out of range (the model has rods 0 and 1)")]
    BadRod {
        /// The rejected index.
        index: usize,
    },
}

/// How the `1/κ` closed forms are evaluated (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(tag = "mode", rename_all = "snake_case"))]
pub enum Numerics {
    /// Snap `|κ| < eps` to `±eps` (and nudge IK by `±eps`) as the original code does.
    Reference {
        /// The snap threshold ε, 1/m (IK: rad).
        eps: f64,
    },
    /// No snap, no nudge: cancellation-free evaluation at the true κ.
    Exact,
}

impl Numerics {
    /// κ as the closed forms see it.
    #[inline]
    pub fn effective_kappa(self, kappa: f64) -> f64 {
        match self {
            Numerics::Reference { eps } if kappa.abs() < eps => {
                if kappa >= 0.0 {
                    eps
                } else {
                    -eps
                }
            }
            _ => kappa,
        }
    }

    fn validate(self) -> Result<(), ModelError> {
        match self {
            Numerics::Reference { eps } if !(eps.is_finite() && eps > 0.0) => {
                Err(ModelError::BadEpsilon { eps })
            }
            _ => Ok(()),
        }
    }
}

/// Numerical settings of a model: one for kinematics (FK, J, J̇, IK), one for dynamics (M, C, G).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ModelNumerics {
    /// Used by forward/inverse kinematics, the pose Jacobian and its derivative.
    pub kinematics: Numerics,
    /// Used by the inertia, Coriolis and gravity terms.
    pub dynamics: Numerics,
}

impl ModelNumerics {
    /// Cancellation-free everywhere.
    pub const EXACT: Self = Self {
        kinematics: Numerics::Exact,
        dynamics: Numerics::Exact,
    };
    /// The original simulator: kinematics ε = 1e-6 (jsrm default), dynamics ε = 1e-2.
    pub const REFERENCE_PLANT: Self = Self {
        kinematics: Numerics::Reference { eps: 1e-6 },
        dynamics: Numerics::Reference { eps: 1e-2 },
    };
    /// The original controller: ε = 0.1 for J, J̇, M, C and G.
    pub const REFERENCE_CONTROLLER: Self = Self {
        kinematics: Numerics::Reference { eps: 0.1 },
        dynamics: Numerics::Reference { eps: 0.1 },
    };

    /// The same ε-snap for kinematics and dynamics.
    pub fn reference(eps: f64) -> Self {
        Self {
            kinematics: Numerics::Reference { eps },
            dynamics: Numerics::Reference { eps },
        }
    }
}

impl Default for ModelNumerics {
    fn default() -> Self {
        Self::EXACT
    }
}

/// Planar pose in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pose {
    /// Lateral position, m.
    pub x_m: f64,
    /// Position along the hanging robot (base → platform), m.
    pub y_m: f64,
    /// Orientation from the base y axis, counter-clockwise, rad.
    pub theta_rad: f64,
}

impl Pose {
    /// Pose from `[x, y, θ]`.
    pub fn from_vector(v: &Vec3) -> Self {
        Self {
            x_m: v[0],
            y_m: v[1],
            theta_rad: v[2],
        }
    }

    /// `[x, y, θ]`.
    pub fn to_vector(&self) -> Vec3 {
        Vec3::new(self.x_m, self.y_m, self.theta_rad)
    }

    /// `[x, y]`, m.
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x_m, self.y_m)
    }
}

/// Constants derived once from [`HsaParams`].
#[derive(Debug, Clone, PartialEq)]
struct Derived {
    l: f64,
    lpc: f64,
    roff: [f64; 2],
    /// Linear density `ρ A` of each rod, kg/m.
    rho_a: [f64; 2],
    /// Quadrature nodes on `[0, l]`, m.
    nodes: [f64; QUADRATURE_NODES],
    /// Quadrature weights on `[0, l]`, m.
    weights: [f64; QUADRATURE_NODES],
    /// Mass moments of the rod pair at each node: `w_i Σ_j ρA_j r_jᵏ`, k = 0, 1, 2.
    node_moments: [[f64; 3]; QUADRATURE_NODES],
    /// Platform mass incl. distal caps, kg.
    mp: f64,
    /// Platform CoG in the distal frame (origin at the backbone tip), m.
    o_cog: Vec2,
    /// Payload CoG in the distal frame, m.
    o_pl: Vec2,
    /// End effector in the distal frame, m.
    o_ee: Vec2,
    /// Platform centre in the distal frame, m.
    o_platform: Vec2,
    off_theta: f64,
    /// Platform rotational inertia about its CoG, kg·m².
    ip: f64,
    /// Constant rotary-inertia part of `M₀₀` (rods' `ρ I ∫s²` and the platform's `Ip l²`).
    m00_rotary: f64,
    k_mat: Mat3,
    d_mat: Mat3,
    xi_eq: Vec3,
}

/// The planar HSA robot model: parameters, derived constants and numerical settings.
///
/// Cheap to clone (plain data, ~1 kB). All evaluation methods are allocation-free except
/// [`HsaModel::shape`], which returns polylines for drawing.
#[derive(Debug, Clone, PartialEq)]
pub struct HsaModel {
    params: HsaParams,
    numerics: ModelNumerics,
    d: Derived,
}

/// Gauss–Legendre nodes and weights on `[-1, 1]` (Newton on the Legendre recurrence).
fn gauss_legendre<const N: usize>() -> ([f64; N], [f64; N]) {
    let mut x = [0.0; N];
    let mut w = [0.0; N];
    let n = N as f64;
    for i in 0..N {
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (n + 0.5)).cos();
        let legendre = |z: f64| {
            let (mut p0, mut p1) = (1.0, z);
            for k in 2..=N {
                let k = k as f64;
                let p2 = ((2.0 * k - 1.0) * z * p1 - (k - 1.0) * p0) / k;
                p0 = p1;
                p1 = p2;
            }
            // P_N(z) and P_N'(z).
            (p1, n * (z * p1 - p0) / (z * z - 1.0))
        };
        for _ in 0..100 {
            let (p, dp) = legendre(z);
            let dz = p / dp;
            z -= dz;
            if dz.abs() < 1e-16 {
                break;
            }
        }
        let dp = legendre(z).1;
        x[i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * dp * dp);
    }
    (x, w)
}

impl HsaModel {
    /// Builds a model.
    ///
    /// # Errors
    ///
    /// [`ModelError`] if a parameter is invalid or an ε is not positive.
    pub fn new(params: HsaParams, numerics: ModelNumerics) -> Result<Self, ModelError> {
        params.validate()?;
        numerics.kinematics.validate()?;
        numerics.dynamics.validate()?;
        let p = &params;
        let l = p.l_m;
        let area = |j: usize| std::f64::consts::PI * (p.rout_m[j].powi(2) - p.rin_m[j].powi(2));
        let second_moment =
            |j: usize| std::f64::consts::PI / 4.0 * (p.rout_m[j].powi(4) - p.rin_m[j].powi(4));
        let rho_a = [p.rhor_kg_m3[0] * area(0), p.rhor_kg_m3[1] * area(1)];
        let rho_i = [
            p.rhor_kg_m3[0] * second_moment(0),
            p.rhor_kg_m3[1] * second_moment(1),
        ];

        let (x, w) = gauss_legendre::<QUADRATURE_NODES>();
        let nodes = x.map(|xi| 0.5 * l * (xi + 1.0));
        let weights = w.map(|wi| 0.5 * l * wi);

        // Platform: cuboid plus the two distal caps (cylinders, mass without π as in jsrm).
        let [width, hp, depth] = p.pcudim_m;
        let ldc = p.ldc_m;
        let mp0 = p.rhop_kg_m3 * width * hp * depth;
        let mdc = [
            p.rhoec_kg_m3 * ldc * p.rout_m[0].powi(2),
            p.rhoec_kg_m3 * ldc * p.rout_m[1].powi(2),
        ];
        let mp = mp0 + mdc[0] + mdc[1];
        let c = ((mdc[0] + mdc[1]) * ldc / 2.0 + mp0 * (ldc + hp / 2.0)) / mp;
        let ip = (0..2)
            .map(|j| {
                mdc[j] * (3.0 * p.rout_m[j].powi(2) + ldc * ldc) / 12.0
                    + mdc[j] * (ldc / 2.0 - c).powi(2)
            })
            .sum::<f64>()
            + mp0 * (width * width + hp * hp) / 12.0
            + mp0 * (ldc + hp / 2.0 - c).powi(2);

        let [off_x, off_y, off_theta] = p.chiee_off;
        let o_ee = Vec2::new(off_x, ldc + hp + off_y);
        let (so, co) = off_theta.sin_cos();
        let cog = Vec2::new(
            co * p.cog_pl_m[0] - so * p.cog_pl_m[1],
            so * p.cog_pl_m[0] + co * p.cog_pl_m[1],
        );
        let o_pl = o_ee + cog;

        let m00_rotary = (rho_i[0] + rho_i[1]) * l.powi(3) / 3.0 + ip * l * l;

        let mut k_mat = Mat3::zeros();
        let mut d_mat = Mat3::zeros();
        for j in 0..2 {
            let jb = j_beta(p.roff_m[j]);
            let s_hat = Mat3::new(
                p.s_b_hat[j],
                p.s_b_sh[j],
                0.0,
                p.s_b_sh[j],
                p.s_sh_hat[j],
                0.0,
                0.0,
                0.0,
                p.s_a_hat[j],
            );
            k_mat += jb.transpose() * s_hat * jb;
            let zeta = Mat3::from_diagonal(&Vec3::new(p.zeta_b[j], p.zeta_sh[j], p.zeta_a[j]));
            d_mat += jb.transpose() * zeta * jb;
        }
        let xi_eq = Vec3::from(p.xi_eq());
        let d = Derived {
            l,
            lpc: p.lpc_m,
            roff: p.roff_m,
            rho_a,
            nodes,
            weights,
            node_moments: weights.map(|w| {
                let r = p.roff_m;
                [
                    w * (rho_a[0] + rho_a[1]),
                    w * (rho_a[0] * r[0] + rho_a[1] * r[1]),
                    w * (rho_a[0] * r[0] * r[0] + rho_a[1] * r[1] * r[1]),
                ]
            }),
            mp,
            o_cog: Vec2::new(0.0, c),
            o_pl,
            o_ee,
            o_platform: Vec2::new(0.0, ldc + hp / 2.0),
            off_theta,
            ip,
            m00_rotary,
            k_mat,
            d_mat,
            xi_eq,
        };
        Ok(Self {
            params,
            numerics,
            d,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &HsaParams {
        &self.params
    }

    /// The numerical settings.
    pub fn numerics(&self) -> ModelNumerics {
        self.numerics
    }

    /// The same parameters with other numerical settings.
    ///
    /// # Errors
    ///
    /// [`ModelError::BadEpsilon`] if an ε is not positive.
    pub fn with_numerics(&self, numerics: ModelNumerics) -> Result<Self, ModelError> {
        numerics.kinematics.validate()?;
        numerics.dynamics.validate()?;
        Ok(Self {
            numerics,
            ..self.clone()
        })
    }

    /// Total strain `ξ = ξ_eq + q`.
    #[inline]
    pub fn strain(&self, q: &Vec3) -> Vec3 {
        self.d.xi_eq + q
    }

    /// Rest strain `ξ_eq`.
    pub fn xi_eq(&self) -> Vec3 {
        self.d.xi_eq
    }

    /// Stiffness matrix `∂K/∂q` (constant), N·m / N per unit strain.
    pub fn stiffness_matrix(&self) -> Mat3 {
        self.d.k_mat
    }

    /// Damping matrix `D` of the nominal parameters.
    pub fn damping_matrix(&self) -> Mat3 {
        self.d.d_mat
    }

    /// Total moving mass (both rods, platform with distal caps, payload), kg.
    pub fn moving_mass_kg(&self) -> f64 {
        (self.d.rho_a[0] + self.d.rho_a[1]) * self.d.l + self.d.mp + self.params.mpl_kg
    }

    /// Platform rotational inertia about its CoG, kg·m² (spec §4.1).
    pub fn platform_inertia_kg_m2(&self) -> f64 {
        self.d.ip
    }
}

/// `J_β` of a rod at lateral offset `roff`: maps backbone strain to rod strain.
fn j_beta(roff: f64) -> Mat3 {
    Mat3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, roff, 0.0, 1.0)
}

fn check_finite(field: &'static str, values: &[f64]) -> Result<(), ModelError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ModelError::NonFinite { field })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let (x, w) = gauss_legendre::<QUADRATURE_NODES>();
        let total: f64 = w.iter().sum();
        assert!((total - 2.0).abs() < 1e-15, "{total} {x:?} {w:?}");
        // Exact up to degree 2N − 1 = 11.
        for deg in [2, 6, 10] {
            let q: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(deg)).sum();
            assert!((q - 2.0 / (deg as f64 + 1.0)).abs() < 1e-15, "degree {deg}");
        }
    }

    #[test]
    fn derived_constants_match_the_spec() {
        let m = HsaModel::new(HsaParams::default(), ModelNumerics::EXACT).unwrap();
        let rel = |a: f64, b: f64| ((a - b) / b).abs();
        assert!(rel(m.d.rho_a[0] * m.d.l, 0.0165200) < 1e-5);
        assert!(rel(m.d.mp, 0.07745650) < 1e-7);
        assert!(rel(m.d.o_cog[1], 0.0189230789) < 1e-9);
        assert!(rel(m.platform_inertia_kg_m2(), 4.00985705e-5) < 1e-8);
        assert!(rel(m.moving_mass_kg(), 0.1285) < 1e-3);
        let k = m.stiffness_matrix();
        assert!(rel(k[(0, 0)], 0.015336911194) < 1e-10);
        assert!(rel(k[(0, 1)], 0.01793678164) < 1e-10);
        assert!(rel(k[(1, 1)], 2.365848296) < 1e-10);
        assert!(rel(k[(2, 2)], 22.65889876) < 1e-10);
        let d = m.damping_matrix();
        assert!(rel(d[(0, 0)], 9.8432e-6) < 1e-12 && rel(d[(2, 2)], 3.2e-3) < 1e-12);
    }

    #[test]
    fn snap_follows_the_reference_rule() {
        let n = Numerics::Reference { eps: 0.1 };
        assert_eq!(n.effective_kappa(0.0), 0.1);
        assert_eq!(n.effective_kappa(-0.05), -0.1);
        assert_eq!(n.effective_kappa(0.1), 0.1);
        assert_eq!(n.effective_kappa(-3.0), -3.0);
        assert_eq!(Numerics::Exact.effective_kappa(1e-300), 1e-300);
        assert!(HsaModel::new(HsaParams::default(), ModelNumerics::reference(0.0)).is_err());
    }
}
