//! Forward kinematics (backbone, rods, platform, end effector), the pose Jacobian and its time
//! derivative, closed-form inverse kinematics and the drawable robot shape (spec §3).
//!
//! Every body point is `p(s) + R(κ s)·o` for an arc length `s` and an offset `o` in the local
//! frame of the backbone at `s` (rods: `o = (roff, 0)`; platform, payload and end effector:
//! `s = l`). [`PointKin`] carries its position, Jacobian and the non-zero second derivatives,
//! which give J̇, the Coriolis matrix and ∂G/∂q without differentiating numerically.

use super::series::Shape;
use super::{HsaModel, Mat2x3, Mat3, ModelError, Numerics, Pose, Vec2, Vec3, check_finite};

/// Position, Jacobian `∂p/∂ξ` and second derivatives of one body point.
///
/// Only `∂²p/∂κ²`, `∂²p/∂κ∂σ_sh` and `∂²p/∂κ∂σ_a` are non-zero: p is affine in (σ_sh, σ_a).
#[derive(Debug, Clone, Copy)]
pub(crate) struct PointKin {
    pub p: Vec2,
    pub j: Mat2x3,
    pub h00: Vec2,
    pub h01: Vec2,
    pub h02: Vec2,
}

impl PointKin {
    /// `J̇ = Σ_k ∂J/∂ξ_k ξ̇_k`.
    #[inline]
    pub fn jdot(&self, qd: &Vec3) -> Mat2x3 {
        let c0 = self.h00 * qd[0] + self.h01 * qd[1] + self.h02 * qd[2];
        let c1 = self.h01 * qd[0];
        let c2 = self.h02 * qd[0];
        Mat2x3::new(c0[0], c1[0], c2[0], c0[1], c1[1], c2[1])
    }

    /// `Σ_a v_a ∂²p_a/∂ξ_i∂ξ_k` (3×3, symmetric): used for ∂G/∂q.
    #[inline]
    pub fn hessian_dot(&self, v: &Vec2) -> Mat3 {
        let h00 = self.h00.dot(v);
        let h01 = self.h01.dot(v);
        let h02 = self.h02.dot(v);
        Mat3::new(h00, h01, h02, h01, 0.0, 0.0, h02, 0.0, 0.0)
    }
}

/// End-effector pose, pose Jacobian and its time derivative at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EeKinematics {
    /// End-effector pose `χ_ee`.
    pub pose: Pose,
    /// Pose Jacobian `∂χ_ee/∂q` (3×3; row 2 is `[l, 0, 0]`).
    pub j: Mat3,
    /// `J̇(q, q̇)`.
    pub jdot: Mat3,
}

/// The platform as drawn: a rectangle centred on the platform pose.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlatformShape {
    /// Centre of the platform cuboid in the base frame, m.
    pub center_m: [f64; 2],
    /// Orientation (of the backbone tip), rad.
    pub theta_rad: f64,
    /// Width (lateral extent), m.
    pub width_m: f64,
    /// Height (thickness along the backbone tangent), m.
    pub height_m: f64,
}

/// Everything a renderer needs to draw the robot, in the base frame (m).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RobotShape {
    /// Both rod centrelines as the original renderer draws them: the start of the proximal cap,
    /// the rod from s = 0 to s = l, then the end of the distal cap (`samples + 2` points).
    pub rods: [Vec<[f64; 2]>; 2],
    /// Virtual backbone from s = 0 to s = l (`samples` points; the original does not draw it).
    pub backbone: Vec<[f64; 2]>,
    /// The platform rectangle.
    pub platform: PlatformShape,
    /// End-effector pose.
    pub end_effector: Pose,
}

