//! Dynamics `M q̈ + C q̇ + G + K + D q̇ = α` (spec §4).
//!
//! The inertia is a sum of point masses (the rods by Gauss–Legendre quadrature, the platform
//! CoG, the payload) plus a constant rotary part. For a point mass `m` with Jacobian `J` and
//! symmetric second derivatives `H`, the Christoffel symbols of `m JᵀJ` are `m J_ai H_ajk`,
//! so the Coriolis matrix of the original (Christoffel form) is exactly `Σ m Jᵀ J̇`; the rotary
//! part is constant and contributes nothing. This needs no derivative of M.

use super::kinematics::PointKin;
use super::series::Shape;
use super::{HsaModel, Mat3, Mat3x2, ModelError, Vec2, Vec3, check_finite, j_beta};

/// Output selectors of `HsaModel::accumulate`.
const C_NONE: u8 = 0;
const C_MATRIX: u8 = 1;
const C_VECTOR: u8 = 2;

/// Inertia, Coriolis and gravity terms at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicsTerms {
    /// Inertia matrix `M(q)` (the original's `B`).
    pub m: Mat3,
    /// Coriolis/centrifugal matrix `C(q, q̇)` (Christoffel symbols of the first kind).
    pub c: Mat3,
    /// Gravity force `G(q) = ∂U/∂q`.
    pub g: Vec3,
}

/// Residual and Jacobian of the static equilibrium `G(q) + K(q) − α(q, φ) = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticJacobian {
    /// `G + K − α` at (q, φ).
    pub residual: Vec3,
    /// Its Jacobian with respect to q.
    pub jacobian: Mat3,
}

impl HsaModel {
    /// Calls `f(mass, point)` for every mass point of the inertia model at strain `xi`
    /// (κ already effective).
    #[inline]
    fn for_each_mass_point(&self, xi: &Vec3, mut f: impl FnMut(f64, &PointKin)) {
        let d = &self.d;
        for (&s, &w) in d.nodes.iter().zip(&d.weights) {
            let sh = Shape::at(xi[0] * s);
            for j in 0..2 {
                let pt = self.point_kin(xi, s, &Vec2::new(d.roff[j], 0.0), &sh);
                f(d.rho_a[j] * w, &pt);
            }
        }
        let sh = Shape::at(xi[0] * d.l);
        f(d.mp, &self.point_kin(xi, d.l, &d.o_cog, &sh));
        if self.params.mpl_kg != 0.0 {
            f(self.params.mpl_kg, &self.point_kin(xi, d.l, &d.o_pl, &sh));
        }
    }

    fn gravity_vector(&self) -> Vec2 {
        Vec2::from(self.params.gravity_m_s2)
    }

