//! Cancellation-free evaluation of the constant-curvature shape functions.
//!
//! The backbone of a constant-strain segment is `p(s) = s·[σ_sh S(z) − σ_a Cm(z), σ_sh Cm(z) +
//! σ_a S(z)]` with `z = κ s`, `S(z) = sin z / z` and `Cm(z) = (1 − cos z) / z`. Written with
//! `1/κ` (as the original's closed forms are) these lose all accuracy as κ → 0; here they are
//! evaluated by their Taylor series for `|z| < 1` (all practical poses: `|κ| l < 1` means
//! `|κ| < 17 rad/m`) and by the closed forms beyond, where the cancellation is mild. First and
//! second derivatives in `z` come with them because the Jacobian, its derivative and the
//! Christoffel symbols need them.

/// Number of Taylor terms; at `|z| = 1` the first omitted term is below 1e-17 (relative to
/// values of order 1/3 … 1).
const TERMS: usize = 9;

/// Taylor coefficients in `w = z²` of S, S'/z, S'', Cm/z, Cm', Cm''/z.
struct Coefficients {
    s: [f64; TERMS],
    ds_over_z: [f64; TERMS],
    d2s: [f64; TERMS],
    cm_over_z: [f64; TERMS],
    dcm: [f64; TERMS],
    d2cm_over_z: [f64; TERMS],
}

const fn factorial(n: usize) -> f64 {
    let mut f = 1.0;
    let mut i = 2;
    while i <= n {
        f *= i as f64;
        i += 1;
    }
    f
}

const fn coefficients() -> Coefficients {
    let mut c = Coefficients {
        s: [0.0; TERMS],
        ds_over_z: [0.0; TERMS],
        d2s: [0.0; TERMS],
        cm_over_z: [0.0; TERMS],
        dcm: [0.0; TERMS],
        d2cm_over_z: [0.0; TERMS],
    };
    let mut k = 0;
    while k < TERMS {
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        // S = Σ (−1)^k z^{2k}/(2k+1)!  ⇒  S' = Σ_{k≥1} (−1)^k 2k z^{2k−1}/(2k+1)!,
        // S'' = Σ_{k≥1} (−1)^k 2k(2k−1) z^{2k−2}/(2k+1)!  (index shifted to start at w⁰).
        c.s[k] = sign / factorial(2 * k + 1);
        let k1 = k + 1;
        let sign1 = -sign;
        c.ds_over_z[k] = sign1 * (2 * k1) as f64 / factorial(2 * k1 + 1);
        c.d2s[k] = sign1 * ((2 * k1) * (2 * k1 - 1)) as f64 / factorial(2 * k1 + 1);
        // Cm = Σ (−1)^k z^{2k+1}/(2k+2)!  ⇒  Cm' = Σ (−1)^k (2k+1) z^{2k}/(2k+2)!,
        // Cm'' = Σ_{k≥1} (−1)^k (2k+1)(2k) z^{2k−1}/(2k+2)!.
        c.cm_over_z[k] = sign / factorial(2 * k + 2);
        c.dcm[k] = sign * (2 * k + 1) as f64 / factorial(2 * k + 2);
        c.d2cm_over_z[k] = sign1 * ((2 * k1 + 1) * (2 * k1)) as f64 / factorial(2 * k1 + 2);
        k += 1;
    }
    c
}

static COEFFS: Coefficients = coefficients();

/// `S`, `Cm`, their first two derivatives, and `sin z`, `cos z`, at one `z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Shape {
    pub s: f64,
    pub ds: f64,
    pub d2s: f64,
    pub cm: f64,
    pub dcm: f64,
    pub d2cm: f64,
    pub sin: f64,
    pub cos: f64,
}

/// `Σ_{k<N} c_k w^k` as a dot product with precomputed powers (independent multiplies
/// pipeline better than a Horner chain; the terms decrease fast, so accuracy is the same).
#[inline(always)]
fn series<const N: usize>(c: &[f64; TERMS], powers: &[f64; N]) -> f64 {
    let mut acc = 0.0;
    for k in (0..N).rev() {
        acc += c[k] * powers[k];
    }
    acc
}

/// Terms enough for `|z| < 0.3`: the first omitted term is below 1e-16 of each function.
const TERMS_SMALL: usize = 6;