impl HsaModel {
    /// Position, Jacobian and second derivatives of the point `p(s) + R(κ s)·o`, with κ already
    /// the effective (possibly snapped) curvature and `sh = Shape::at(κ s)`.
    #[inline]
    pub(crate) fn point_kin(&self, xi: &Vec3, s: f64, o: &Vec2, sh: &Shape) -> PointKin {
        let (a, b) = (xi[1], xi[2]);
        let s2 = s * s;
        let (sin, cos) = (sh.sin, sh.cos);
        let ro = Vec2::new(cos * o[0] - sin * o[1], sin * o[0] + cos * o[1]);
        let dro = Vec2::new(-sin * o[0] - cos * o[1], cos * o[0] - sin * o[1]);
        let p = Vec2::new(
            s * (a * sh.s - b * sh.cm),
            self.d.lpc + s * (a * sh.cm + b * sh.s),
        ) + ro;
        let dk = Vec2::new(a * sh.ds - b * sh.dcm, a * sh.dcm + b * sh.ds) * s2 + dro * s;
        let ja = Vec2::new(sh.s, sh.cm) * s;
        let jb = Vec2::new(-sh.cm, sh.s) * s;
        let h00 =
            Vec2::new(a * sh.d2s - b * sh.d2cm, a * sh.d2cm + b * sh.d2s) * (s2 * s) - ro * s2;
        let h01 = Vec2::new(sh.ds, sh.dcm) * s2;
        let h02 = Vec2::new(-sh.dcm, sh.ds) * s2;
        PointKin {
            p,
            j: Mat2x3::new(dk[0], ja[0], jb[0], dk[1], ja[1], jb[1]),
            h00,
            h01,
            h02,
        }
    }

    /// Strain with κ replaced by its effective value under `numerics`.
    #[inline]
    pub(crate) fn effective_strain(&self, q: &Vec3, numerics: Numerics) -> Vec3 {
        let mut xi = self.strain(q);
        xi[0] = numerics.effective_kappa(xi[0]);
        xi
    }

    fn ee_point(&self, q: &Vec3) -> (PointKin, f64) {
        let xi = self.effective_strain(q, self.numerics.kinematics);
        let l = self.d.l;
        let sh = Shape::at(xi[0] * l);
        (
            self.point_kin(&xi, l, &self.d.o_ee, &sh),
            xi[0] * l + self.d.off_theta,
        )
    }

    /// End-effector pose `χ_ee = FK(q)`.
    pub fn fk_ee(&self, q: &Vec3) -> Pose {
        let (pt, theta) = self.ee_point(q);
        Pose {
            x_m: pt.p[0],
            y_m: pt.p[1],
            theta_rad: theta,
        }
    }

    /// Pose Jacobian `J(q) = ∂χ_ee/∂q` (3×3).
    pub fn jacobian(&self, q: &Vec3) -> Mat3 {
        let (pt, _) = self.ee_point(q);
        self.pose_jacobian(&pt)
    }

