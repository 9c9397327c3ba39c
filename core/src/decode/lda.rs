//! Two-class linear discriminant analysis: plain, Ledoit–Wolf shrinkage, and OpenViBE's variant.
//!
//! - [`LdaKind::Plain`] and [`LdaKind::LedoitWolf`] are scikit-learn's
//!   `LinearDiscriminantAnalysis(solver='lsqr', shrinkage=None | 'auto')`: the prior-weighted
//!   within-class covariance (each class standardised, Ledoit–Wolf shrunk and rescaled for
//!   `'auto'`), `w = Σ⁻¹(μ₁ − μ₀)`, `b = −½(μ₁ᵀΣ⁻¹μ₁ − μ₀ᵀΣ⁻¹μ₀) + ln(π₁/π₀)`,
//!   `P(positive) = 1/(1 + e^{−(w·x + b)})`. The golden test checks identical predictions and
//!   probabilities within 1e-9 of scikit-learn.
//! - The class priors π are the training set's class shares ([`ClassPrior::Empirical`],
//!   scikit-learn's and OpenViBE's default) or ½ each ([`ClassPrior::Balanced`], scikit-learn's
//!   `priors=[0.5, 0.5]`, used in the within-class covariance weights and the bias alike). Why
//!   balanced is the console's default: a calibration with twice as many rest trials as imagery
//!   trials otherwise bakes ln 2 of bias toward rest into every label, and on new runs that bias
//!   moves the attractor the wrong way (docs/performance.md, accuracy section).
//! - [`LdaKind::OpenVibe`] is OpenViBE's box (spec §a.4): the covariance of all vectors around
//!   the global mean (1/N), a pseudo-inverse that inverts eigenvalues ≥ 1e-10 and leaves smaller
//!   ones unchanged (the original's quirk), the same discriminant and a softmax probability.
//!
//! **Invariant:** a fitted [`Lda`] is plain data (weights, bias); scoring is allocation-free.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// Which covariance estimate the LDA uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LdaKind {
    /// Empirical within-class covariance (OpenViBE's "shrinkage off" in spirit; default).
    #[default]
    Plain,
    /// Ledoit–Wolf shrunk within-class covariance (`shrinkage='auto'`).
    LedoitWolf,
    /// OpenViBE's exact estimator (global covariance, thresholded pseudo-inverse).
    OpenVibe,
}

/// The class priors π₀, π₁ of the discriminant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ClassPrior {
    /// The training set's class shares (scikit-learn's and OpenViBE's default; models saved
    /// before the prior was stored were fitted with it).
    #[default]
    Empirical,
    /// ½ each, whatever the class counts.
    Balanced,
}

impl ClassPrior {
    /// Every name, for messages.
    pub const NAMES: &'static str = "balanced or empirical";

    /// Parses `balanced` or `empirical`.
    pub fn parse(text: &str) -> Option<Self> {
        match text.trim().to_lowercase().as_str() {
            "balanced" => Some(Self::Balanced),
            "empirical" => Some(Self::Empirical),
            _ => None,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Empirical => "empirical",
            Self::Balanced => "balanced",
        }
    }
}

/// How an LDA is fitted: the covariance estimate and the class priors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LdaSpec {
    /// Covariance estimate.
    pub kind: LdaKind,
    /// Class priors.
    pub prior: ClassPrior,
}

impl LdaSpec {
    /// `kind` with `prior`.
    pub fn new(kind: LdaKind, prior: ClassPrior) -> Self {
        Self { kind, prior }
    }
}

impl From<LdaKind> for LdaSpec {
    /// `kind` with the empirical priors (scikit-learn's default).
    fn from(kind: LdaKind) -> Self {
        Self {
            kind,
            prior: ClassPrior::Empirical,
        }
    }
}

/// The two classes of a classifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Class {
    /// Rest (imagery classifier) / no clench (jaw classifier); the command −1 / no toggle.
    Negative,
    /// Right-hand imagery / jaw clench; the command +1 / toggle.
    Positive,
}

impl Class {
    /// `true` for [`Class::Positive`].
    pub fn is_positive(self) -> bool {
        matches!(self, Self::Positive)
    }

