//! Rational resampling (e.g. 160 → 125 Hz) with an anti-aliasing polyphase FIR.
//!
//! The filter is scipy's: `firwin(2·10·max(up, down) + 1, 1/max(up, down), window=('kaiser', 5))`
//! scaled by `up`, zero-padded in front exactly as `scipy.signal.resample_poly` does.
//! [`resample_poly`] reproduces scipy's batch output (zero-phase: the filter delay is removed);
//! [`StreamingResampler`] computes the same sums causally, so its output `y[m]` equals the batch
//! output `[m − delay]` where `delay` = [`StreamingResampler::delay_out_samples`].
//!
//! **Invariants:** the streaming resampler allocates only in `new`; any chunking of the input
//! gives bit-identical output.

use super::DspError;

/// Reduced up/down factors for resampling `fs_in_hz` to `fs_out_hz` (both integer-valued).
///
/// # Errors
/// [`DspError::InvalidResampling`] for non-integer, non-positive or too large rates.
pub fn rational_factors(fs_in_hz: f64, fs_out_hz: f64) -> Result<(usize, usize), DspError> {
    let as_int = |f: f64| -> Result<u64, DspError> {
        if (1.0..=1e6).contains(&f) && (f - f.round()).abs() < 1e-9 {
            Ok(f.round() as u64)
        } else {
            Err(DspError::InvalidResampling(format!(
                "sampling rates must be whole numbers of Hz between 1 and 1e6, got {f}"
            )))
        }
    };
    let (a, b) = (as_int(fs_in_hz)?, as_int(fs_out_hz)?);
    let g = gcd(a, b);
    let (up, down) = ((b / g) as usize, (a / g) as usize);
    if up.max(down) > 1000 {
        return Err(DspError::InvalidResampling(format!(
            "{fs_in_hz} → {fs_out_hz} Hz needs factors {up}/{down}; at most 1000 is supported"
        )));
    }
    Ok((up, down))
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// Modified Bessel function of the first kind, order 0 (power series; converges for all x).
fn bessel_i0(x: f64) -> f64 {
    let q = x * x / 4.0;
    let mut term = 1.0;
    let mut sum = 1.0;
    let mut k = 1.0;
    while term > sum * 1e-17 {
        term *= q / (k * k);
        sum += term;
        k += 1.0;
    }
    sum
}

fn sinc(x: f64) -> f64 {
    if x == 0.0 {
        1.0
    } else {
        let px = std::f64::consts::PI * x;
        px.sin() / px
    }
}

/// The anti-aliasing filter of `resample_poly` (already multiplied by `up`) and its half length.
fn design(up: usize, down: usize) -> (Vec<f64>, usize) {
    let max_rate = up.max(down);
    let half_len = 10 * max_rate;
    let numtaps = 2 * half_len + 1;
    let cutoff = 1.0 / max_rate as f64;
    let alpha = 0.5 * (numtaps - 1) as f64;
    let beta = 5.0;
    let i0_beta = bessel_i0(beta);
    let mut h: Vec<f64> = (0..numtaps)
        .map(|i| {
            let m = i as f64 - alpha;
            let ideal = cutoff * sinc(cutoff * m);
            let r = m / alpha;
            let win = bessel_i0(beta * (1.0 - r * r).max(0.0).sqrt()) / i0_beta;
            ideal * win
        })
        .collect();
    let s: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v = *v / s * up as f64);
    (h, half_len)
}

/// Resamples one channel by `up/down` exactly like `scipy.signal.resample_poly(x, up, down)`
/// (default Kaiser window, zero padding), returning `ceil(len·up/down)` samples.
pub fn resample_poly(x: &[f64], up: usize, down: usize) -> Vec<f64> {
    let g = gcd(up as u64, down as u64).max(1) as usize;
    let (up, down) = (up / g, down / g);
    if up == down {
        return x.to_vec();
    }
    let (h, half_len) = design(up, down);
    let n_pre_pad = down - half_len % down;
    let n_pre_remove = (half_len + n_pre_pad) / down;
    let n_out = (x.len() * up).div_ceil(down);
    let hp: Vec<f64> = std::iter::repeat_n(0.0, n_pre_pad).chain(h).collect();
    (0..n_out)
        .map(|j| upfirdn_at(&hp, x, up, down, j + n_pre_remove))
        .collect()
}

/// One output of `upfirdn(h, x, up, down)`: `Σ_k h[k] · x_up[m·down − k]`.
fn upfirdn_at(h: &[f64], x: &[f64], up: usize, down: usize, m: usize) -> f64 {
    let t = m * down;
    // Only taps k ≡ t (mod up) meet a non-zero of the upsampled input.
    let mut k = t % up;
    let mut acc = 0.0;
    while k < h.len() && k <= t {
        let n = (t - k) / up;
        if let Some(&xn) = x.get(n) {
            acc += h[k] * xn;
        }
        k += up;
    }
    acc
}

/// Causal polyphase resampler for `n_channels` interleaved channels.
#[derive(Debug, Clone)]
pub struct StreamingResampler {
    up: usize,
    down: usize,
    /// Polyphase filter, phase-major: `phases[r]` holds taps `r, r + up, r + 2·up, …`.
    phases: Vec<Vec<f64>>,
    n_channels: usize,
    /// Ring of the last `hist_len` input frames, frame-major.
    history: Vec<f64>,
    hist_len: usize,
    /// Number of input frames seen.
    n_in: u64,
    /// One output frame, reused.
    scratch: Vec<f64>,
    /// Index of the next output frame.
    m_next: u64,
    delay_out: usize,
}