    /// M (and C or C q̇, and G when asked) in one pass: the hot path of the plant and the
    /// controller. `CM` selects the Coriolis output: [`C_NONE`], [`C_MATRIX`] or [`C_VECTOR`]
    /// (`C q̇` only, cheaper, for the forward dynamics).
    ///
    /// The two rods share the backbone Jacobian `B` at a node and differ by `r_j E` with
    /// `E = [∂R(κs)e_x/∂κ, 0, 0]`, so `Σ_j m_j J_jᵀJ_j = W₀BᵀB + W₁(BᵀE + EᵀB) + W₂EᵀE` with
    /// the node's mass moments `W_k = Σ_j m_j r_jᵏ` (same for C with J̇, and for G).
    #[inline]
    fn accumulate<const CM: u8>(&self, q: &Vec3, qd: &Vec3, with_g: bool) -> (DynamicsTerms, Vec3) {
        let d = &self.d;
        let xi = self.effective_strain(q, self.numerics.dynamics);
        let grav = self.gravity_vector();
        let mut m = Mat3::zeros();
        let mut c = Mat3::zeros();
        let mut cqd = Vec3::zeros();
        let mut g = Vec3::zeros();
        let zero = Vec2::zeros();
        // J̇ q̇ of a point = h₀₀ κ̇² + 2κ̇(h₀₁ σ̇_sh + h₀₂ σ̇_a) (only κ-rows of H are non-zero).
        let jdot_qd = |pt: &PointKin| {
            pt.h00 * (qd[0] * qd[0]) + (pt.h01 * qd[1] + pt.h02 * qd[2]) * (2.0 * qd[0])
        };
        for (i, &s) in d.nodes.iter().enumerate() {
            let [w0, w1, w2] = d.node_moments[i];
            let sh = Shape::at(xi[0] * s);
            let b = self.point_kin(&xi, s, &zero, &sh);
            // Offset direction: ∂/∂κ of R(κs)·(1, 0) and its κ-derivative.
            let e = Vec2::new(-sh.sin, sh.cos) * s;
            let bte = b.j.tr_mul(&e); // (BᵀE)_{·0}
            m += b.j.tr_mul(&b.j) * w0;
            for k in 0..3 {
                m[(k, 0)] += w1 * bte[k];
                m[(0, k)] += w1 * bte[k];
            }
            m[(0, 0)] += w2 * e.norm_squared();
            // Ė's only column, κ̇ included.
            let ed = Vec2::new(-sh.cos, -sh.sin) * (s * s * qd[0]);
            if CM == C_MATRIX {
                let bd = b.jdot(qd);
                c += b.j.tr_mul(&bd) * w0;
                let bt_ed = b.j.tr_mul(&ed);
                let et_bd = bd.tr_mul(&e);
                for k in 0..3 {
                    c[(k, 0)] += w1 * bt_ed[k];
                    c[(0, k)] += w1 * et_bd[k];
                }
                c[(0, 0)] += w2 * e.dot(&ed);
            } else if CM == C_VECTOR {
                let a = jdot_qd(&b);
                let e_qd = ed * qd[0];
                cqd += b.j.tr_mul(&(a * w0 + e_qd * w1));
                cqd[0] += e.dot(&(a * w1 + e_qd * w2));
            }
            if with_g {
                g -= b.j.tr_mul(&grav) * w0;
                g[0] -= w1 * e.dot(&grav);
            }
        }
        let sh = Shape::at(xi[0] * d.l);
        let lumped = [(d.mp, d.o_cog), (self.params.mpl_kg, d.o_pl)];
        for (mass, o) in lumped {
            if mass == 0.0 {
                continue;
            }
            let pt = self.point_kin(&xi, d.l, &o, &sh);
            m += pt.j.tr_mul(&pt.j) * mass;
            if CM == C_MATRIX {
                c += pt.j.tr_mul(&pt.jdot(qd)) * mass;
            } else if CM == C_VECTOR {
                cqd += pt.j.tr_mul(&jdot_qd(&pt)) * mass;
            }
            if with_g {
                g -= pt.j.tr_mul(&grav) * mass;
            }
        }
        m[(0, 0)] += d.m00_rotary;
        (DynamicsTerms { m, c, g }, cqd)
    }

    /// M, C and G in one pass over the mass points.
    pub fn dynamics(&self, q: &Vec3, qd: &Vec3) -> DynamicsTerms {
        self.accumulate::<C_MATRIX>(q, qd, true).0
    }

    /// Inertia matrix `M(q)`.
    pub fn mass_matrix(&self, q: &Vec3) -> Mat3 {
        self.accumulate::<C_NONE>(q, &Vec3::zeros(), false).0.m
    }

    /// Coriolis matrix `C(q, q̇)`.
    pub fn coriolis(&self, q: &Vec3, qd: &Vec3) -> Mat3 {
        self.dynamics(q, qd).c
    }

    /// Gravity force `G(q)`.
    pub fn gravity(&self, q: &Vec3) -> Vec3 {
        self.accumulate::<C_NONE>(q, &Vec3::zeros(), true).0.g
    }

    /// Potential energy of gravity `U(q) = −Σ m gᵀ p` (rods, platform, payload), J.
    pub fn gravity_potential(&self, q: &Vec3) -> f64 {
        let xi = self.effective_strain(q, self.numerics.dynamics);
        let g = self.gravity_vector();
        let mut u = 0.0;
        self.for_each_mass_point(&xi, |mass, pt| u -= mass * g.dot(&pt.p));
        u
    }

    /// Elastic energy of the nominal stiffness `½ Σ_j eᵀ Ŝ_j e`, J (its gradient is K(q)).
    pub fn elastic_potential(&self, q: &Vec3) -> f64 {
        let k0 = self.elastic_force(&Vec3::zeros());
        0.5 * q.dot(&(self.d.k_mat * q)) + k0.dot(q)
    }

