//! Two-class metrics and chance levels.
//!
//! Accuracy, balanced accuracy, Cohen's kappa, ROC-AUC and the confusion matrix follow
//! scikit-learn's definitions (golden-tested). The chance level follows Müller-Putz et al. 2008
//! ("Better than random? A closer look on BCI results"): with `n` trials, an accuracy is above
//! chance at α = 5 % when it exceeds the 95 % quantile of Binomial(n, p₀)/n, where p₀ is the
//! accuracy of guessing (the majority share for accuracy, ½ for balanced accuracy).
//!
//! **Invariant:** undefined quantities (kappa with one class only, AUC without both classes)
//! are `None`, never NaN.

/// Chance levels for a number of trials.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChanceLevel {
    /// Trials the bound is computed for.
    pub n_trials: usize,
    /// Accuracy of always answering the majority class.
    pub accuracy: f64,
    /// Upper end of the 95 % interval of chance accuracy (binomial, p = majority share).
    pub accuracy_upper_95: f64,
    /// Balanced accuracy of guessing (½).
    pub balanced_accuracy: f64,
    /// Upper end of the 95 % interval of chance balanced accuracy (binomial, p = ½).
    pub balanced_accuracy_upper_95: f64,
}

impl ChanceLevel {
    /// Chance levels for `n_negative` and `n_positive` trials.
    pub fn new(n_negative: usize, n_positive: usize) -> Self {
        let n = n_negative + n_positive;
        let majority = if n == 0 {
            0.5
        } else {
            n_negative.max(n_positive) as f64 / n as f64
        };
        let upper = |p: f64| {
            if n == 0 {
                1.0
            } else {
                binom_ppf(0.95, n as u64, p) as f64 / n as f64
            }
        };
        Self {
            n_trials: n,
            accuracy: majority,
            accuracy_upper_95: upper(majority),
            balanced_accuracy: 0.5,
            balanced_accuracy_upper_95: upper(0.5),
        }
    }
}

/// Smallest `k` with `P(X ≤ k) ≥ q` for `X ~ Binomial(n, p)` (scipy's `binom.ppf`).
pub fn binom_ppf(q: f64, n: u64, p: f64) -> u64 {
    if p <= 0.0 {
        return 0;
    }
    if p >= 1.0 || q >= 1.0 {
        return n;
    }
    // Log-space recursion of the pmf: no underflow of (1 − p)ⁿ for large n.
    let (lp, lq) = (p.ln(), (1.0 - p).ln());
    let mut log_pmf = n as f64 * lq;
    let mut cdf = 0.0;
    // Guard against accumulated rounding just below q (scipy compares with a small slack too).
    let target = q * (1.0 - 4.0 * f64::EPSILON);
    for k in 0..=n {
        if k > 0 {
            log_pmf += ((n - k + 1) as f64).ln() - (k as f64).ln() + lp - lq;
        }
        cdf += log_pmf.exp();
        if cdf >= target {
            return k;
        }
    }
    n
}

/// Metrics of a set of two-class decisions.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct BinaryMetrics {
    /// Items scored.
    pub n: usize,
    /// Items whose truth is negative.
    pub n_negative: usize,
    /// Items whose truth is positive.
    pub n_positive: usize,
    /// Share of correct decisions.
    pub accuracy: f64,
    /// Mean recall over the classes present.
    pub balanced_accuracy: f64,
    /// Cohen's kappa (`None` when undefined).
    pub kappa: Option<f64>,
    /// Area under the ROC curve of the positive-class scores (`None` without both classes).
    pub roc_auc: Option<f64>,
    /// `confusion[truth][predicted]`, index 0 = negative, 1 = positive.
    pub confusion: [[usize; 2]; 2],
    /// Chance levels for these counts.
    pub chance: ChanceLevel,
}