    /// The class of a boolean label.
    pub fn from_positive(positive: bool) -> Self {
        if positive {
            Self::Positive
        } else {
            Self::Negative
        }
    }
}

/// One classifier decision.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ClassifierOutput {
    /// Decided class (positive iff `probability > 0.5`; a tie goes to negative like OpenViBE).
    pub label: Class,
    /// Probability of the positive class, in [0, 1].
    pub probability: f64,
}

/// Why an LDA could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// A class has too few samples.
    #[error(
        "LDA needs at least {needed} samples of each class, got {negative} negative and {positive} positive"
    )]
    TooFewSamples {
        /// Negative-class samples.
        negative: usize,
        /// Positive-class samples.
        positive: usize,
        /// Minimum per class.
        needed: usize,
    },
    /// Rows and labels disagree, or rows have different lengths.
    #[error("LDA input shape mismatch: {0}")]
    Shape(String),
    /// A feature is NaN or infinite.
    #[error("LDA input row {0} contains a non-finite value")]
    NonFinite(usize),
    /// The covariance is singular even after regularisation.
    #[error("LDA covariance is singular (constant or duplicated features)")]
    Singular,
    /// The Riemannian pipeline's tangent-space reference could not be fitted.
    #[error("tangent space: {0}")]
    Riemann(#[from] super::riemann::RiemannError),
}

/// A fitted two-class LDA: `decision = weights · x + bias`.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Lda {
    /// Estimator used.
    pub kind: LdaKind,
    /// Class priors used.
    #[cfg_attr(feature = "serde", serde(default))]
    pub prior: ClassPrior,
    /// Discriminant weights (positive minus negative class).
    pub weights: Vec<f64>,
    /// Discriminant offset.
    pub bias: f64,
}

fn empirical_cov(rows: &[&[f64]], d: usize) -> (DVector<f64>, DMatrix<f64>) {
    let n = rows.len() as f64;
    let mut mean = DVector::zeros(d);
    for r in rows {
        mean += DVector::from_column_slice(r);
    }
    mean /= n;
    let mut cov = DMatrix::zeros(d, d);
    for r in rows {
        let v = DVector::from_column_slice(r) - &mean;
        cov += &v * v.transpose();
    }
    cov /= n;
    (mean, cov)
}

/// Ledoit–Wolf shrinkage intensity of centred data (scikit-learn's `ledoit_wolf_shrinkage`).
pub fn ledoit_wolf_shrinkage(rows: &[Vec<f64>]) -> f64 {
    let n = rows.len();
    let d = rows.first().map_or(0, Vec::len);
    if n == 0 || d <= 1 {
        return 0.0;
    }
    let nf = n as f64;
    let mut mean = vec![0.0; d];
    for r in rows {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += v / nf;
        }
    }
    let x: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| r.iter().zip(&mean).map(|(v, m)| v - m).collect())
        .collect();
    let mut emp_trace = vec![0.0; d];
    for r in &x {
        for (t, v) in emp_trace.iter_mut().zip(r) {
            *t += v * v;
        }
    }
    emp_trace.iter_mut().for_each(|t| *t /= nf);
    let mu = emp_trace.iter().sum::<f64>() / d as f64;
    // beta_ = Σ_ij (X2ᵀX2)_ij, delta_ = Σ_ij (XᵀX)_ij² / n².
    let mut beta_ = 0.0;
    let mut delta_ = 0.0;
    for i in 0..d {
        for j in 0..d {
            let mut xx = 0.0;
            let mut x2x2 = 0.0;
            for r in &x {
                xx += r[i] * r[j];
                x2x2 += r[i] * r[i] * r[j] * r[j];
            }
            beta_ += x2x2;
            delta_ += xx * xx;
        }
    }
    delta_ /= nf * nf;
    let beta = 1.0 / (d as f64 * nf) * (beta_ / nf - delta_);
    let delta = (delta_ - 2.0 * mu * emp_trace.iter().sum::<f64>() + d as f64 * mu * mu) / d as f64;
    let beta = beta.min(delta);
    if beta == 0.0 { 0.0 } else { beta / delta }
}