impl StreamingResampler {
    /// Resampler from `fs_in_hz` to `fs_out_hz` (integer rates) for `n_channels` channels.
    ///
    /// # Errors
    /// [`DspError::InvalidResampling`] for unsupported rates or zero channels.
    pub fn new(n_channels: usize, fs_in_hz: f64, fs_out_hz: f64) -> Result<Self, DspError> {
        if n_channels == 0 {
            return Err(DspError::InvalidResampling("no channels".into()));
        }
        let (up, down) = rational_factors(fs_in_hz, fs_out_hz)?;
        let (h, half_len) = if up == down {
            (vec![1.0], 0)
        } else {
            design(up, down)
        };
        let (n_pre_pad, delay_out) = if up == down {
            (0, 0)
        } else {
            let pad = down - half_len % down;
            (pad, (half_len + pad) / down)
        };
        let hp: Vec<f64> = std::iter::repeat_n(0.0, n_pre_pad).chain(h).collect();
        let phases: Vec<Vec<f64>> = (0..up)
            .map(|r| hp.iter().skip(r).step_by(up).copied().collect())
            .collect();
        let hist_len = phases.iter().map(Vec::len).max().unwrap_or(1).max(1);
        Ok(Self {
            up,
            down,
            phases,
            n_channels,
            history: vec![0.0; hist_len * n_channels],
            hist_len,
            n_in: 0,
            scratch: vec![0.0; n_channels],
            m_next: 0,
            delay_out,
        })
    }

    /// Delay of the output relative to scipy's zero-phase `resample_poly`, in output samples.
    pub fn delay_out_samples(&self) -> usize {
        self.delay_out
    }

    /// Number of channels per frame.
    pub fn n_channels(&self) -> usize {
        self.n_channels
    }

    /// Pushes one input frame (`n_channels` values); calls `emit` with every output frame that
    /// became computable. Allocation-free.
    ///
    /// Only the first `n_channels` values of `frame` are used and missing values count as 0, so a
    /// caller error cannot panic here.
    pub fn push_frame(&mut self, frame: &[f64], mut emit: impl FnMut(&[f64])) {
        let slot = (self.n_in % self.hist_len as u64) as usize;
        let c = self.n_channels;
        for ch in 0..c {
            self.history[slot * c + ch] = frame.get(ch).copied().unwrap_or(0.0);
        }
        let newest = self.n_in;
        self.n_in += 1;
        // Output m needs inputs up to floor(m·down/up); emit all whose newest input is `newest`.
        loop {
            let t = self.m_next * self.down as u64;
            let need = t / self.up as u64;
            if need > newest {
                break;
            }
            let phase = &self.phases[(t % self.up as u64) as usize];
            let out = &mut self.scratch;
            out.iter_mut().for_each(|v| *v = 0.0);
            // Tap j of this phase multiplies input `need − j`.
            for (j, &hk) in phase.iter().enumerate() {
                if j as u64 > need {
                    break;
                }
                let s = ((need - j as u64) % self.hist_len as u64) as usize;
                for (o, &x) in out.iter_mut().zip(&self.history[s * c..(s + 1) * c]) {
                    *o += hk * x;
                }
            }
            emit(out);
            self.m_next += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factors_reduce() {
        assert_eq!(rational_factors(160.0, 125.0).unwrap(), (25, 32));
        assert_eq!(rational_factors(250.0, 125.0).unwrap(), (1, 2));
        assert!(rational_factors(160.5, 125.0).is_err());
        assert!(rational_factors(0.0, 125.0).is_err());
    }

    #[test]
    fn i0_matches_known_values() {
        // I0(5) = 27.239871823604442 (Abramowitz & Stegun / scipy.special.i0).
        assert!((bessel_i0(5.0) - 27.239_871_823_604_442).abs() < 1e-12);
        assert_eq!(bessel_i0(0.0), 1.0);
    }

    #[test]
    fn streaming_equals_batch_shifted() {
        let x: Vec<f64> = (0..500)
            .map(|i| ((i as f64) * 0.37).sin() + 0.1 * i as f64)
            .collect();
        let batch = resample_poly(&x, 25, 32);
        let mut r = StreamingResampler::new(1, 160.0, 125.0).unwrap();
        let mut out = Vec::new();
        for &v in &x {
            r.push_frame(&[v], |f| out.push(f[0]));
        }
        let d = r.delay_out_samples();
        assert_eq!(d, 11);
        assert!(out.len() > d + 100);
        for (m, &y) in out.iter().enumerate().skip(d) {
            let want = batch[m - d];
            assert!(
                (y - want).abs() <= 1e-12 * want.abs().max(1.0),
                "m={m}: {y} vs {want}"
            );
        }
    }

    #[test]
    fn dc_is_preserved() {
        let y = resample_poly(&[1.0; 1000], 25, 32);
        assert_eq!(y.len(), 782);
        for v in &y[100..680] {
            assert!((v - 1.0).abs() < 1e-3, "{v}");
        }
    }
}
