//! FastICA on the three derivations, the ocular/blink flag rule, and the cleaning matrix.
//!
//! [`FastIca::fit`] is scikit-learn's `FastICA(algorithm='parallel', fun='logcosh',
//! whiten='unit-variance')`: centring, PCA whitening, the symmetric fixed-point iteration, then
//! unit-variance sources. The golden test compares it with scikit-learn up to the sign and order
//! of the components (which ICA cannot determine).
//!
//! **Flag rule** (documented for the operator, computed on the calibration data the ICA was
//! fitted on, band-passed 1–40 Hz): for each component's time course `s`,
//! - `excess_kurtosis = E[s⁴]/E[s²]² − 3` (blinks are rare, large, one-sided deflections: ≫ 0),
//! - `low_freq_fraction` = share of the power below 4 Hz (a 4th-order Butterworth low-pass).
//!
//! A component is flagged **blink** when `excess_kurtosis ≥ 4` and `low_freq_fraction ≥ 0.5`,
//! and **ocular** (slow eye movement / drift) when `low_freq_fraction ≥ 0.75`. Background EEG at
//! central sites is near-Gaussian (kurtosis ≈ 0) with most of its 1–40 Hz power in the alpha/beta
//! range, so it stays unflagged. The operator sees every component's numbers and scalp pattern
//! (the mixing column) and may override the choice; the removed set is stored with the model.
//!
//! **Invariant:** the cleaning matrix `A·diag(keep)·W` is the identity when nothing is removed,
//! so an ICA that removes nothing leaves the features unchanged.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::dsp::{BandKind, Frame, N_CHANNELS, SosFilter, butter};
use crate::rng::Rng;

/// Why an ICA fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IcaError {
    /// Too few samples for a stable fit.
    #[error("ICA needs at least {needed} samples, got {got}")]
    TooFewSamples {
        /// Minimum.
        needed: usize,
        /// Given.
        got: usize,
    },
    /// The data are rank-deficient (a derivation is constant or a copy of another).
    #[error(
        "ICA data are rank-deficient (eigenvalues {eigenvalues:?}): a derivation is flat or duplicated"
    )]
    RankDeficient {
        /// Covariance eigenvalues.
        eigenvalues: [f64; 3],
    },
    /// A value is NaN or infinite.
    #[error("ICA data contain a non-finite value at sample {0}")]
    NonFinite(usize),
}

/// Options of the FastICA iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct FastIcaOptions {
    /// Iteration cap.
    pub max_iter: usize,
    /// Convergence tolerance on `max |⟨w_new, w_old⟩| − 1`.
    pub tol: f64,
    /// Initial unmixing guess (scikit-learn draws it from a standard normal).
    pub w_init: Matrix3<f64>,
}

impl FastIcaOptions {
    /// Options with a standard-normal `w_init` drawn from `seed`.
    pub fn seeded(seed: u64, max_iter: usize, tol: f64) -> Self {
        let mut rng = Rng::seed_from_u64(seed);
        let w_init = Matrix3::from_fn(|_, _| rng.normal());
        Self {
            max_iter,
            tol,
            w_init,
        }
    }
}

/// A fitted FastICA: `sources = unmixing · (x − mean)`, `x = mixing · sources + mean`.
#[derive(Debug, Clone, PartialEq)]
pub struct FastIca {
    /// Per-derivation mean of the fit data.
    pub mean: Vector3<f64>,
    /// Unmixing matrix (scikit-learn's `components_`), rows = components.
    pub unmixing: Matrix3<f64>,
    /// Mixing matrix (`mixing_`), columns = component scalp patterns.
    pub mixing: Matrix3<f64>,
    /// Iterations used.
    pub n_iter: usize,
    /// Whether the tolerance was reached before `max_iter`.
    pub converged: bool,
}

fn sym_decorrelation(w: &Matrix3<f64>) -> Matrix3<f64> {
    let eig = SymmetricEigen::new(w * w.transpose());
    let u = eig.eigenvectors;
    let s = eig.eigenvalues.map(|v| v.max(f64::MIN_POSITIVE));
    let d = Matrix3::from_diagonal(&s.map(|v| 1.0 / v.sqrt()));
    u * d * u.transpose() * w
}

