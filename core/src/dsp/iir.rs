//! IIR filter design (Butterworth, notch) and causal second-order-section cascades.
//!
//! The designs reproduce `scipy.signal.butter(N, Wn, btype, fs=fs, output='sos')` and
//! `scipy.signal.iirnotch(f0, Q, fs)`: the same analog prototype, the same pre-warped bilinear
//! transform and the same pole/zero pairing (`zpk2sos`, `pairing='nearest'`), so the sections come
//! out in scipy's order with the gain in the first section. The golden tests check coefficients
//! and filtered outputs against scipy to 1e-10 relative.
//!
//! **Invariants:** a section is `[b0, b1, b2, 1, a1, a2]` (scipy's layout, `a0 = 1`);
//! [`SosFilter::process`] is the transposed direct form II of `scipy.signal.sosfilt`, keeps its
//! state between calls and never allocates, so any chunking of the input gives bit-identical
//! output.

use nalgebra::Complex;

use super::DspError;

/// One second-order section `[b0, b1, b2, a0, a1, a2]` with `a0 = 1` (scipy's SOS row layout).
pub type Section = [f64; 6];

type C64 = Complex<f64>;

/// Which band a Butterworth filter passes.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum BandKind {
    /// Passes below `cutoff_hz`.
    Lowpass {
        /// −3 dB frequency, Hz.
        cutoff_hz: f64,
    },
    /// Passes above `cutoff_hz`.
    Highpass {
        /// −3 dB frequency, Hz.
        cutoff_hz: f64,
    },
    /// Passes between `lo_hz` and `hi_hz`.
    Bandpass {
        /// Lower −3 dB frequency, Hz.
        lo_hz: f64,
        /// Upper −3 dB frequency, Hz.
        hi_hz: f64,
    },
}

/// Designs a digital Butterworth filter of prototype order `order` as second-order sections,
/// exactly like `scipy.signal.butter(order, Wn, btype, fs=fs_hz, output='sos')`.
///
/// A band-pass of order N has 2N poles (scipy's and OpenViBE's convention).
///
/// # Errors
/// [`DspError::InvalidFilter`] when the order is 0 or above 32, the sampling rate is not positive
/// and finite, or an edge is not strictly inside `(0, fs/2)` (band edges must be increasing).
pub fn butter(order: usize, band: BandKind, fs_hz: f64) -> Result<Vec<Section>, DspError> {
    if order == 0 || order > 32 {
        return Err(DspError::InvalidFilter(format!(
            "Butterworth order must be 1..=32, got {order}"
        )));
    }
    if !(fs_hz.is_finite() && fs_hz > 0.0) {
        return Err(DspError::InvalidFilter(format!(
            "sampling rate must be positive and finite, got {fs_hz} Hz"
        )));
    }
    let nyq = fs_hz / 2.0;
    let check = |f: f64, what: &str| -> Result<f64, DspError> {
        if f.is_finite() && f > 0.0 && f < nyq {
            Ok(f / nyq)
        } else {
            Err(DspError::InvalidFilter(format!(
                "{what} {f} Hz must lie strictly between 0 and fs/2 = {nyq} Hz"
            )))
        }
    };
    // Analog prototype: N poles on the unit circle in the left half plane, no zeros, gain 1.
    let n = order as f64;
    let mut p: Vec<C64> = (0..order)
        .map(|i| {
            let m = -n + 1.0 + 2.0 * i as f64;
            -cexp_i(std::f64::consts::PI * m / (2.0 * n))
        })
        .collect();
    let mut z: Vec<C64> = Vec::new();
    let mut k = 1.0;
    // Pre-warp for the bilinear transform with fs = 2 (scipy works in normalised frequency).
    let fs = 2.0;
    let warp = |wn: f64| 2.0 * fs * (std::f64::consts::PI * wn / fs).tan();
    match band {
        BandKind::Lowpass { cutoff_hz } => {
            let wo = warp(check(cutoff_hz, "cutoff")?);
            lp2lp(&mut z, &mut p, &mut k, wo);
        }
        BandKind::Highpass { cutoff_hz } => {
            let wo = warp(check(cutoff_hz, "cutoff")?);
            lp2hp(&mut z, &mut p, &mut k, wo);
        }
        BandKind::Bandpass { lo_hz, hi_hz } => {
            let lo = check(lo_hz, "lower band edge")?;
            let hi = check(hi_hz, "upper band edge")?;
            if lo >= hi {
                return Err(DspError::InvalidFilter(format!(
                    "band edges must increase, got {lo_hz}–{hi_hz} Hz"
                )));
            }
            let (w0, w1) = (warp(lo), warp(hi));
            lp2bp(&mut z, &mut p, &mut k, (w0 * w1).sqrt(), w1 - w0);
        }
    }
    bilinear(&mut z, &mut p, &mut k, fs);
    Ok(zpk2sos(z, p, k))
}

