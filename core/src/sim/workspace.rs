//! The operational workspace: the region of end-effector positions reachable in steady state
//! with `φ ∈ [0, φ_max]²` (spec §7.2, paper Fig. 2a), as a polygon in the base frame (m).
//!
//! Two constructions:
//! * [`Workspace::from_actuation_sweeps`]: the original's boundary definition, computed
//!   exactly: the "min actuation" sweep (one rod at 0, the other swept 0 → φ_max) gives the
//!   lower boundary, the "max actuation" sweep (one rod at φ_max, the other swept) the upper
//!   one; every point is an exact static equilibrium (no rollout).
//! * [`Workspace::polynomial_fpu_with_end_effector`]: the degree-20 polynomial fits
//!   `y_min(x)`, `y_max(x)` hard-coded in the original (`operational_workspace.py`), which its
//!   projection view draws.
//!
//! The polygon is the lower boundary left → right followed by the upper boundary right → left.

use super::SimError;
use super::steady::{StaticOptions, solve_static};
use crate::model::{HsaModel, HsaParams, ModelNumerics, Vec2};

/// `y_min(x)` of the FPU robot with end effector, highest power first (numpy order), SI.
#[allow(clippy::excessive_precision)]
pub const POLY_MIN_FPU_EE: [f64; 21] = [
    -1.36614236e26,
    -4.88470300e19,
    2.52957122e24,
    9.18146518e17,
    -2.00943780e22,
    -7.22174256e15,
    8.95179001e19,
    3.09495559e13,
    -2.45411442e17,
    -7.88955771e10,
    4.27766480e14,
    1.22750784e08,
    -4.73711691e11,
    -1.15144618e05,
    3.24781318e08,
    6.16158387e01,
    -1.32593190e05,
    -1.63569392e-02,
    3.14039727e01,
    1.49198921e-06,
    1.35738040e-01,
];

/// `y_max(x)` of the FPU robot with end effector, highest power first (numpy order), SI.
#[allow(clippy::excessive_precision)]
pub const POLY_MAX_FPU_EE: [f64; 21] = [
    8.13084562e25,
    1.47340573e20,
    -1.51987316e24,
    -2.20598192e18,
    1.22004345e22,
    1.38600545e16,
    -5.49858793e19,
    -4.79414689e13,
    1.52715699e17,
    1.01026386e11,
    -2.70125161e14,
    -1.35572675e08,
    3.04115762e11,
    1.16197179e05,
    -2.12437448e08,
    -5.99462033e01,
    8.85779102e04,
    1.56039683e-02,
    -3.05512356e01,
    -1.27100335e-06,
    1.69111675e-01,
];

/// x range of the polynomial fits, m.
pub const POLY_X_RANGE_FPU_EE: [f64; 2] = [-0.05967431849785901, 0.05967434018023446];

/// Evaluates a polynomial with numpy's coefficient order (highest power first), Horner.
pub fn polyval(coefficients: &[f64], x: f64) -> f64 {
    coefficients.iter().fold(0.0, |acc, &c| acc * x + c)
}

/// A workspace polygon with point-in-polygon and nearest-point projection.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Workspace {
    polygon: Vec<[f64; 2]>,
}

impl Workspace {
    /// A workspace from a closed polygon (first point not repeated), base frame, m.
    ///
    /// # Errors
    ///
    /// [`SimError::BadConfig`] for fewer than 3 points, [`SimError::NonFinite`] for
    /// non-finite coordinates.
    pub fn from_polygon(polygon: Vec<[f64; 2]>) -> Result<Self, SimError> {
        if polygon.len() < 3 {
            return Err(SimError::BadConfig { field: "polygon" });
        }
        if polygon.iter().flatten().any(|v| !v.is_finite()) {
            return Err(SimError::NonFinite { field: "polygon" });
        }
        Ok(Self { polygon })
    }

