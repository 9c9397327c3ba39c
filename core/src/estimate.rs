//! State estimation from measurements: the causal Savitzky–Golay derivative used for velocities,
//! and the motion-capture frame maps (world → base, marker offsets, base → planar pose).
//!
//! **Savitzky–Golay.** [`SavGolDerivative`] keeps the last `window` samples and returns, at every
//! new sample, the first derivative of the least-squares polynomial of order `polyorder` through
//! them, evaluated *at the newest sample* (causal: no look-ahead). The coefficients equal SciPy's
//! `savgol_coeffs(window, polyorder, deriv=1, delta=1, pos=window-1, use='dot')`; the sample
//! spacing is the mean spacing of the samples in the window, as the original velocity estimator
//! passes `delta = mean Δt` (spec `bmi-pipeline.md` §e.4, `hsa-model.md` §5.3). Golden values from
//! SciPy are in `core/tests/data/savgol*.json` (regenerate with `scripts/golden/savgol.py`).
//!
//! **Frames** (spec `bmi-pipeline.md` §e.3). Motive streams rigid bodies in its world frame
//! ("Y up"). Only the *position* of the base body is used; the base frame is
//! `T_W0 = [R_q | t_base]·Trans(offset_base)` with a fixed rotation `R_q`, and every body maps to
//! `T_0B = T_W0⁻¹ · T_WB · [R_q | 0]`. The end-effector point is the platform body position minus
//! `R_0B · offset_platform`, and the planar pose is `(x, y, θ) = (−p_y, p_z, −roll_x)` with
//! `roll_x` the first angle of SciPy's extrinsic `"xyz"` Euler decomposition of `R_0B`.
//!
//! Invariants: no allocation after construction; non-finite input and non-increasing timestamps
//! are refused as errors, never turned into NaN output.

use std::f64::consts::FRAC_1_SQRT_2;

use nalgebra::{
    DMatrix, DVector, Isometry3, Quaternion, SVector, Translation3, UnitQuaternion, Vector3,
};

/// The planar end-effector pose `[x_m, y_m, theta_rad]` in the robot base frame.
pub type PlanarPose = SVector<f64, 3>;

/// Why an estimator refused its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// The window cannot carry a polynomial of that order with a derivative.
    #[error(
        "Savitzky–Golay window {window} must be larger than the polynomial order {polyorder}, and the order at least 1"
    )]
    BadWindow {
        /// Window length, samples.
        window: usize,
        /// Polynomial order.
        polyorder: usize,
    },
    /// A value was NaN or infinite.
    #[error("non-finite value in `{field}`")]
    NonFinite {
        /// Which input.
        field: &'static str,
    },
    /// A timestamp did not increase.
    #[error("timestamp {t_secs} s does not follow the previous one ({previous_secs} s)")]
    NonIncreasingTime {
        /// The refused timestamp.
        t_secs: f64,
        /// The newest accepted timestamp.
        previous_secs: f64,
    },
    /// A quaternion had (nearly) zero norm.
    #[error("quaternion `{field}` has zero norm")]
    ZeroQuaternion {
        /// Which input.
        field: &'static str,
    },
}

/// SciPy's `savgol_coeffs(window, polyorder, deriv=1, delta=1, pos=window-1, use='dot')`: weights,
/// oldest sample first, whose dot product with `window` evenly spaced samples is the slope at the
/// newest sample per unit spacing.
///
/// # Errors
/// [`EstimateError::BadWindow`] unless `1 <= polyorder < window`.
pub fn savgol_derivative_coefficients(
    window: usize,
    polyorder: usize,
) -> Result<Vec<f64>, EstimateError> {
    if polyorder == 0 || polyorder >= window {
        return Err(EstimateError::BadWindow { window, polyorder });
    }
    // Positions are scaled to [-1, 0] so the Vandermonde matrix stays well conditioned; the slope
    // per unit spacing is the scaled slope divided by the scale.
    let scale = (window - 1) as f64;
    let a = DMatrix::from_fn(window, polyorder + 1, |k, j| {
        let s = (k as f64 - scale) / scale;
        s.powi(j as i32)
    });
    // Least squares through QR: coefficients of the fit are R⁻¹Qᵀy, so the weights that yield the
    // linear coefficient are row 1 of R⁻¹Qᵀ, i.e. Q·(R⁻ᵀ e₁).
    let qr = a.qr();
    let r = qr.r();
    let q = qr.q();
    let mut e1 = DVector::zeros(polyorder + 1);
    e1[1] = 1.0;
    let z = r
        .transpose()
        .solve_lower_triangular(&e1)
        .ok_or(EstimateError::BadWindow { window, polyorder })?;
    let c = q * z;
    Ok(c.iter().map(|w| w / scale).collect())
}