/// Designs a second-order IIR notch at `f0_hz` with quality factor `q`, exactly like
/// `scipy.signal.iirnotch(f0_hz, q, fs_hz)`, as one section.
///
/// # Errors
/// [`DspError::InvalidFilter`] when `f0_hz` is not strictly inside `(0, fs/2)` or `q` is not
/// positive and finite.
pub fn iirnotch(f0_hz: f64, q: f64, fs_hz: f64) -> Result<Section, DspError> {
    if !(fs_hz.is_finite() && fs_hz > 0.0) {
        return Err(DspError::InvalidFilter(format!(
            "sampling rate must be positive and finite, got {fs_hz} Hz"
        )));
    }
    if !(f0_hz.is_finite() && f0_hz > 0.0 && f0_hz < fs_hz / 2.0) {
        return Err(DspError::InvalidFilter(format!(
            "notch frequency {f0_hz} Hz must lie strictly between 0 and fs/2 = {} Hz",
            fs_hz / 2.0
        )));
    }
    if !(q.is_finite() && q > 0.0) {
        return Err(DspError::InvalidFilter(format!(
            "notch quality factor must be positive, got {q}"
        )));
    }
    let w0 = 2.0 * f0_hz / fs_hz;
    let bw = w0 / q * std::f64::consts::PI;
    let w0 = w0 * std::f64::consts::PI;
    let beta = (bw / 2.0).tan();
    let gain = 1.0 / (1.0 + beta);
    Ok([
        gain,
        gain * (-2.0 * w0.cos()),
        gain,
        1.0,
        -2.0 * gain * w0.cos(),
        2.0 * gain - 1.0,
    ])
}

/// Group delay of a section cascade at `f_hz`, in samples.
///
/// Used to align filter-bank bands whose delays differ (a narrow low band lags a wide high one).
pub fn group_delay_samples(sections: &[Section], f_hz: f64, fs_hz: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * f_hz / fs_hz;
    sections
        .iter()
        .map(|s| poly_group_delay(&s[0..3], w) - poly_group_delay(&s[3..6], w))
        .sum()
}

/// Group delay of the polynomial `c0 + c1 z⁻¹ + c2 z⁻²` at angular frequency `w` (samples).
fn poly_group_delay(c: &[f64], w: f64) -> f64 {
    let mut num = C64::new(0.0, 0.0);
    let mut den = C64::new(0.0, 0.0);
    for (k, &ck) in c.iter().enumerate() {
        let e = cexp_i(-w * k as f64) * ck;
        num += e * k as f64;
        den += e;
    }
    if den.norm() == 0.0 {
        return 0.0;
    }
    (num / den).re
}

/// A causal cascade of second-order sections for one channel, with its own state.
#[derive(Debug, Clone, PartialEq)]
pub struct SosFilter {
    sections: Vec<Section>,
    state: Vec<[f64; 2]>,
}

impl SosFilter {
    /// A filter with zero initial state.
    pub fn new(sections: Vec<Section>) -> Self {
        let state = vec![[0.0; 2]; sections.len()];
        Self { sections, state }
    }

    /// The sections, scipy layout.
    pub fn sections(&self) -> &[Section] {
        &self.sections
    }

    /// Filters one sample (allocation-free; same arithmetic as `scipy.signal.sosfilt`).
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        let mut cur = x;
        for (s, zi) in self.sections.iter().zip(self.state.iter_mut()) {
            let new = s[0] * cur + zi[0];
            zi[0] = s[1] * cur - s[4] * new + zi[1];
            zi[1] = s[2] * cur - s[5] * new;
            cur = new;
        }
        cur
    }

    /// Filters a block in place, continuing from the current state.
    pub fn process_in_place(&mut self, xs: &mut [f64]) {
        for x in xs {
            *x = self.process(*x);
        }
    }

    /// Clears the state (as if no sample had been seen).
    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|zi| *zi = [0.0; 2]);
    }
}

/// `exp(i·theta)`.
fn cexp_i(theta: f64) -> C64 {
    C64::new(theta.cos(), theta.sin())
}