    fn pose_jacobian(&self, pt: &PointKin) -> Mat3 {
        let mut j = Mat3::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&pt.j);
        j[(2, 0)] = self.d.l;
        j
    }

    /// Pose, Jacobian and `J̇(q, q̇)` of the end effector in one evaluation.
    pub fn ee_kinematics(&self, q: &Vec3, qd: &Vec3) -> EeKinematics {
        let (pt, theta) = self.ee_point(q);
        let mut jdot = Mat3::zeros();
        jdot.fixed_view_mut::<2, 3>(0, 0).copy_from(&pt.jdot(qd));
        EeKinematics {
            pose: Pose {
                x_m: pt.p[0],
                y_m: pt.p[1],
                theta_rad: theta,
            },
            j: self.pose_jacobian(&pt),
            jdot,
        }
    }

    /// `J̇(q, q̇)` of the pose Jacobian.
    pub fn jacobian_dot(&self, q: &Vec3, qd: &Vec3) -> Mat3 {
        self.ee_kinematics(q, qd).jdot
    }

    /// End-effector velocity `χ̇_ee = J(q) q̇`.
    pub fn ee_velocity(&self, q: &Vec3, qd: &Vec3) -> Vec3 {
        self.jacobian(q) * qd
    }

    fn local_pose(&self, q: &Vec3, s: f64, o: &Vec2) -> Pose {
        let xi = self.effective_strain(q, self.numerics.kinematics);
        let sh = Shape::at(xi[0] * s);
        let pt = self.point_kin(&xi, s, o, &sh);
        Pose {
            x_m: pt.p[0],
            y_m: pt.p[1],
            theta_rad: xi[0] * s,
        }
    }

    /// Pose of the virtual backbone at arc length `s_m` ∈ `[0, l]` (values outside are
    /// extrapolated along the constant strain).
    pub fn backbone_pose(&self, q: &Vec3, s_m: f64) -> Pose {
        self.local_pose(q, s_m, &Vec2::zeros())
    }

    /// Pose of the centreline of rod `rod` (0 or 1) at arc length `s_m`.
    ///
    /// # Errors
    ///
    /// [`ModelError::BadRod`] if `rod > 1`.
    pub fn rod_pose(&self, q: &Vec3, rod: usize, s_m: f64) -> Result<Pose, ModelError> {
        let roff = *self
            .d
            .roff
            .get(rod)
            .ok_or(ModelError::BadRod { index: rod })?;
        Ok(self.local_pose(q, s_m, &Vec2::new(roff, 0.0)))
    }

    /// Pose of the platform centre (the cuboid's centre, rendering only).
    pub fn platform_pose(&self, q: &Vec3) -> Pose {
        self.local_pose(q, self.d.l, &self.d.o_platform)
    }

    /// The robot as the projection view draws it, rods sampled at `samples` points on
    /// `[0, l]` (at least 2; the original uses 25).
    pub fn shape(&self, q: &Vec3, samples: usize) -> RobotShape {
        let n = samples.max(2);
        let l = self.d.l;
        let xi = self.effective_strain(q, self.numerics.kinematics);
        let mut rods: [Vec<[f64; 2]>; 2] = [Vec::with_capacity(n + 2), Vec::with_capacity(n + 2)];
        let mut backbone = Vec::with_capacity(n);
        for (j, rod) in rods.iter_mut().enumerate() {
            let o = Vec2::new(self.d.roff[j], 0.0);
            for i in 0..n {
                let s = l * i as f64 / (n - 1) as f64;
                let sh = Shape::at(xi[0] * s);
                let pt = self.point_kin(&xi, s, &o, &sh);
                if i == 0 {
                    // Start of the proximal cap: straight down the base y axis.
                    rod.push([pt.p[0], pt.p[1] - self.d.lpc]);
                }
                rod.push([pt.p[0], pt.p[1]]);
                if j == 0 {
                    let c = self.point_kin(&xi, s, &Vec2::zeros(), &sh);
                    backbone.push([c.p[0], c.p[1]]);
                }
                if i == n - 1 {
                    // End of the distal cap: along the tip tangent.
                    let ldc = self.params.ldc_m;
                    rod.push([pt.p[0] - ldc * sh.sin, pt.p[1] + ldc * sh.cos]);
                }
            }
        }
        let pf = self.platform_pose(q);
        RobotShape {
            rods,
            backbone,
            platform: PlatformShape {
                center_m: [pf.x_m, pf.y_m],
                theta_rad: pf.theta_rad,
                width_m: self.params.pcudim_m[0],
                height_m: self.params.pcudim_m[1],
            },
            end_effector: self.fk_ee(q),
        }
    }

    /// Closed-form inverse kinematics `χ_ee → q` (spec §3.4).
    ///
    /// With [`Numerics::Reference`] kinematics the bending angle is nudged by `sgn(ϑ)·ε` as in
    /// the original (so a round trip biases κ by `±ε/l`); with [`Numerics::Exact`] it is not.
    /// The formulas are evaluated through `(ϑ/2)·cot(ϑ/2)`, without the original's
    /// `1/(cos ϑ − 1)` cancellation.
    ///
    /// # Errors
    ///
    /// [`ModelError::NonFinite`] if the pose is not finite.
    pub fn ik_ee(&self, pose: &Pose) -> Result<Vec3, ModelError> {
        check_finite("pose", &[pose.x_m, pose.y_m, pose.theta_rad])?;
        let l = self.d.l;
        let th = pose.theta_rad - self.d.off_theta;
        let (st, ct) = th.sin_cos();
        let o = self.d.o_ee;
        // Distal frame (backbone tip) relative to the start of the backbone.
        let px = pose.x_m - (ct * o[0] - st * o[1]);
        let py = pose.y_m - (st * o[0] + ct * o[1]) - self.d.lpc;
        let mut vartheta = st.atan2(ct);
        if let Numerics::Reference { eps } = self.numerics.kinematics {
            vartheta += if vartheta >= 0.0 { eps } else { -eps };
        }
        let half = 0.5 * vartheta;
        // g = (ϑ/2)·cot(ϑ/2), smooth with g(0) = 1.
        let g = if half.abs() < 1e-4 {
            1.0 - half * half / 3.0
        } else {
            half * half.cos() / half.sin()
        };
        let xi = Vec3::new(
            vartheta / l,
            (half * py + g * px) / l,
            (-half * px + g * py) / l,
        );
        Ok(xi - self.d.xi_eq)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{HsaParams, ModelNumerics};
    use super::*;

    fn model(numerics: ModelNumerics) -> HsaModel {
        HsaModel::new(HsaParams::default(), numerics).unwrap()
    }

    #[test]
    fn straight_robot_pose() {
        let m = model(ModelNumerics::EXACT);
        let p = m.fk_ee(&Vec3::zeros());
        assert!(p.x_m.abs() < 1e-18 && (p.y_m - 0.135).abs() < 1e-15 && p.theta_rad == 0.0);
    }

    #[test]
    fn without_end_effector_the_tip_is_the_platform_surface() {
        let m = HsaModel::new(HsaParams::fpu_without_end_effector(), ModelNumerics::EXACT).unwrap();
        let p = m.fk_ee(&Vec3::zeros());
        assert!((p.y_m - 0.110).abs() < 1e-15, "{p:?}");
        let with = model(ModelNumerics::EXACT);
        assert!((with.moving_mass_kg() - m.moving_mass_kg() - 0.018).abs() < 1e-15);
    }

    #[test]
    fn jacobian_and_its_derivative_match_finite_differences() {
        let m = model(ModelNumerics::EXACT);
        for q in [
            Vec3::new(3.2, -0.02, 0.3),
            Vec3::new(-11.0, 0.04, 0.1),
            Vec3::new(1e-7, 0.01, 0.05),
        ] {
            let qd = Vec3::new(2.0, -0.1, 0.4);
            let j = m.jacobian(&q);
            let h = 1e-6;
            for k in 0..3 {
                let mut dq = Vec3::zeros();
                dq[k] = h;
                let fd =
                    (m.fk_ee(&(q + dq)).to_vector() - m.fk_ee(&(q - dq)).to_vector()) / (2.0 * h);
                assert!((fd - j.column(k)).abs().max() < 1e-8, "J col {k} at {q:?}");
            }
            let h = 1e-6;
            let fd = (m.jacobian(&(q + qd * h)) - m.jacobian(&(q - qd * h))) / (2.0 * h);
            assert!(
                (fd - m.jacobian_dot(&q, &qd)).abs().max() < 1e-7,
                "Jdot at {q:?}"
            );
        }
    }

    #[test]
    fn ik_inverts_fk() {
        let exact = model(ModelNumerics::EXACT);
        let reference = model(ModelNumerics::REFERENCE_PLANT);
        for q in [
            Vec3::new(5.0, -0.03, 0.2),
            Vec3::new(-0.5, 0.001, 0.4),
            Vec3::zeros(),
            Vec3::new(1e-9, 0.01, 0.1),
        ] {
            let back = exact.ik_ee(&exact.fk_ee(&q)).unwrap();
            assert!((back - q).abs().max() < 1e-12, "exact round trip at {q:?}");
            // Reference mode: κ is biased by ±ε/l as the original's IK does.
            let back = reference.ik_ee(&exact.fk_ee(&q)).unwrap();
            let bias = 1e-6 / 0.059;
            assert!(
                ((back[0] - q[0]).abs() - bias).abs() < 1e-12,
                "biased round trip"
            );
        }
        assert!(
            exact
                .ik_ee(&Pose {
                    x_m: f64::NAN,
                    ..Pose::default()
                })
                .is_err()
        );
    }

    #[test]
    fn shape_has_cap_points() {
        let m = model(ModelNumerics::EXACT);
        let s = m.shape(&Vec3::zeros(), 25);
        assert_eq!(s.rods[0].len(), 27);
        assert_eq!(s.rods[0][0], [-0.024, 0.0]);
        let last = s.rods[1][26];
        assert!((last[0] - 0.024).abs() < 1e-15 && (last[1] - 0.098).abs() < 1e-15);
        assert!((s.platform.center_m[1] - 0.104).abs() < 1e-15);
        assert!(m.rod_pose(&Vec3::zeros(), 2, 0.0).is_err());
    }
}