/// Causal Savitzky–Golay first derivative of a `D`-dimensional signal at its newest sample.
#[derive(Debug, Clone)]
pub struct SavGolDerivative<const D: usize> {
    coeffs: Vec<f64>,
    times_secs: Vec<f64>,
    values: Vec<SVector<f64, D>>,
    /// Index of the oldest sample in the ring.
    head: usize,
    len: usize,
}

impl<const D: usize> SavGolDerivative<D> {
    /// The estimator of the original robot: window 20, cubic.
    ///
    /// # Errors
    /// Never in practice; kept fallible because [`Self::new`] is.
    pub fn paper() -> Result<Self, EstimateError> {
        Self::new(20, 3)
    }

    /// An estimator over `window` samples with a polynomial of order `polyorder`.
    ///
    /// # Errors
    /// [`EstimateError::BadWindow`] unless `1 <= polyorder < window`.
    pub fn new(window: usize, polyorder: usize) -> Result<Self, EstimateError> {
        let coeffs = savgol_derivative_coefficients(window, polyorder)?;
        Ok(Self {
            coeffs,
            times_secs: vec![0.0; window],
            values: vec![SVector::zeros(); window],
            head: 0,
            len: 0,
        })
    }

    /// Window length, samples.
    pub fn window(&self) -> usize {
        self.coeffs.len()
    }

    /// The unit-spacing weights, oldest first.
    pub fn coefficients(&self) -> &[f64] {
        &self.coeffs
    }

    /// Whether the window is full (derivatives are available).
    pub fn is_full(&self) -> bool {
        self.len == self.coeffs.len()
    }

    /// Forgets every sample (after a dropout, so the window never spans a gap).
    pub fn reset(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Adds a sample and returns the derivative at it (units of `value` per second), or `None`
    /// while fewer than `window` samples have been seen (or if the derivative overflows).
    ///
    /// # Errors
    /// [`EstimateError::NonFinite`] or [`EstimateError::NonIncreasingTime`]; the sample is then
    /// not added and the state is unchanged.
    pub fn push(
        &mut self,
        t_secs: f64,
        value: &SVector<f64, D>,
    ) -> Result<Option<SVector<f64, D>>, EstimateError> {
        if !t_secs.is_finite() {
            return Err(EstimateError::NonFinite { field: "t_secs" });
        }
        if value.iter().any(|v| !v.is_finite()) {
            return Err(EstimateError::NonFinite { field: "value" });
        }
        let n = self.coeffs.len();
        if self.len > 0 {
            let newest = (self.head + self.len - 1) % n;
            let previous_secs = self.times_secs[newest];
            if t_secs <= previous_secs {
                return Err(EstimateError::NonIncreasingTime {
                    t_secs,
                    previous_secs,
                });
            }
        }
        let slot = (self.head + self.len) % n;
        self.times_secs[slot] = t_secs;
        self.values[slot] = *value;
        if self.len < n {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % n;
        }
        if self.len < n {
            return Ok(None);
        }
        let oldest_secs = self.times_secs[self.head];
        let mean_dt_secs = (t_secs - oldest_secs) / (n - 1) as f64;
        let mut slope = SVector::<f64, D>::zeros();
        for (k, w) in self.coeffs.iter().enumerate() {
            slope += self.values[(self.head + k) % n] * *w;
        }
        let derivative = slope / mean_dt_secs;
        // Extreme inputs (spacing near zero, values near f64::MAX) can overflow: no NaN out.
        Ok(derivative
            .iter()
            .all(|v| v.is_finite())
            .then_some(derivative))
    }
}

/// The fixed frame map from Motive's world frame to the robot base, and the marker offsets.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct MocapFrameMap {
    /// Fixed rotation `R_q` of the base frame in the world frame, quaternion `(x, y, z, w)`.
    /// Default `(−0.7071068, 0, 0, 0.7071068)` (here ±1/√2, the same rotation after
    /// normalisation): −90° about x (`world_to_base_y_up.yaml`).
    pub world_from_base_rotation_xyzw: [f64; 4],
    /// Base markers relative to the base origin, along the base axes, metres. Default
    /// `(0, 0, 0.0035)`: markers 3.5 mm above the base plate.
    pub base_marker_offset_m: [f64; 3],
    /// Platform marker centroid relative to the end-effector surface, in the platform body frame,
    /// metres. Default `(0, 0, 0.007)`.
    pub platform_marker_offset_m: [f64; 3],
}

impl Default for MocapFrameMap {
    fn default() -> Self {
        Self {
            world_from_base_rotation_xyzw: [-FRAC_1_SQRT_2, 0.0, 0.0, FRAC_1_SQRT_2],
            base_marker_offset_m: [0.0, 0.0, 0.0035],
            platform_marker_offset_m: [0.0, 0.0, 0.007],
        }
    }
}