/// Computes [`BinaryMetrics`] from truths, decisions and positive-class scores (same length;
/// extra entries of the longer slices are ignored).
pub fn binary_metrics(truth: &[bool], predicted: &[bool], scores: &[f64]) -> BinaryMetrics {
    let n = truth.len().min(predicted.len());
    let mut cm = [[0usize; 2]; 2];
    for (t, p) in truth.iter().zip(predicted).take(n) {
        cm[usize::from(*t)][usize::from(*p)] += 1;
    }
    let correct = cm[0][0] + cm[1][1];
    let n_neg = cm[0][0] + cm[0][1];
    let n_pos = cm[1][0] + cm[1][1];
    let accuracy = if n == 0 {
        0.0
    } else {
        correct as f64 / n as f64
    };
    let recalls: Vec<f64> = [(cm[0][0], n_neg), (cm[1][1], n_pos)]
        .iter()
        .filter(|(_, total)| *total > 0)
        .map(|(hit, total)| *hit as f64 / *total as f64)
        .collect();
    let balanced_accuracy = if recalls.is_empty() {
        0.0
    } else {
        recalls.iter().sum::<f64>() / recalls.len() as f64
    };
    let kappa = if n == 0 {
        None
    } else {
        let nf = n as f64;
        let pred_neg = (cm[0][0] + cm[1][0]) as f64;
        let pred_pos = (cm[0][1] + cm[1][1]) as f64;
        let pe = (n_neg as f64 * pred_neg + n_pos as f64 * pred_pos) / (nf * nf);
        let po = accuracy;
        if (1.0 - pe).abs() < 1e-15 {
            None
        } else {
            Some((po - pe) / (1.0 - pe))
        }
    };
    let roc_auc = roc_auc(&truth[..n], &scores[..n.min(scores.len())]);
    BinaryMetrics {
        n,
        n_negative: n_neg,
        n_positive: n_pos,
        accuracy,
        balanced_accuracy,
        kappa,
        roc_auc,
        confusion: cm,
        chance: ChanceLevel::new(n_neg, n_pos),
    }
}

/// ROC-AUC by the Mann–Whitney statistic with average ranks for ties (scikit-learn's value).
pub fn roc_auc(truth: &[bool], scores: &[f64]) -> Option<f64> {
    let n = truth.len().min(scores.len());
    if scores[..n].iter().any(|s| !s.is_finite()) {
        return None;
    }
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let mut ranks = vec![0.0; n];
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && scores[idx[j]] == scores[idx[i]] {
            j += 1;
        }
        // Ranks i+1 … j share their mean.
        let r = (i + 1 + j) as f64 / 2.0;
        for &k in &idx[i..j] {
            ranks[k] = r;
        }
        i = j;
    }
    let n_pos = truth[..n].iter().filter(|t| **t).count();
    let n_neg = n - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return None;
    }
    let rank_sum: f64 = (0..n).filter(|&k| truth[k]).map(|k| ranks[k]).sum();
    let u = rank_sum - (n_pos * (n_pos + 1)) as f64 / 2.0;
    Some(u / (n_pos as f64 * n_neg as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_inverted() {
        let t = [false, false, true, true];
        let m = binary_metrics(&t, &t, &[0.1, 0.2, 0.8, 0.9]);
        assert_eq!(m.accuracy, 1.0);
        assert_eq!(m.kappa, Some(1.0));
        assert_eq!(m.roc_auc, Some(1.0));
        let inv = [true, true, false, false];
        let m = binary_metrics(&t, &inv, &[0.9, 0.8, 0.2, 0.1]);
        assert_eq!(m.balanced_accuracy, 0.0);
        assert_eq!(m.roc_auc, Some(0.0));
        assert_eq!(m.confusion, [[0, 2], [2, 0]]);
    }

    #[test]
    fn undefined_is_none() {
        let m = binary_metrics(&[true, true], &[true, true], &[0.7, 0.9]);
        assert_eq!(m.roc_auc, None);
        assert_eq!(m.kappa, None);
        assert_eq!(binary_metrics(&[], &[], &[]).kappa, None);
    }

    #[test]
    fn chance_bound_shrinks_with_trials() {
        let small = ChanceLevel::new(5, 5);
        let big = ChanceLevel::new(500, 500);
        assert!(small.balanced_accuracy_upper_95 > big.balanced_accuracy_upper_95);
        assert!(big.balanced_accuracy_upper_95 > 0.5 && big.balanced_accuracy_upper_95 < 0.53);
        assert_eq!(binom_ppf(0.95, 10, 0.0), 0);
        assert_eq!(binom_ppf(0.95, 10, 1.0), 10);
    }
}
