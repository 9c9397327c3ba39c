//! Cross-validation: OpenViBE's 10 contiguous folds of windows, and honest trial-wise
//! stratified k-fold.
//!
//! - [`openvibe_cv`]: the feature vectors in arrival order, folds `[i·N/k, (i+1)·N/k)`, not
//!   shuffled; reported as the mean (± population sd) of per-fold accuracy, exactly what
//!   OpenViBE's classifier trainer prints (spec §a.4). Windows of one trial overlap by 243/250
//!   samples, so windows of a test trial sit in the training folds next to it: this figure is
//!   optimistic.
//! - [`trialwise_cv`]: every window of a trial stays in one fold; folds are stratified by trial
//!   label with scikit-learn's `StratifiedKFold(k, shuffle=False)` assignment (golden-tested), a
//!   trial's probability is the mean of its windows' probabilities, and metrics are per trial.
//!
//! **Invariant:** both are deterministic functions of their input.

use super::lda::{FitError, LdaSpec};
use super::metrics::{BinaryMetrics, binary_metrics};
use super::pipeline::{Fitted, PipelineKind};

/// Feature windows with their labels and trial membership, in arrival order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WindowSet {
    /// One feature vector per window.
    pub rows: Vec<Vec<f64>>,
    /// Window label (`true` = positive class).
    pub positive: Vec<bool>,
    /// Trial index of each window (indices into the trial list, increasing in arrival order).
    pub trial: Vec<usize>,
}

impl WindowSet {
    /// Number of windows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no windows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Number of trials (one more than the largest trial index).
    pub fn n_trials(&self) -> usize {
        self.trial.iter().max().map_or(0, |m| m + 1)
    }

    /// Label of each trial (that of its first window).
    pub fn trial_labels(&self) -> Vec<bool> {
        let mut labels = vec![false; self.n_trials()];
        for (t, p) in self.trial.iter().zip(&self.positive).rev() {
            labels[*t] = *p;
        }
        labels
    }
}

/// Fold of each item as scikit-learn's `StratifiedKFold(k, shuffle=False)` assigns it.
pub fn stratified_folds(labels: &[bool], k: usize) -> Vec<usize> {
    let k = k.max(1);
    // Classes encoded by order of first appearance.
    let first = labels.first().copied().unwrap_or(false);
    let encode = |l: bool| usize::from(l != first);
    let n_classes = if labels.iter().any(|&l| l != first) {
        2
    } else {
        1
    };
    let mut sorted: Vec<usize> = labels.iter().map(|&l| encode(l)).collect();
    sorted.sort_unstable();
    // allocation[i][c] = how many of class c land in fold i (round robin over the sorted labels).
    let mut allocation = vec![[0usize; 2]; k];
    for (i, &c) in sorted.iter().enumerate() {
        allocation[i % k][c] += 1;
    }
    let mut folds = vec![0usize; labels.len()];
    for c in 0..n_classes {
        let blocks: Vec<usize> = allocation
            .iter()
            .enumerate()
            .flat_map(|(i, per_class)| std::iter::repeat_n(i, per_class[c]))
            .collect();
        let mut next = blocks.into_iter();
        for (f, &l) in folds.iter_mut().zip(labels) {
            if encode(l) == c {
                *f = next.next().unwrap_or(0);
            }
        }
    }
    folds
}

/// Result of OpenViBE's cross-validation.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct OpenVibeCv {
    /// Number of folds.
    pub folds: usize,
    /// Accuracy of each fold.
    pub fold_accuracy: Vec<f64>,
    /// Mean of the fold accuracies (what OpenViBE prints as "Cross-validation test accuracy").
    pub mean_accuracy: f64,
    /// Population standard deviation of the fold accuracies.
    pub sd_accuracy: f64,
    /// Metrics of all held-out windows pooled.
    pub window_metrics: BinaryMetrics,
}

/// Result of trial-wise stratified cross-validation.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrialwiseCv {
    /// Number of folds.
    pub folds: usize,
    /// Metrics per trial (trial probability = mean of its windows').
    pub trial_metrics: BinaryMetrics,
    /// Metrics per window.
    pub window_metrics: BinaryMetrics,
    /// Held-out probability of the positive class per trial.
    pub trial_probability: Vec<f64>,
}

fn fit_subset(
    set: &WindowSet,
    take: &[bool],
    pipeline: PipelineKind,
    n_bands: usize,
    kind: LdaSpec,
) -> Result<Fitted, FitError> {
    let rows: Vec<&[f64]> = set
        .rows
        .iter()
        .zip(take)
        .filter(|(_, t)| **t)
        .map(|(r, _)| r.as_slice())
        .collect();
    let labels: Vec<bool> = set
        .positive
        .iter()
        .zip(take)
        .filter(|(_, t)| **t)
        .map(|(p, _)| *p)
        .collect();
    Fitted::fit(pipeline, n_bands, &rows, &labels, kind)
}

/// OpenViBE's k contiguous folds over the windows in arrival order.
///
/// # Errors
/// [`FitError`] when a training split cannot be fitted (e.g. it holds one class only).
pub fn openvibe_cv(
    set: &WindowSet,
    k: usize,
    kind: impl Into<LdaSpec>,
) -> Result<OpenVibeCv, FitError> {
    openvibe_cv_pipeline(set, k, PipelineKind::Paper, 0, kind)
}