impl FastIca {
    /// Fits FastICA to `data` (frames of the 3 derivations).
    ///
    /// # Errors
    /// [`IcaError`] for fewer than 10 samples, non-finite values or rank-deficient data.
    pub fn fit(data: &[Frame], opts: &FastIcaOptions) -> Result<Self, IcaError> {
        const MIN: usize = 10;
        if data.len() < MIN {
            return Err(IcaError::TooFewSamples {
                needed: MIN,
                got: data.len(),
            });
        }
        if let Some(i) = data.iter().position(|f| f.iter().any(|v| !v.is_finite())) {
            return Err(IcaError::NonFinite(i));
        }
        let n = data.len() as f64;
        let mut mean = Vector3::zeros();
        for f in data {
            mean += Vector3::from(*f);
        }
        mean /= n;
        let centred = |f: &Frame| Vector3::from(*f) - mean;
        let mut c = Matrix3::zeros();
        for f in data {
            let v = centred(f);
            c += v * v.transpose();
        }
        // Whitening by PCA (scikit-learn: SVD of Xᵀ, singular values d = sqrt(eig(XᵀX))).
        let eig = SymmetricEigen::new(c);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let lambdas = [
            eig.eigenvalues[order[0]],
            eig.eigenvalues[order[1]],
            eig.eigenvalues[order[2]],
        ];
        if lambdas[2] <= lambdas[0] * 1e-12 || lambdas[2] <= 0.0 {
            return Err(IcaError::RankDeficient {
                eigenvalues: lambdas,
            });
        }
        let mut k = Matrix3::zeros();
        for (row, &j) in order.iter().enumerate() {
            let mut u = eig.eigenvectors.column(j).into_owned();
            if u[0] < 0.0 {
                u = -u;
            }
            let d = eig.eigenvalues[j].sqrt();
            for col in 0..3 {
                k[(row, col)] = u[col] / d;
            }
        }
        let scale = n.sqrt();
        let white: Vec<Vector3<f64>> = data.iter().map(|f| k * centred(f) * scale).collect();

        let mut w = sym_decorrelation(&opts.w_init);
        let mut n_iter = 0;
        let mut converged = false;
        for it in 0..opts.max_iter {
            let mut gx = Matrix3::zeros();
            let mut g_mean = Vector3::zeros();
            for x in &white {
                let wx = w * x;
                let g = wx.map(f64::tanh);
                gx += g * x.transpose();
                g_mean += g.map(|v| 1.0 - v * v);
            }
            gx /= n;
            g_mean /= n;
            let mut target = gx;
            for r in 0..3 {
                for col in 0..3 {
                    target[(r, col)] -= g_mean[r] * w[(r, col)];
                }
            }
            let w1 = sym_decorrelation(&target);
            let lim = (0..3)
                .map(|r| (w1.row(r).dot(&w.row(r)).abs() - 1.0).abs())
                .fold(0.0f64, f64::max);
            w = w1;
            n_iter = it + 1;
            if lim < opts.tol {
                converged = true;
                break;
            }
        }
        // Unit-variance sources.
        let mut unmixing = w * k;
        let mut var = Vector3::zeros();
        for f in data {
            let s = unmixing * centred(f);
            var += s.component_mul(&s);
        }
        var /= n;
        for r in 0..3 {
            let sd = var[r].sqrt();
            if sd > 0.0 {
                for col in 0..3 {
                    unmixing[(r, col)] /= sd;
                }
            }
        }
        let mixing = unmixing.try_inverse().ok_or(IcaError::RankDeficient {
            eigenvalues: lambdas,
        })?;
        Ok(Self {
            mean,
            unmixing,
            mixing,
            n_iter,
            converged,
        })
    }

    /// Component activations of one frame.
    pub fn sources(&self, x: &Frame) -> Frame {
        let s = self.unmixing * (Vector3::from(*x) - self.mean);
        [s[0], s[1], s[2]]
    }

    /// The 3×3 matrix that removes `removed` components and back-projects the rest:
    /// `mixing · diag(keep) · unmixing` (applied to signals whose mean is irrelevant, i.e.
    /// before band-pass filters). Unknown indices are ignored.
    pub fn cleaning_matrix(&self, removed: &[usize]) -> Matrix3<f64> {
        let mut keep = Vector3::repeat(1.0);
        for &r in removed {
            if r < N_CHANNELS {
                keep[r] = 0.0;
            }
        }
        if removed.iter().all(|&r| r >= N_CHANNELS) {
            return Matrix3::identity();
        }
        self.mixing * Matrix3::from_diagonal(&keep) * self.unmixing
    }
}