    /// The workspace from the min/max actuation sweeps with `samples` values of the sweep
    /// parameter per boundary (the original: 101), exact static equilibria.
    ///
    /// # Errors
    ///
    /// [`SimError`] if a static solve fails.
    pub fn from_actuation_sweeps(params: &HsaParams, samples: usize) -> Result<Self, SimError> {
        let model = HsaModel::new(params.clone(), ModelNumerics::EXACT)?;
        let n = samples.max(3);
        let [m0, m1] = params.phi_max_rad;
        let u = |i: usize| -1.0 + 2.0 * i as f64 / (n - 1) as f64;
        let lower: Vec<Vec2> = (0..n)
            .map(|i| Vec2::new((m0 * u(i)).max(0.0), (-m1 * u(i)).max(0.0)))
            .collect();
        let upper: Vec<Vec2> = (0..n)
            .rev()
            .map(|i| Vec2::new((m0 * (1.0 + u(i))).min(m0), (m1 * (1.0 - u(i))).min(m1)))
            .collect();
        let mut polygon: Vec<[f64; 2]> = Vec::with_capacity(2 * n);
        // Continuation along each sweep: each solve starts from its neighbour's equilibrium.
        for sweep in [&lower, &upper] {
            let mut guess = None;
            for phi in sweep.iter() {
                let opts = StaticOptions {
                    initial: guess,
                    ..StaticOptions::default()
                };
                let sol = solve_static(&model, phi, &opts)?;
                guess = Some(sol.q);
                let p = [sol.pose.x_m, sol.pose.y_m];
                let dup = polygon.last().is_some_and(|last| {
                    (last[0] - p[0]).abs() < 1e-12 && (last[1] - p[1]).abs() < 1e-12
                });
                if !dup {
                    polygon.push(p);
                }
            }
        }
        if let (Some(first), Some(last)) = (polygon.first(), polygon.last())
            && (first[0] - last[0]).abs() < 1e-12
            && (first[1] - last[1]).abs() < 1e-12
        {
            polygon.pop();
        }
        Self::from_polygon(polygon)
    }

    /// The original display's polynomial workspace (FPU, end effector attached) sampled at
    /// `samples` x values (the original: 100).
    pub fn polynomial_fpu_with_end_effector(samples: usize) -> Self {
        let n = samples.max(2);
        let [x0, x1] = POLY_X_RANGE_FPU_EE;
        let xs: Vec<f64> = (0..n)
            .map(|i| x0 + (x1 - x0) * i as f64 / (n - 1) as f64)
            .collect();
        let mut polygon: Vec<[f64; 2]> = xs
            .iter()
            .map(|&x| [x, polyval(&POLY_MIN_FPU_EE, x)])
            .collect();
        polygon.extend(xs.iter().rev().map(|&x| [x, polyval(&POLY_MAX_FPU_EE, x)]));
        Self { polygon }
    }

    /// Polygon vertices (base frame, m).
    pub fn polygon(&self) -> &[[f64; 2]] {
        &self.polygon
    }