/// [`openvibe_cv`] for any pipeline (`n_bands` for the Riemannian one's covariance layout).
///
/// # Errors
/// [`FitError`] when a fold's fit fails.
pub fn openvibe_cv_pipeline(
    set: &WindowSet,
    k: usize,
    pipeline: PipelineKind,
    n_bands: usize,
    kind: impl Into<LdaSpec>,
) -> Result<OpenVibeCv, FitError> {
    let kind = kind.into();
    let n = set.len();
    let k = k.clamp(1, n.max(1));
    let mut prob = vec![0.0; n];
    let mut fold_accuracy = Vec::with_capacity(k);
    for i in 0..k {
        let (lo, hi) = (i * n / k, (i + 1) * n / k);
        let take: Vec<bool> = (0..n).map(|j| j < lo || j >= hi).collect();
        let lda = fit_subset(set, &take, pipeline, n_bands, kind)?;
        let mut correct = 0;
        for ((p, row), truth) in prob[lo..hi]
            .iter_mut()
            .zip(&set.rows[lo..hi])
            .zip(&set.positive[lo..hi])
        {
            *p = lda.probability(row);
            if (*p > 0.5) == *truth {
                correct += 1;
            }
        }
        fold_accuracy.push(if hi > lo {
            correct as f64 / (hi - lo) as f64
        } else {
            0.0
        });
    }
    let mean = fold_accuracy.iter().sum::<f64>() / k as f64;
    let var = fold_accuracy
        .iter()
        .map(|a| (a - mean) * (a - mean))
        .sum::<f64>()
        / k as f64;
    let pred: Vec<bool> = prob.iter().map(|p| *p > 0.5).collect();
    Ok(OpenVibeCv {
        folds: k,
        fold_accuracy,
        mean_accuracy: mean,
        sd_accuracy: var.sqrt(),
        window_metrics: binary_metrics(&set.positive, &pred, &prob),
    })
}

/// Trial-wise stratified k-fold cross-validation.
///
/// # Errors
/// [`FitError`] when a training split cannot be fitted.
pub fn trialwise_cv(
    set: &WindowSet,
    k: usize,
    kind: impl Into<LdaSpec>,
) -> Result<TrialwiseCv, FitError> {
    let kind = kind.into();
    let trial_labels = set.trial_labels();
    let n_trials = trial_labels.len();
    let k = k.clamp(1, n_trials.max(1));
    let fold_of_trial = stratified_folds(&trial_labels, k);
    let mut prob = vec![0.0; set.len()];
    for f in 0..k {
        let take: Vec<bool> = set.trial.iter().map(|t| fold_of_trial[*t] != f).collect();
        if take.iter().all(|t| *t) {
            continue; // empty test fold
        }
        let lda = fit_subset(set, &take, PipelineKind::Paper, 0, kind)?;
        for (j, t) in take.iter().enumerate() {
            if !t {
                prob[j] = lda.probability(&set.rows[j]);
            }
        }
    }
    let trial_probability = trial_mean_probability(&set.trial, &prob, n_trials);
    let trial_pred: Vec<bool> = trial_probability.iter().map(|p| *p > 0.5).collect();
    let window_pred: Vec<bool> = prob.iter().map(|p| *p > 0.5).collect();
    Ok(TrialwiseCv {
        folds: k,
        trial_metrics: binary_metrics(&trial_labels, &trial_pred, &trial_probability),
        window_metrics: binary_metrics(&set.positive, &window_pred, &prob),
        trial_probability,
    })
}

/// Each trial's mean window probability (0.5 for a trial without windows).
pub(crate) fn trial_mean_probability(trial: &[usize], prob: &[f64], n_trials: usize) -> Vec<f64> {
    let mut sum = vec![0.0; n_trials];
    let mut count = vec![0usize; n_trials];
    for (t, p) in trial.iter().zip(prob) {
        sum[*t] += p;
        count[*t] += 1;
    }
    sum.iter()
        .zip(&count)
        .map(|(s, c)| if *c > 0 { s / *c as f64 } else { 0.5 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stratified_blocks_per_class() {
        // 3 negatives then 2 positives, 2 folds: round robin over [0,0,0,1,1] gives
        // fold0 = {0,0,1}, fold1 = {0,1}: negatives → [0,0,1], positives → [0,1].
        let labels = [false, false, false, true, true];
        assert_eq!(stratified_folds(&labels, 2), vec![0, 0, 1, 0, 1]);
    }

    #[test]
    fn windows_of_a_trial_share_a_fold() {
        let mut set = WindowSet::default();
        for t in 0..20 {
            let p = t % 2 == 1;
            for w in 0..3 {
                let v = if p { 1.0 } else { -1.0 };
                set.rows
                    .push(vec![v + 0.01 * w as f64, 0.3 * (t as f64).sin()]);
                set.positive.push(p);
                set.trial.push(t);
            }
        }
        let cv = trialwise_cv(&set, 5, super::super::lda::LdaKind::Plain).unwrap();
        assert_eq!(cv.trial_metrics.n, 20);
        assert_eq!(cv.window_metrics.n, 60);
        assert_eq!(cv.trial_metrics.accuracy, 1.0);
        let ov = openvibe_cv(&set, 10, super::super::lda::LdaKind::Plain).unwrap();
        assert_eq!(ov.fold_accuracy.len(), 10);
        assert_eq!(ov.mean_accuracy, 1.0);
        assert_eq!(ov.sd_accuracy, 0.0);
    }
}