/// Why a component was flagged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ArtifactFlag {
    /// Peaky and low-frequency: eye blinks.
    Blink,
    /// Dominated by power below 4 Hz: slow eye movements or drift.
    Ocular,
}

/// Numbers the flag rule looks at, per component.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ComponentReport {
    /// Component index (row of the unmixing matrix).
    pub index: usize,
    /// `E[s⁴]/E[s²]² − 3` on the fit data.
    pub excess_kurtosis: f64,
    /// Share of the power below 4 Hz.
    pub low_freq_fraction: f64,
    /// Scalp pattern: the mixing column (how the component appears on each derivation).
    pub pattern: [f64; 3],
    /// The rule's verdict.
    pub flag: Option<ArtifactFlag>,
    /// Whether the model removes it.
    pub removed: bool,
}

/// Kurtosis threshold of the blink rule.
pub const BLINK_KURTOSIS: f64 = 4.0;
/// Low-frequency share threshold of the blink rule.
pub const BLINK_LOW_FRACTION: f64 = 0.5;
/// Low-frequency share threshold of the ocular rule.
pub const OCULAR_LOW_FRACTION: f64 = 0.75;
/// Upper edge of the "low frequency" band of the rule, Hz.
pub const LOW_FREQ_HZ: f64 = 4.0;

/// Applies the flag rule to one component's statistics.
pub fn flag_rule(excess_kurtosis: f64, low_freq_fraction: f64) -> Option<ArtifactFlag> {
    if excess_kurtosis >= BLINK_KURTOSIS && low_freq_fraction >= BLINK_LOW_FRACTION {
        Some(ArtifactFlag::Blink)
    } else if low_freq_fraction >= OCULAR_LOW_FRACTION {
        Some(ArtifactFlag::Ocular)
    } else {
        None
    }
}