/// Principal complex square root, computed the way C libraries do (no polar round trip).
fn csqrt(z: C64) -> C64 {
    if z.re == 0.0 && z.im == 0.0 {
        return C64::new(0.0, z.im);
    }
    let t = ((z.re.abs() + z.norm()) / 2.0).sqrt();
    if z.re >= 0.0 {
        C64::new(t, z.im / (2.0 * t))
    } else {
        C64::new(z.im.abs() / (2.0 * t), t.copysign(z.im))
    }
}

fn lp2lp(z: &mut [C64], p: &mut [C64], k: &mut f64, wo: f64) {
    let degree = (p.len() - z.len()) as i32;
    z.iter_mut().for_each(|v| *v *= wo);
    p.iter_mut().for_each(|v| *v *= wo);
    *k *= wo.powi(degree);
}

fn lp2hp(z: &mut Vec<C64>, p: &mut [C64], k: &mut f64, wo: f64) {
    let degree = p.len() - z.len();
    let prod_z = z.iter().fold(C64::new(1.0, 0.0), |acc, v| acc * -v);
    let prod_p = p.iter().fold(C64::new(1.0, 0.0), |acc, v| acc * -v);
    z.iter_mut().for_each(|v| *v = C64::new(wo, 0.0) / *v);
    p.iter_mut().for_each(|v| *v = C64::new(wo, 0.0) / *v);
    z.extend(std::iter::repeat_n(C64::new(0.0, 0.0), degree));
    *k *= (prod_z / prod_p).re;
}

fn lp2bp(z: &mut Vec<C64>, p: &mut Vec<C64>, k: &mut f64, wo: f64, bw: f64) {
    let degree = p.len() - z.len();
    let split = |v: &[C64]| -> Vec<C64> {
        let lp: Vec<C64> = v.iter().map(|x| x * (bw / 2.0)).collect();
        let plus = lp.iter().map(|x| x + csqrt(x * x - wo * wo));
        let minus = lp.iter().map(|x| x - csqrt(x * x - wo * wo));
        plus.chain(minus).collect()
    };
    *z = split(z);
    *p = split(p);
    z.extend(std::iter::repeat_n(C64::new(0.0, 0.0), degree));
    *k *= bw.powi(degree as i32);
}

fn bilinear(z: &mut Vec<C64>, p: &mut [C64], k: &mut f64, fs: f64) {
    let degree = p.len() - z.len();
    let fs2 = C64::new(2.0 * fs, 0.0);
    let prod_z = z.iter().fold(C64::new(1.0, 0.0), |acc, v| acc * (fs2 - v));
    let prod_p = p.iter().fold(C64::new(1.0, 0.0), |acc, v| acc * (fs2 - v));
    z.iter_mut().for_each(|v| *v = (fs2 + *v) / (fs2 - *v));
    p.iter_mut().for_each(|v| *v = (fs2 + *v) / (fs2 - *v));
    z.extend(std::iter::repeat_n(C64::new(-1.0, 0.0), degree));
    *k *= (prod_z / prod_p).re;
}

/// scipy's `_cplxreal`: the complex values (one per conjugate pair, positive imaginary part)
/// followed by the real values, each sorted as scipy sorts them.
fn cplxreal(mut v: Vec<C64>) -> Vec<C64> {
    let tol = 100.0 * f64::EPSILON;
    // lexsort((abs(imag), real)): by real part, then by |imag|; stable.
    v.sort_by(|a, b| {
        a.re.total_cmp(&b.re)
            .then(a.im.abs().total_cmp(&b.im.abs()))
    });
    let (real, cplx): (Vec<C64>, Vec<C64>) =
        v.into_iter().partition(|x| x.im.abs() <= tol * x.norm());
    let mut zp: Vec<C64> = cplx.iter().copied().filter(|x| x.im > 0.0).collect();
    let mut zn: Vec<C64> = cplx.iter().copied().filter(|x| x.im < 0.0).collect();
    // Within runs of equal real part, order by |imag| (scipy sorts each run separately).
    let sort_runs = |w: &mut Vec<C64>, reference: &[C64]| {
        let mut start = 0;
        while start < reference.len() {
            let mut stop = start + 1;
            while stop < reference.len()
                && reference[stop].re - reference[stop - 1].re <= tol * reference[stop - 1].norm()
            {
                stop += 1;
            }
            if let Some(run) = w.get_mut(start..stop) {
                run.sort_by(|a, b| a.im.abs().total_cmp(&b.im.abs()));
            }
            start = stop;
        }
    };
    let reference = zp.clone();
    sort_runs(&mut zp, &reference);
    sort_runs(&mut zn, &reference);
    let mut out: Vec<C64> = zp
        .iter()
        .zip(zn.iter())
        .map(|(a, b)| (a + b.conj()) / 2.0)
        .collect();
    out.extend(real.into_iter().map(|x| C64::new(x.re, 0.0)));
    out
}