/// Builds a unit quaternion from `(x, y, z, w)`, refusing non-finite or zero-norm input.
///
/// # Errors
/// [`EstimateError::NonFinite`] or [`EstimateError::ZeroQuaternion`].
pub fn unit_quaternion_xyzw(
    xyzw: [f64; 4],
    field: &'static str,
) -> Result<UnitQuaternion<f64>, EstimateError> {
    if xyzw.iter().any(|v| !v.is_finite()) {
        return Err(EstimateError::NonFinite { field });
    }
    let q = Quaternion::new(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    if q.norm() < 1e-9 {
        return Err(EstimateError::ZeroQuaternion { field });
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

fn finite3(v: [f64; 3], field: &'static str) -> Result<Vector3<f64>, EstimateError> {
    if v.iter().any(|x| !x.is_finite()) {
        return Err(EstimateError::NonFinite { field });
    }
    Ok(Vector3::from(v))
}

impl MocapFrameMap {
    /// `T_W0 = [R_q | t_base]·Trans(offset_base)`: the base frame in the world frame, from the
    /// measured position of the base body (its orientation is ignored, as in the original).
    ///
    /// # Errors
    /// Non-finite input or a zero quaternion in the map.
    pub fn world_from_base(
        &self,
        base_body_in_world_m: [f64; 3],
    ) -> Result<Isometry3<f64>, EstimateError> {
        let r_q = unit_quaternion_xyzw(
            self.world_from_base_rotation_xyzw,
            "world_from_base_rotation_xyzw",
        )?;
        let t = finite3(base_body_in_world_m, "base position")?;
        let offset = finite3(self.base_marker_offset_m, "base_marker_offset_m")?;
        Ok(Isometry3::from_parts(Translation3::from(t), r_q)
            * Isometry3::from_parts(Translation3::from(offset), UnitQuaternion::identity()))
    }

    /// `T_0B = T_W0⁻¹ · T_WB · [R_q | 0]`: a body given in the world frame, in the base frame.
    ///
    /// # Errors
    /// Non-finite input or a zero quaternion.
    pub fn body_in_base(
        &self,
        world_from_base: &Isometry3<f64>,
        body_position_in_world_m: [f64; 3],
        body_orientation_in_world_xyzw: [f64; 4],
    ) -> Result<Isometry3<f64>, EstimateError> {
        let r_q = unit_quaternion_xyzw(
            self.world_from_base_rotation_xyzw,
            "world_from_base_rotation_xyzw",
        )?;
        let t = finite3(body_position_in_world_m, "body position")?;
        let r = unit_quaternion_xyzw(body_orientation_in_world_xyzw, "body orientation")?;
        let world_from_body = Isometry3::from_parts(Translation3::from(t), r);
        Ok(world_from_base.inverse()
            * world_from_body
            * Isometry3::from_parts(Translation3::identity(), r_q))
    }

    /// The planar end-effector pose `(x, y, θ) = (−p_y, p_z, −roll_x)` from the platform body in
    /// the base frame, after subtracting the marker offset `R_0B · offset_platform`.
    ///
    /// # Errors
    /// A non-finite offset.
    pub fn planar_pose(
        &self,
        platform_in_base: &Isometry3<f64>,
    ) -> Result<PlanarPose, EstimateError> {
        let offset = finite3(self.platform_marker_offset_m, "platform_marker_offset_m")?;
        let r = platform_in_base.rotation;
        let p = platform_in_base.translation.vector - r * offset;
        let m = r.to_rotation_matrix();
        // SciPy "xyz" (extrinsic) Euler: R = Rz(γ)·Ry(β)·Rx(α), so α = atan2(R₂₁, R₂₂).
        let roll_x = m[(2, 1)].atan2(m[(2, 2)]);
        Ok(PlanarPose::new(-p.y, p.z, -roll_x))
    }

    /// The whole chain: base body position and platform body pose in the world frame → planar
    /// end-effector pose in the base frame.
    ///
    /// # Errors
    /// Non-finite input or a zero quaternion.
    pub fn ee_pose_from_world(
        &self,
        base_body_in_world_m: [f64; 3],
        platform_position_in_world_m: [f64; 3],
        platform_orientation_in_world_xyzw: [f64; 4],
    ) -> Result<PlanarPose, EstimateError> {
        let world_from_base = self.world_from_base(base_body_in_world_m)?;
        let platform = self.body_in_base(
            &world_from_base,
            platform_position_in_world_m,
            platform_orientation_in_world_xyzw,
        )?;
        self.planar_pose(&platform)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn coefficients_differentiate_polynomials_up_to_the_order_exactly() {
        let c = savgol_derivative_coefficients(20, 3).unwrap();
        // Slope of t³ − 2t² + 5t at t = 0 (newest sample at position 0) is 5.
        let slope: f64 = c
            .iter()
            .enumerate()
            .map(|(k, w)| {
                let t = k as f64 - 19.0;
                w * (t.powi(3) - 2.0 * t * t + 5.0 * t + 7.0)
            })
            .sum();
        assert_relative_eq!(slope, 5.0, epsilon = 1e-9);
        // Constants have zero slope: the weights sum to zero.
        assert!(c.iter().sum::<f64>().abs() < 1e-12);
    }

    #[test]
    fn bad_windows_are_refused() {
        assert!(savgol_derivative_coefficients(3, 3).is_err());
        assert!(savgol_derivative_coefficients(5, 0).is_err());
    }

    #[test]
    fn derivative_of_a_ramp_is_its_slope_and_appears_when_the_window_fills() {
        let mut sg = SavGolDerivative::<2>::paper().unwrap();
        let mut out = None;
        for k in 0..20 {
            let t = 0.005 * k as f64;
            out = sg.push(t, &SVector::from([2.0 * t, -t])).unwrap();
            if k < 19 {
                assert!(out.is_none());
            }
        }
        let v = out.unwrap();
        assert_relative_eq!(v[0], 2.0, epsilon = 1e-9);
        assert_relative_eq!(v[1], -1.0, epsilon = 1e-9);
    }

    #[test]
    fn bad_samples_leave_the_state_unchanged() {
        let mut sg = SavGolDerivative::<1>::new(4, 2).unwrap();
        sg.push(0.0, &SVector::from([0.0])).unwrap();
        assert!(matches!(
            sg.push(0.0, &SVector::from([1.0])),
            Err(EstimateError::NonIncreasingTime { .. })
        ));
        assert!(matches!(
            sg.push(1.0, &SVector::from([f64::NAN])),
            Err(EstimateError::NonFinite { .. })
        ));
        for k in 1..4 {
            let t = k as f64 * 0.1;
            let v = sg.push(t, &SVector::from([3.0 * t])).unwrap();
            if k == 3 {
                assert_relative_eq!(v.unwrap()[0], 3.0, epsilon = 1e-9);
            }
        }
    }

    #[test]
    fn default_map_sends_world_up_to_base_z_and_applies_offsets() {
        let map = MocapFrameMap::default();
        let base = [0.1, 1.0, -0.2];
        let w0 = map.world_from_base(base).unwrap();
        // Base origin = markers + R_q·(0, 0, 3.5 mm); R_q maps base z to world +y.
        let origin = w0.translation.vector;
        assert_relative_eq!(origin, Vector3::new(0.1, 1.0035, -0.2), epsilon = 1e-6);
        // A platform 0.12 m below the base markers in world y, level (identity orientation).
        let ident = [0.0, 0.0, 0.0, 1.0];
        let platform = [0.1 + 0.01, 1.0 - 0.12, -0.2 + 0.03];
        let b = map.body_in_base(&w0, platform, ident).unwrap();
        // p0 = R_qᵀ(p − t) − offset = (dx, −dz, dy) − (0, 0, 0.0035).
        assert_relative_eq!(
            b.translation.vector,
            Vector3::new(0.01, -0.03, -0.12 - 0.0035),
            epsilon = 1e-6
        );
        // R_0B = R_qᵀ·I·R_q = I, so the marker offset is along base z and roll is zero.
        let pose = map.planar_pose(&b).unwrap();
        assert_relative_eq!(
            pose,
            PlanarPose::new(0.03, -0.12 - 0.0035 - 0.007, 0.0),
            epsilon = 1e-6
        );
        let direct = map.ee_pose_from_world(base, platform, ident).unwrap();
        assert_relative_eq!(direct, pose, epsilon = 1e-12);
    }

    #[test]
    fn a_platform_rotation_about_world_x_becomes_minus_theta() {
        let map = MocapFrameMap::default();
        let angle = 0.3_f64;
        // Rotation about world x by `angle`; conjugating by R_q (also about x) leaves it about x.
        let q = [(angle / 2.0).sin(), 0.0, 0.0, (angle / 2.0).cos()];
        let pose = map
            .ee_pose_from_world([0.0; 3], [0.0, -0.1, 0.0], q)
            .unwrap();
        assert_relative_eq!(pose[2], -angle, epsilon = 1e-9);
    }

    #[test]
    fn non_finite_and_zero_quaternions_are_errors() {
        let map = MocapFrameMap::default();
        assert!(
            map.ee_pose_from_world([f64::NAN, 0.0, 0.0], [0.0; 3], [0.0, 0.0, 0.0, 1.0])
                .is_err()
        );
        assert!(matches!(
            map.ee_pose_from_world([0.0; 3], [0.0; 3], [0.0; 4]),
            Err(EstimateError::ZeroQuaternion { .. })
        ));
    }
}