/// Statistics and flags of every component of `ica` on `data` (sampled at `fs_hz`, already
/// band-passed as the fit data were). `removed` marks the components the model drops.
pub fn component_reports(
    ica: &FastIca,
    data: &[Frame],
    fs_hz: f64,
    removed: &[usize],
) -> Vec<ComponentReport> {
    let lp = butter(
        4,
        BandKind::Lowpass {
            cutoff_hz: LOW_FREQ_HZ,
        },
        fs_hz,
    )
    .unwrap_or_default();
    let mut filters: [SosFilter; 3] = std::array::from_fn(|_| SosFilter::new(lp.clone()));
    let mut m2 = [0.0; 3];
    let mut m4 = [0.0; 3];
    let mut low = [0.0; 3];
    for f in data {
        let s = ica.sources(f);
        for c in 0..3 {
            let v2 = s[c] * s[c];
            m2[c] += v2;
            m4[c] += v2 * v2;
            let l = filters[c].process(s[c]);
            low[c] += l * l;
        }
    }
    let n = data.len().max(1) as f64;
    (0..3)
        .map(|c| {
            let e2 = m2[c] / n;
            let kurt = if e2 > 0.0 {
                m4[c] / n / (e2 * e2) - 3.0
            } else {
                0.0
            };
            let frac = if m2[c] > 0.0 {
                (low[c] / m2[c]).min(1.0)
            } else {
                0.0
            };
            ComponentReport {
                index: c,
                excess_kurtosis: kurt,
                low_freq_fraction: frac,
                pattern: [ica.mixing[(0, c)], ica.mixing[(1, c)], ica.mixing[(2, c)]],
                flag: flag_rule(kurt, frac),
                removed: removed.contains(&c),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three sources (alpha-like sine, uniform noise, sparse blinks) mixed into 3 channels.
    fn synthetic(n: usize) -> (Vec<Frame>, Vec<Frame>) {
        let mut rng = Rng::seed_from_u64(7);
        let fs = 125.0;
        let mut sources = Vec::with_capacity(n);
        for i in 0..n {
            let t = i as f64 / fs;
            let alpha = (2.0 * std::f64::consts::PI * 10.0 * t).sin();
            let noise = rng.uniform_in(-1.7, 1.7);
            // A 0.3 s half-cosine bump every ~3 s.
            let phase = t % 3.1;
            let blink = if phase < 0.3 {
                6.0 * (std::f64::consts::PI * phase / 0.3).sin()
            } else {
                0.0
            };
            sources.push([alpha, noise, blink]);
        }
        let a = Matrix3::new(1.0, 0.4, 0.9, 0.3, 1.0, 0.8, -0.5, 0.2, 0.7);
        let mixed = sources
            .iter()
            .map(|s| {
                let x = a * Vector3::from(*s);
                [x[0], x[1], x[2]]
            })
            .collect();
        (sources, mixed)
    }

    #[test]
    fn recovers_sources_and_flags_the_blink() {
        let (sources, mixed) = synthetic(6000);
        let ica = FastIca::fit(&mixed, &FastIcaOptions::seeded(1, 500, 1e-10)).unwrap();
        assert!(ica.converged);
        let reports = component_reports(&ica, &mixed, 125.0, &[]);
        let flagged: Vec<_> = reports.iter().filter(|r| r.flag.is_some()).collect();
        assert_eq!(flagged.len(), 1, "{reports:?}");
        assert_eq!(flagged[0].flag, Some(ArtifactFlag::Blink));
        let blink = flagged[0].index;
        // Removing it leaves the mixture of the other two sources: correlation with the true
        // blink-free signal on every channel ≥ 0.999.
        let m = ica.cleaning_matrix(&[blink]);
        let a = Matrix3::new(1.0, 0.4, 0.9, 0.3, 1.0, 0.8, -0.5, 0.2, 0.7);
        for ch in 0..3 {
            let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
            let (mut mx, mut my) = (0.0, 0.0);
            let pairs: Vec<(f64, f64)> = mixed
                .iter()
                .zip(&sources)
                .map(|(x, s)| {
                    let cleaned = m * (Vector3::from(*x) - ica.mean) + ica.mean;
                    let truth = a * Vector3::new(s[0], s[1], 0.0);
                    (cleaned[ch], truth[ch])
                })
                .collect();
            for (x, y) in &pairs {
                mx += x;
                my += y;
            }
            mx /= pairs.len() as f64;
            my /= pairs.len() as f64;
            for (x, y) in &pairs {
                sxy += (x - mx) * (y - my);
                sxx += (x - mx) * (x - mx);
                syy += (y - my) * (y - my);
            }
            let r = sxy / (sxx * syy).sqrt();
            assert!(r > 0.999, "channel {ch}: r = {r}");
        }
    }

    #[test]
    fn removing_nothing_is_identity() {
        let (_, mixed) = synthetic(2000);
        let ica = FastIca::fit(&mixed, &FastIcaOptions::seeded(2, 300, 1e-8)).unwrap();
        let m = ica.cleaning_matrix(&[]);
        assert!((m - Matrix3::identity()).abs().max() < 1e-12);
        let m_all_kept = ica.mixing * ica.unmixing;
        assert!((m_all_kept - Matrix3::identity()).abs().max() < 1e-9);
    }

    #[test]
    fn rejects_degenerate_data() {
        let flat: Vec<Frame> = (0..100).map(|i| [i as f64, 2.0 * i as f64, 1.0]).collect();
        assert!(matches!(
            FastIca::fit(&flat, &FastIcaOptions::seeded(0, 10, 1e-4)),
            Err(IcaError::RankDeficient { .. })
        ));
        let mut nan: Vec<Frame> = (0..100).map(|i| [i as f64, (i * i) as f64, 1.0]).collect();
        nan[5][1] = f64::NAN;
        assert_eq!(
            FastIca::fit(&nan, &FastIcaOptions::seeded(0, 10, 1e-4)),
            Err(IcaError::NonFinite(5))
        );
        assert!(FastIca::fit(&[[0.0; 3]; 3], &FastIcaOptions::seeded(0, 10, 1e-4)).is_err());
    }

    #[test]
    fn flag_rule_thresholds() {
        assert_eq!(flag_rule(8.0, 0.6), Some(ArtifactFlag::Blink));
        assert_eq!(flag_rule(0.0, 0.9), Some(ArtifactFlag::Ocular));
        assert_eq!(flag_rule(8.0, 0.2), None);
        assert_eq!(flag_rule(0.2, 0.3), None);
    }
}