fn is_real(x: &C64) -> bool {
    x.im == 0.0
}

/// Index of the value in `from` nearest to `to` restricted to real / complex / any values
/// (scipy's `_nearest_real_complex_idx`, stable for ties).
fn nearest_idx(from: &[C64], to: C64, which: Which) -> Option<usize> {
    let mut order: Vec<usize> = (0..from.len()).collect();
    order.sort_by(|&a, &b| (from[a] - to).norm().total_cmp(&(from[b] - to).norm()));
    order.into_iter().find(|&i| match which {
        Which::Any => true,
        Which::Real => is_real(&from[i]),
        Which::Complex => !is_real(&from[i]),
    })
}

#[derive(Clone, Copy)]
enum Which {
    Any,
    Real,
    Complex,
}

/// Index of the value closest to the unit circle (first on ties, like `np.argmin`).
fn idx_worst(p: &[C64]) -> usize {
    let mut best = 0;
    let mut best_d = f64::INFINITY;
    for (i, v) in p.iter().enumerate() {
        let d = (1.0 - v.norm()).abs();
        if d < best_d {
            best_d = d;
            best = i;
        }
    }
    best
}

/// Monic polynomial with the given roots, real part (numpy's `poly` on conjugate-closed roots).
fn poly(roots: &[C64]) -> Vec<f64> {
    let mut a = vec![C64::new(1.0, 0.0)];
    for r in roots {
        let mut next = vec![C64::new(0.0, 0.0); a.len() + 1];
        for (i, c) in a.iter().enumerate() {
            next[i] += c;
            next[i + 1] -= c * r;
        }
        a = next;
    }
    a.into_iter().map(|c| c.re).collect()
}

fn single_section(z: &[C64], p: &[C64]) -> Section {
    let b = poly(z);
    let a = poly(p);
    let mut s = [0.0; 6];
    s[3 - b.len()..3].copy_from_slice(&b);
    s[6 - a.len()..6].copy_from_slice(&a);
    s
}

/// scipy's `zpk2sos(z, p, k)` for digital filters with `pairing='nearest'`.
fn zpk2sos(z: Vec<C64>, p: Vec<C64>, k: f64) -> Vec<Section> {
    let mut z = z;
    let mut p = p;
    if z.is_empty() && p.is_empty() {
        return vec![[k, 0.0, 0.0, 1.0, 0.0, 0.0]];
    }
    let zero = C64::new(0.0, 0.0);
    while p.len() < z.len() {
        p.push(zero);
    }
    while z.len() < p.len() {
        z.push(zero);
    }
    let n_sections = p.len().div_ceil(2);
    if p.len() % 2 == 1 {
        p.push(zero);
        z.push(zero);
    }
    let mut z = cplxreal(z);
    let mut p = cplxreal(p);
    let mut sos = vec![[0.0; 6]; n_sections];
    for si in (0..n_sections).rev() {
        let p1 = p.remove(idx_worst(&p));
        let n_real_p = p.iter().filter(|v| is_real(v)).count();
        let n_real_z = z.iter().filter(|v| is_real(v)).count();
        if is_real(&p1) && n_real_p == 0 {
            // Last remaining real pole: a first-order section padded with an origin pole/zero.
            let zi = nearest_idx(&z, p1, Which::Real).unwrap_or(0);
            let z1 = take(&mut z, zi);
            sos[si] = single_section(&[z1, zero], &[p1, zero]);
        } else if p.len() + 1 == z.len() && !is_real(&p1) && n_real_p == 1 && n_real_z == 1 {
            // One real pole and one real zero left: pair this complex pole with a complex zero.
            let zi = nearest_idx(&z, p1, Which::Complex).unwrap_or(0);
            let z1 = take(&mut z, zi);
            sos[si] = single_section(&[z1, z1.conj()], &[p1, p1.conj()]);
        } else {
            let p2 = if is_real(&p1) {
                let reals: Vec<usize> = (0..p.len()).filter(|&i| is_real(&p[i])).collect();
                let sub: Vec<C64> = reals.iter().map(|&i| p[i]).collect();
                let pick = reals.get(idx_worst(&sub)).copied().unwrap_or(0);
                p.remove(pick)
            } else {
                p1.conj()
            };
            if z.is_empty() {
                sos[si] = single_section(&[], &[p1, p2]);
            } else {
                let zi = nearest_idx(&z, p1, Which::Any).unwrap_or(0);
                let z1 = take(&mut z, zi);
                if !is_real(&z1) {
                    sos[si] = single_section(&[z1, z1.conj()], &[p1, p2]);
                } else if let Some(zi2) = nearest_idx(&z, p1, Which::Real) {
                    let z2 = take(&mut z, zi2);
                    sos[si] = single_section(&[z1, z2], &[p1, p2]);
                } else {
                    sos[si] = single_section(&[z1], &[p1, p2]);
                }
            }
        }
    }
    for c in &mut sos[0][..3] {
        *c *= k;
    }
    sos
}