    /// Whether `p` is inside (even–odd rule; points on an edge may go either way).
    pub fn contains(&self, p: &Vec2) -> bool {
        let (x, y) = (p[0], p[1]);
        let n = self.polygon.len();
        let mut inside = false;
        let mut j = n - 1;
        for i in 0..n {
            let [xi, yi] = self.polygon[i];
            let [xj, yj] = self.polygon[j];
            if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
                inside = !inside;
            }
            j = i;
        }
        inside
    }

    /// The nearest point of the boundary to `p`.
    pub fn nearest_boundary_point(&self, p: &Vec2) -> Vec2 {
        let n = self.polygon.len();
        let mut best = Vec2::from(self.polygon[0]);
        let mut best_d2 = f64::INFINITY;
        for i in 0..n {
            let a = Vec2::from(self.polygon[i]);
            let b = Vec2::from(self.polygon[(i + 1) % n]);
            let ab = b - a;
            let len2 = ab.norm_squared();
            let t = if len2 > 0.0 {
                ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let c = a + ab * t;
            let d2 = (p - c).norm_squared();
            if d2 < best_d2 {
                best_d2 = d2;
                best = c;
            }
        }
        best
    }

    /// `p` if it is inside, else its projection onto the nearest boundary point.
    pub fn clamp(&self, p: &Vec2) -> Vec2 {
        if self.contains(p) {
            *p
        } else {
            self.nearest_boundary_point(p)
        }
    }

    /// Bounding box `([x_min, y_min], [x_max, y_max])`, m.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        self.polygon.iter().fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p[0]), lo[1].min(p[1])],
                    [hi[0].max(p[0]), hi[1].max(p[1])],
                )
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polynomial_boundaries_match_the_spec_values() {
        // Spec §7.2: at x = 0: y ∈ [0.13574, 0.16911]; ±0.03: [0.13983, 0.15807];
        // ±0.05: [0.13755, 0.14446] (5 digits).
        for (x, lo, hi) in [
            (0.0, 0.13574, 0.16911),
            (0.03, 0.13983, 0.15807),
            (-0.03, 0.13983, 0.15807),
            (0.05, 0.13755, 0.14446),
            (-0.05, 0.13755, 0.14446),
        ] {
            assert!(
                (polyval(&POLY_MIN_FPU_EE, x) - lo).abs() < 1e-5,
                "y_min({x})"
            );
            assert!(
                (polyval(&POLY_MAX_FPU_EE, x) - hi).abs() < 1e-5,
                "y_max({x})"
            );
        }
        let ws = Workspace::polynomial_fpu_with_end_effector(100);
        assert_eq!(ws.polygon().len(), 200);
        assert!(ws.contains(&Vec2::new(0.0, 0.15)));
        assert!(!ws.contains(&Vec2::new(0.0, 0.13)));
    }

    #[test]
    fn clamp_projects_outside_points_onto_the_boundary() {
        let ws =
            Workspace::from_polygon(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]).unwrap();
        assert_eq!(ws.clamp(&Vec2::new(0.5, 0.5)), Vec2::new(0.5, 0.5));
        assert_eq!(ws.clamp(&Vec2::new(2.0, 0.5)), Vec2::new(1.0, 0.5));
        assert_eq!(ws.clamp(&Vec2::new(-1.0, -1.0)), Vec2::new(0.0, 0.0));
        assert!(Workspace::from_polygon(vec![[0.0, 0.0], [1.0, 0.0]]).is_err());
    }

    #[test]
    fn sweep_workspace_agrees_with_the_polynomial_fit() {
        let ws = Workspace::from_actuation_sweeps(&HsaParams::default(), 41).unwrap();
        let ([x0, y0], [x1, y1]) = ws.bounds();
        // Reference extent: x ∈ [−0.0597, 0.0597] m, y ∈ [0.1349, 0.1695] m.
        assert!(
            (x0 + 0.0597).abs() < 5e-4 && (x1 - 0.0597).abs() < 5e-4,
            "{x0} {x1}"
        );
        assert!(
            (y0 - 0.1349).abs() < 5e-4 && (y1 - 0.1695).abs() < 5e-4,
            "{y0} {y1}"
        );
        // Inside the fit's band away from its ends, the sweep polygon agrees to < 1 mm.
        for x in [-0.04, -0.02, 0.0, 0.02, 0.04] {
            for (poly, inside_offset) in [(&POLY_MIN_FPU_EE, 1e-3), (&POLY_MAX_FPU_EE, -1e-3)] {
                let y = polyval(poly, x);
                assert!(
                    ws.contains(&Vec2::new(x, y + inside_offset)),
                    "inside near ({x}, {y})"
                );
                assert!(
                    !ws.contains(&Vec2::new(x, y - inside_offset)),
                    "outside near ({x}, {y})"
                );
            }
        }
    }
}