/// Class covariance as scikit-learn's `_cov(X, shrinkage='auto')`.
fn ledoit_wolf_cov(rows: &[&[f64]], d: usize) -> DMatrix<f64> {
    let n = rows.len() as f64;
    let mut mean = vec![0.0; d];
    for r in rows {
        for (m, v) in mean.iter_mut().zip(r.iter()) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut scale = vec![0.0; d];
    for r in rows {
        for ((s, v), m) in scale.iter_mut().zip(r.iter()).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    for s in &mut scale {
        *s = (*s / n).sqrt();
        if *s == 0.0 {
            *s = 1.0;
        }
    }
    let z: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| {
            r.iter()
                .zip(&mean)
                .zip(&scale)
                .map(|((v, m), s)| (v - m) / s)
                .collect()
        })
        .collect();
    let shrink = ledoit_wolf_shrinkage(&z);
    let zr: Vec<&[f64]> = z.iter().map(Vec::as_slice).collect();
    let (_, emp) = empirical_cov(&zr, d);
    let mu = emp.trace() / d as f64;
    let mut cov = emp * (1.0 - shrink);
    for i in 0..d {
        cov[(i, i)] += shrink * mu;
    }
    for i in 0..d {
        for j in 0..d {
            cov[(i, j)] *= scale[i] * scale[j];
        }
    }
    cov
}

fn solve(cov: &DMatrix<f64>, b: &DVector<f64>) -> Result<DVector<f64>, FitError> {
    let svd = cov.clone().svd(true, true);
    let smax = svd.singular_values.max();
    if smax.is_nan() || smax <= 0.0 {
        return Err(FitError::Singular);
    }
    let eps = f64::EPSILON * cov.nrows() as f64 * smax;
    svd.solve(b, eps).map_err(|_| FitError::Singular)
}

impl Lda {
    /// Fits an LDA on `rows` (feature vectors) with boolean labels (`true` = positive); `spec`
    /// is an [`LdaKind`] (empirical priors) or an [`LdaSpec`].
    ///
    /// # Errors
    /// [`FitError`] for fewer than 2 samples in a class, mismatched shapes, non-finite values or
    /// a singular covariance.
    pub fn fit<R: AsRef<[f64]>>(
        rows: &[R],
        positive: &[bool],
        spec: impl Into<LdaSpec>,
    ) -> Result<Self, FitError> {
        let LdaSpec { kind, prior } = spec.into();
        if rows.len() != positive.len() {
            return Err(FitError::Shape(format!(
                "{} rows but {} labels",
                rows.len(),
                positive.len()
            )));
        }
        let d = rows.first().map_or(0, |r| r.as_ref().len());
        if d == 0 {
            return Err(FitError::Shape("no features".into()));
        }
        for (i, r) in rows.iter().enumerate() {
            let r = r.as_ref();
            if r.len() != d {
                return Err(FitError::Shape(format!(
                    "row {i} has {} features, row 0 has {d}",
                    r.len()
                )));
            }
            if r.iter().any(|v| !v.is_finite()) {
                return Err(FitError::NonFinite(i));
            }
        }
        let neg: Vec<&[f64]> = rows
            .iter()
            .zip(positive)
            .filter(|(_, p)| !**p)
            .map(|(r, _)| r.as_ref())
            .collect();
        let pos: Vec<&[f64]> = rows
            .iter()
            .zip(positive)
            .filter(|(_, p)| **p)
            .map(|(r, _)| r.as_ref())
            .collect();
        if neg.len() < 2 || pos.len() < 2 {
            return Err(FitError::TooFewSamples {
                negative: neg.len(),
                positive: pos.len(),
                needed: 2,
            });
        }
        let n = rows.len() as f64;
        let (pi0, pi1) = match prior {
            ClassPrior::Empirical => (neg.len() as f64 / n, pos.len() as f64 / n),
            ClassPrior::Balanced => (0.5, 0.5),
        };
        let (mu0, cov0) = empirical_cov(&neg, d);
        let (mu1, cov1) = empirical_cov(&pos, d);
        let (c0, c1) = (-0.5, -0.5);
        let (w0, w1) = match kind {
            LdaKind::Plain => {
                let cov = cov0 * pi0 + cov1 * pi1;
                (solve(&cov, &mu0)?, solve(&cov, &mu1)?)
            }
            LdaKind::LedoitWolf => {
                let cov = ledoit_wolf_cov(&neg, d) * pi0 + ledoit_wolf_cov(&pos, d) * pi1;
                (solve(&cov, &mu0)?, solve(&cov, &mu1)?)
            }
            LdaKind::OpenVibe => {
                let all: Vec<&[f64]> = rows.iter().map(|r| r.as_ref()).collect();
                let (_, cov) = empirical_cov(&all, d);
                let eig = SymmetricEigen::new(cov);
                let inv = eig
                    .eigenvalues
                    .map(|l| if l >= 1e-10 { 1.0 / l } else { l });
                let pinv =
                    &eig.eigenvectors * DMatrix::from_diagonal(&inv) * eig.eigenvectors.transpose();
                (&pinv * &mu0, &pinv * &mu1)
            }
        };
        let b0 = c0 * mu0.dot(&w0) + pi0.ln();
        let b1 = c1 * mu1.dot(&w1) + pi1.ln();
        let weights: Vec<f64> = (&w1 - &w0).iter().copied().collect();
        let bias = b1 - b0;
        if weights.iter().any(|v| !v.is_finite()) || !bias.is_finite() {
            return Err(FitError::Singular);
        }
        Ok(Self {
            kind,
            prior,
            weights,
            bias,
        })
    }

    /// Number of features expected.
    pub fn n_features(&self) -> usize {
        self.weights.len()
    }

    /// `weights · x + bias` (extra or missing features are ignored / count as 0).
    #[inline]
    pub fn decision(&self, x: &[f64]) -> f64 {
        self.weights.iter().zip(x).map(|(w, v)| w * v).sum::<f64>() + self.bias
    }

    /// Probability of the positive class.
    #[inline]
    pub fn probability(&self, x: &[f64]) -> f64 {
        sigmoid(self.decision(x))
    }

    /// Label and probability of one feature vector.
    #[inline]
    pub fn predict(&self, x: &[f64]) -> ClassifierOutput {
        let probability = self.probability(x);
        ClassifierOutput {
            label: Class::from_positive(probability > 0.5),
            probability,
        }
    }
}

/// The logistic function, without overflow.
pub fn sigmoid(d: f64) -> f64 {
    if d >= 0.0 {
        1.0 / (1.0 + (-d).exp())
    } else {
        let e = d.exp();
        e / (1.0 + e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn blobs(n: usize, sep: f64, seed: u64) -> (Vec<Vec<f64>>, Vec<bool>) {
        let mut rng = Rng::seed_from_u64(seed);
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for i in 0..n {
            let p = i % 3 == 0;
            let shift = if p { sep } else { 0.0 };
            rows.push(vec![
                rng.normal() + shift,
                rng.normal() * 2.0 - shift,
                rng.normal(),
            ]);
            y.push(p);
        }
        (rows, y)
    }

    #[test]
    fn separates_separable_data() {
        let (rows, y) = blobs(300, 8.0, 1);
        for kind in [LdaKind::Plain, LdaKind::LedoitWolf, LdaKind::OpenVibe] {
            let lda = Lda::fit(&rows, &y, kind).unwrap();
            let correct = rows
                .iter()
                .zip(&y)
                .filter(|(r, p)| lda.predict(r).label.is_positive() == **p)
                .count();
            assert_eq!(correct, rows.len(), "{kind:?}");
        }
    }

    #[test]
    fn balanced_priors_remove_the_class_share_from_the_bias() {
        // One positive in three: the empirical bias carries ln(π₁/π₀) = ln ½ that the balanced
        // one does not; the plain covariance is weighted by π too, so compare with OpenVibe's
        // (global covariance, no π weights) where only the ln term differs.
        let (rows, y) = blobs(90, 1.0, 4);
        let emp = Lda::fit(&rows, &y, LdaKind::OpenVibe).unwrap();
        let bal = Lda::fit(
            &rows,
            &y,
            LdaSpec::new(LdaKind::OpenVibe, ClassPrior::Balanced),
        )
        .unwrap();
        assert_eq!(emp.weights, bal.weights);
        let n_pos = y.iter().filter(|p| **p).count() as f64;
        let share = (n_pos / (90.0 - n_pos)).ln();
        assert!(
            (emp.bias - bal.bias - share).abs() < 1e-12,
            "{emp:?} {bal:?}"
        );
        assert_eq!(bal.prior, ClassPrior::Balanced);
        // Balanced data: both priors are ½ and the fits are identical.
        let even: Vec<bool> = (0..90).map(|i| i % 2 == 0).collect();
        for kind in [LdaKind::Plain, LdaKind::LedoitWolf] {
            let a = Lda::fit(&rows, &even, kind).unwrap();
            let b = Lda::fit(&rows, &even, LdaSpec::new(kind, ClassPrior::Balanced)).unwrap();
            assert_eq!((a.weights, a.bias), (b.weights, b.bias), "{kind:?}");
        }
    }

    #[test]
    fn balanced_priors_give_both_classes_the_same_recall_on_overlapping_imbalanced_data() {
        // Two rest per imagery, classes overlapping (separation 1 sd on a symmetric pair of
        // Gaussians): the empirical prior sends the boundary toward the minority class, so new
        // imagery is recalled far less often than new rest; the balanced prior does not.
        let (train, y) = blobs(3000, 1.0, 5);
        let (test, yt) = blobs(30000, 1.0, 6);
        let recalls = |lda: &Lda| {
            let (mut tp, mut np, mut tn, mut nn) = (0usize, 0usize, 0usize, 0usize);
            for (r, p) in test.iter().zip(&yt) {
                let said = lda.predict(r).label.is_positive();
                if *p {
                    np += 1;
                    tp += usize::from(said);
                } else {
                    nn += 1;
                    tn += usize::from(!said);
                }
            }
            (tp as f64 / np as f64, tn as f64 / nn as f64)
        };
        let (emp_pos, emp_neg) = recalls(&Lda::fit(&train, &y, LdaKind::Plain).unwrap());
        let bal = Lda::fit(
            &train,
            &y,
            LdaSpec::new(LdaKind::Plain, ClassPrior::Balanced),
        );
        let (bal_pos, bal_neg) = recalls(&bal.unwrap());
        eprintln!(
            "recall imagery / rest: empirical {emp_pos:.3} / {emp_neg:.3}, balanced {bal_pos:.3} / {bal_neg:.3}"
        );
        assert!(
            emp_neg - emp_pos > 0.2,
            "empirical: recall {emp_pos:.3} imagery vs {emp_neg:.3} rest"
        );
        assert!(
            (bal_pos - bal_neg).abs() < 0.05,
            "balanced: recall {bal_pos:.3} imagery vs {bal_neg:.3} rest"
        );
    }

    #[test]
    fn probability_is_a_probability() {
        let (rows, y) = blobs(90, 1.0, 2);
        let lda = Lda::fit(&rows, &y, LdaKind::Plain).unwrap();
        for r in &rows {
            let p = lda.probability(r);
            assert!((0.0..=1.0).contains(&p));
        }
        assert_eq!(sigmoid(1000.0), 1.0);
        assert_eq!(sigmoid(-1000.0), 0.0);
        assert_eq!(sigmoid(0.0), 0.5);
    }

    #[test]
    fn bad_input_is_an_error() {
        let (mut rows, y) = blobs(30, 1.0, 3);
        assert!(matches!(
            Lda::fit(&rows, &y[..10], LdaKind::Plain),
            Err(FitError::Shape(_))
        ));
        let one_class = vec![false; 30];
        assert!(matches!(
            Lda::fit(&rows, &one_class, LdaKind::Plain),
            Err(FitError::TooFewSamples { .. })
        ));
        rows[4][1] = f64::NAN;
        assert_eq!(
            Lda::fit(&rows, &y, LdaKind::Plain),
            Err(FitError::NonFinite(4))
        );
        let constant = vec![vec![1.0, 1.0]; 30];
        assert_eq!(
            Lda::fit(&constant, &y, LdaKind::Plain),
            Err(FitError::Singular)
        );
    }
}