fn take(v: &mut Vec<C64>, i: usize) -> C64 {
    v.remove(i.min(v.len().saturating_sub(1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gain_at(sections: &[Section], f_hz: f64, fs_hz: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f_hz / fs_hz;
        let zinv = cexp_i(-w);
        sections
            .iter()
            .map(|s| {
                let num = C64::new(s[0], 0.0) + zinv * s[1] + zinv * zinv * s[2];
                let den = C64::new(s[3], 0.0) + zinv * s[4] + zinv * zinv * s[5];
                (num / den).norm()
            })
            .product()
    }

    #[test]
    fn bandpass_has_minus_3_db_at_edges_and_unit_gain_inside() {
        let sos = butter(
            4,
            BandKind::Bandpass {
                lo_hz: 8.0,
                hi_hz: 15.0,
            },
            125.0,
        )
        .unwrap();
        assert_eq!(sos.len(), 4);
        let half = std::f64::consts::FRAC_1_SQRT_2;
        assert!((gain_at(&sos, 8.0, 125.0) - half).abs() < 1e-9);
        assert!((gain_at(&sos, 15.0, 125.0) - half).abs() < 1e-9);
        assert!((gain_at(&sos, (8.0f64 * 15.0).sqrt(), 125.0) - 1.0).abs() < 1e-9);
        assert!(gain_at(&sos, 50.0, 125.0) < 1e-4);
    }

    #[test]
    fn sections_are_stable() {
        for band in [
            BandKind::Bandpass {
                lo_hz: 7.0,
                hi_hz: 42.0,
            },
            BandKind::Lowpass { cutoff_hz: 4.0 },
            BandKind::Highpass { cutoff_hz: 1.0 },
        ] {
            for order in 1..=8 {
                for s in butter(order, band, 125.0).unwrap() {
                    // Poles of z² + a1 z + a2 inside the unit circle (Jury conditions).
                    assert!(s[5].abs() < 1.0, "{band:?} N={order}: {s:?}");
                    assert!(s[4].abs() < 1.0 + s[5], "{band:?} N={order}: {s:?}");
                }
            }
        }
    }

    #[test]
    fn notch_removes_its_frequency() {
        let s = iirnotch(50.0, 30.0, 125.0).unwrap();
        assert!(gain_at(&[s], 50.0, 125.0) < 1e-12);
        assert!((gain_at(&[s], 10.0, 125.0) - 1.0).abs() < 1e-2);
    }

    #[test]
    fn rejects_bad_designs() {
        assert!(butter(0, BandKind::Lowpass { cutoff_hz: 10.0 }, 125.0).is_err());
        assert!(butter(4, BandKind::Lowpass { cutoff_hz: 70.0 }, 125.0).is_err());
        assert!(
            butter(
                4,
                BandKind::Bandpass {
                    lo_hz: 15.0,
                    hi_hz: 8.0
                },
                125.0
            )
            .is_err()
        );
        assert!(
            butter(
                4,
                BandKind::Bandpass {
                    lo_hz: f64::NAN,
                    hi_hz: 8.0
                },
                125.0
            )
            .is_err()
        );
        assert!(iirnotch(62.5, 30.0, 125.0).is_err());
        assert!(iirnotch(50.0, 0.0, 125.0).is_err());
    }

    #[test]
    fn group_delay_of_a_pure_delay_section() {
        // b = z^-1 (one-sample delay): group delay 1 at every frequency.
        let s = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0];
        assert!((group_delay_samples(&[s], 10.0, 125.0) - 1.0).abs() < 1e-12);
    }
}