#[inline(always)]
fn taylor<const N: usize>(z: f64) -> Shape {
    let w = z * z;
    let mut powers = [1.0; N];
    for k in 1..N {
        powers[k] = powers[k - 1] * w;
    }
    let c = &COEFFS;
    let s = series(&c.s, &powers);
    let cm = z * series(&c.cm_over_z, &powers);
    Shape {
        s,
        ds: z * series(&c.ds_over_z, &powers),
        d2s: series(&c.d2s, &powers),
        cm,
        dcm: series(&c.dcm, &powers),
        d2cm: z * series(&c.d2cm_over_z, &powers),
        sin: z * s,
        cos: 1.0 - z * cm,
    }
}

impl Shape {
    /// Evaluates the shape functions at `z`.
    #[inline]
    pub fn at(z: f64) -> Self {
        let a = z.abs();
        if a < 0.3 {
            taylor::<TERMS_SMALL>(z)
        } else if a < 1.0 {
            taylor::<TERMS>(z)
        } else {
            let (sin, cos) = z.sin_cos();
            let omc = 1.0 - cos;
            let z2 = z * z;
            let z3 = z2 * z;
            Self {
                s: sin / z,
                ds: (z * cos - sin) / z2,
                d2s: ((2.0 - z2) * sin - 2.0 * z * cos) / z3,
                cm: omc / z,
                dcm: (z * sin - omc) / z2,
                d2cm: (z2 * cos - 2.0 * z * sin + 2.0 * omc) / z3,
                sin,
                cos,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_and_long_series_agree_at_their_switch() {
        for z in [0.2999999, -0.2999999] {
            let (a, b) = (taylor::<TERMS_SMALL>(z), taylor::<TERMS>(z));
            for (x, y) in [
                (a.s, b.s),
                (a.ds, b.ds),
                (a.d2s, b.d2s),
                (a.cm, b.cm),
                (a.dcm, b.dcm),
                (a.d2cm, b.d2cm),
            ] {
                assert!(
                    (x - y).abs() <= 4e-16 * y.abs().max(1e-3),
                    "{x} vs {y} at {z}"
                );
            }
        }
    }

    #[test]
    fn series_and_closed_forms_agree_at_the_switch() {
        // Just below and above |z| = 1 both branches are accurate; they must agree closely.
        for z in [0.999_999_999, -0.999_999_999] {
            // Truncation at |z| → 1 is the worst case of the series branch.
            let a = Shape::at(z);
            let b = Shape::at(z * (1.0 + 2e-9));
            for (x, y) in [
                (a.s, b.s),
                (a.ds, b.ds),
                (a.d2s, b.d2s),
                (a.cm, b.cm),
                (a.dcm, b.dcm),
                (a.d2cm, b.d2cm),
                (a.sin, b.sin),
                (a.cos, b.cos),
            ] {
                assert!((x - y).abs() < 1e-8, "{x} vs {y} at {z}");
            }
        }
    }

    #[test]
    fn derivatives_match_central_differences() {
        for z in [0.0, 1e-7, 0.3, -0.7, 0.95, 1.3, -2.5, 4.0] {
            let h = 1e-5;
            let (p, m, c) = (Shape::at(z + h), Shape::at(z - h), Shape::at(z));
            let tol = 1e-9;
            assert!(((p.s - m.s) / (2.0 * h) - c.ds).abs() < tol, "S' at {z}");
            assert!(
                ((p.ds - m.ds) / (2.0 * h) - c.d2s).abs() < tol,
                "S'' at {z}"
            );
            assert!(
                ((p.cm - m.cm) / (2.0 * h) - c.dcm).abs() < tol,
                "Cm' at {z}"
            );
            assert!(
                ((p.dcm - m.dcm) / (2.0 * h) - c.d2cm).abs() < tol,
                "Cm'' at {z}"
            );
            assert!((c.sin - z.sin()).abs() < 1e-16 + 1e-15 * z.abs());
            assert!((c.cos - z.cos()).abs() < 2e-16);
        }
    }

    #[test]
    fn limits_at_zero() {
        let c = Shape::at(0.0);
        assert_eq!((c.s, c.ds, c.cm), (1.0, 0.0, 0.0));
        assert!((c.d2s + 1.0 / 3.0).abs() < 1e-16);
        assert!((c.dcm - 0.5).abs() < 1e-16);
        assert_eq!(c.d2cm, 0.0);
    }
}