    /// Nominal elastic force `K(q) = Σ_j J_βᵀ Ŝ_j (J_β ξ − ξ_eq,j)` (raw strain, never snapped).
    pub fn elastic_force(&self, q: &Vec3) -> Vec3 {
        let p = &self.params;
        let xi = self.strain(q);
        let mut k = Vec3::zeros();
        for j in 0..2 {
            let e = self.rod_strain_error(&xi, j);
            let v = Vec3::new(
                p.s_b_hat[j] * e[0] + p.s_b_sh[j] * e[1],
                p.s_b_sh[j] * e[0] + p.s_sh_hat[j] * e[1],
                p.s_a_hat[j] * e[2],
            );
            k += j_beta(p.roff_m[j]).transpose() * v;
        }
        k
    }

    fn rod_strain_error(&self, xi: &Vec3, j: usize) -> Vec3 {
        let p = &self.params;
        j_beta(p.roff_m[j]) * xi - Vec3::new(p.kappa_b_eq[j], p.sigma_sh_eq[j], p.sigma_a_eq[j])
    }

    /// Actuation force `α(q, φ)` (spec §4.6): rest-length elongation and twist-dependent
    /// stiffness of each rod, with handedness. Quadratic in φ, affine in q, `α(q, 0) = 0`.
    pub fn actuation(&self, q: &Vec3, phi: &Vec2) -> Vec3 {
        let p = &self.params;
        let xi = self.strain(q);
        let mut alpha = Vec3::zeros();
        for j in 0..2 {
            let t = p.handedness[j] * phi[j] / p.l_m;
            let e = self.rod_strain_error(&xi, j);
            let v = Vec3::new(
                -p.c_s_b[j] * t * e[0],
                -p.c_s_sh[j] * t * e[1],
                -p.c_s_a[j] * t * e[2] + (p.s_a_hat[j] + p.c_s_a[j] * t) * p.c_varepsilon[j] * t,
            );
            alpha += Vec3::new(v[0] + p.roff_m[j] * v[2], v[1], v[2]);
        }
        alpha
    }

    /// `∂α/∂φ` (3×2).
    pub fn actuation_jacobian(&self, q: &Vec3, phi: &Vec2) -> Mat3x2 {
        let p = &self.params;
        let xi = self.strain(q);
        let mut out = Mat3x2::zeros();
        for j in 0..2 {
            let h = p.handedness[j];
            let t = h * phi[j] / p.l_m;
            let e = self.rod_strain_error(&xi, j);
            let dv = Vec3::new(
                -p.c_s_b[j] * e[0],
                -p.c_s_sh[j] * e[1],
                -p.c_s_a[j] * e[2] + p.c_varepsilon[j] * (p.s_a_hat[j] + 2.0 * p.c_s_a[j] * t),
            ) * (h / p.l_m);
            out.set_column(j, &Vec3::new(dv[0] + p.roff_m[j] * dv[2], dv[1], dv[2]));
        }
        out
    }

    /// `∂α/∂q` (constant in q).
    pub fn actuation_q_jacobian(&self, phi: &Vec2) -> Mat3 {
        let p = &self.params;
        let mut out = Mat3::zeros();
        for j in 0..2 {
            let t = p.handedness[j] * phi[j] / p.l_m;
            let jb = j_beta(p.roff_m[j]);
            let diag = Mat3::from_diagonal(&Vec3::new(p.c_s_b[j], p.c_s_sh[j], p.c_s_a[j]));
            out -= jb.transpose() * diag * jb * t;
        }
        out
    }

    /// Forward dynamics `q̈ = M⁻¹(α − C q̇ − G − K − D q̇ + τ_ext)` with the given damping
    /// matrix (the plant may scale the nominal one) and an external generalized force.
    ///
    /// # Errors
    ///
    /// [`ModelError::NonFinite`] for non-finite inputs, [`ModelError::SingularMass`] if the
    /// Cholesky factorization of M fails.
    pub fn forward_dynamics(
        &self,
        q: &Vec3,
        qd: &Vec3,
        phi: &Vec2,
        damping: &Mat3,
        tau_ext: &Vec3,
    ) -> Result<Vec3, ModelError> {
        check_finite("q", q.as_slice())?;
        check_finite("qdot", qd.as_slice())?;
        check_finite("phi", phi.as_slice())?;
        check_finite("tau_ext", tau_ext.as_slice())?;
        let (t, cqd) = self.accumulate::<C_VECTOR>(q, qd, true);
        let rhs =
            self.actuation(q, phi) - cqd - t.g - self.elastic_force(q) - damping * qd + tau_ext;
        let chol = t.m.cholesky().ok_or(ModelError::SingularMass {
            q: [q[0], q[1], q[2]],
        })?;
        let qdd = chol.solve(&rhs);
        check_finite("qddot", qdd.as_slice())?;
        Ok(qdd)
    }

    /// Static residual `G + K − α` and its Jacobian in q (for the steady-state Newton solve).
    pub fn static_jacobian(&self, q: &Vec3, phi: &Vec2) -> StaticJacobian {
        let xi = self.effective_strain(q, self.numerics.dynamics);
        let g = self.gravity_vector();
        let mut grav = Vec3::zeros();
        let mut dgrav = Mat3::zeros();
        self.for_each_mass_point(&xi, |mass, pt| {
            grav -= pt.j.transpose() * g * mass;
            dgrav -= pt.hessian_dot(&g) * mass;
        });
        StaticJacobian {
            residual: grav + self.elastic_force(q) - self.actuation(q, phi),
            jacobian: dgrav + self.d.k_mat - self.actuation_q_jacobian(phi),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{HsaParams, ModelNumerics};
    use super::*;

    fn model() -> HsaModel {
        HsaModel::new(HsaParams::default(), ModelNumerics::EXACT).unwrap()
    }

    #[test]
    fn straight_robot_gravity_matches_the_spec() {
        let g = model().gravity(&Vec3::zeros());
        assert!(g[0].abs() < 1e-18 && g[1].abs() < 1e-18);
        assert!((g[2] + 0.06481085292858631).abs() < 1e-15);
    }

    #[test]
    fn gravity_is_the_gradient_of_the_potential() {
        let m = model();
        let q = Vec3::new(4.0, -0.02, 0.3);
        let h = 1e-6;
        let g = m.gravity(&q);
        for k in 0..3 {
            let mut dq = Vec3::zeros();
            dq[k] = h;
            let fd = (m.gravity_potential(&(q + dq)) - m.gravity_potential(&(q - dq))) / (2.0 * h);
            assert!((fd - g[k]).abs() < 1e-9, "component {k}: {fd} vs {}", g[k]);
        }
    }

    #[test]
    fn actuation_vanishes_without_twist_and_its_jacobians_match_differences() {
        let m = model();
        let q = Vec3::new(-2.0, 0.01, 0.25);
        assert_eq!(m.actuation(&q, &Vec2::zeros()), Vec3::zeros());
        let phi = Vec2::new(1.2, 2.9);
        let h = 1e-6;
        let ja = m.actuation_jacobian(&q, &phi);
        for k in 0..2 {
            let mut dp = Vec2::zeros();
            dp[k] = h;
            let fd = (m.actuation(&q, &(phi + dp)) - m.actuation(&q, &(phi - dp))) / (2.0 * h);
            assert!((fd - ja.column(k)).abs().max() < 1e-9);
        }
        let jq = m.actuation_q_jacobian(&phi);
        for k in 0..3 {
            let mut dq = Vec3::zeros();
            dq[k] = h;
            let fd = (m.actuation(&(q + dq), &phi) - m.actuation(&(q - dq), &phi)) / (2.0 * h);
            assert!((fd - jq.column(k)).abs().max() < 1e-9);
        }
    }

    #[test]
    fn forward_dynamics_uses_the_same_coriolis_force_as_the_matrix() {
        let m = model();
        let (q, qd, phi) = (
            Vec3::new(-7.0, 0.03, 0.2),
            Vec3::new(15.0, -0.1, 0.5),
            Vec2::new(2.0, 0.5),
        );
        let d = m.damping_matrix();
        let t = m.dynamics(&q, &qd);
        let rhs = m.actuation(&q, &phi) - t.c * qd - t.g - m.elastic_force(&q) - d * qd;
        let want = t.m.cholesky().unwrap().solve(&rhs);
        let got = m
            .forward_dynamics(&q, &qd, &phi, &d, &Vec3::zeros())
            .unwrap();
        assert!(
            (got - want).abs().max() <= 1e-10 * want.abs().max(),
            "{got:?} vs {want:?}"
        );
    }

    #[test]
    fn static_jacobian_matches_differences() {
        let m = model();
        let q = Vec3::new(6.0, -0.04, 0.2);
        let phi = Vec2::new(0.3, 3.0);
        let sj = m.static_jacobian(&q, &phi);
        let h = 1e-7;
        for k in 0..3 {
            let mut dq = Vec3::zeros();
            dq[k] = h;
            let fd = (m.static_jacobian(&(q + dq), &phi).residual
                - m.static_jacobian(&(q - dq), &phi).residual)
                / (2.0 * h);
            assert!(
                (fd - sj.jacobian.column(k)).abs().max() < 1e-7,
                "column {k}"
            );
        }
    }
}
