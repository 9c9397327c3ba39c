//! The decoding pipelines and the per-participant choice between them by nested
//! cross-validation.
//!
//! | pipeline    | front end                                   | classifier                        |
//! |-------------|---------------------------------------------|-----------------------------------|
//! | `paper` (default) | the configured bands, log mean power  | the configured LDA (plain)        |
//! | `shrinkage` | the wider bank [`DEFAULT_WIDE_BANDS`] (7 bands, 8–42 Hz), log mean power | Ledoit–Wolf shrinkage LDA |
//! | `riemann`   | per band of [`DEFAULT_RIEMANN_BANDS`] (4–8, 8–15, 15–30, 30–42 Hz), the 3×3 covariance | tangent space at the training Riemannian mean, Ledoit–Wolf LDA |
//!
//! **Candidates** are pipelines × ICA variants: without and (for `paper` and `shrinkage`) with
//! the one ICA component the artifact rule proposes. The Riemannian pipeline never removes a
//! component: removing one of three makes every covariance singular.
//!
//! **The rule** ([`choose`]), applied to inner cross-validation scores on training trials only:
//! within a pipeline, the proposed ICA component is removed iff removing it does not lower the
//! balanced accuracy; between pipelines, the best balanced accuracy wins, ties broken by ROC-AUC
//! and then by the order of the candidates (the preferred pipeline first).
//!
//! **Honest figures:** [`nested_cv`] runs the whole rule inside each outer training fold and
//! tests the chosen candidate on the outer test fold, so the reported accuracy includes the
//! choice. The final model applies the rule once on all calibration trials.
//!
//! **Invariant:** deterministic functions of their inputs (folds are scikit-learn's
//! `StratifiedKFold(k, shuffle=False)`).

use super::crossval::{TrialwiseCv, WindowSet, stratified_folds, trial_mean_probability};
use super::lda::{FitError, Lda, LdaSpec};
use super::metrics::{BinaryMetrics, binary_metrics};
use super::riemann::TangentSpace;
use crate::dsp::Band;

/// One decoding pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum PipelineKind {
    /// The paper's: configured bands, log power, configured LDA.
    #[default]
    Paper,
    /// Wider filter bank, log power, Ledoit–Wolf shrinkage LDA.
    Shrinkage,
    /// Per-band covariances, tangent space, Ledoit–Wolf shrinkage LDA.
    Riemann,
}

impl PipelineKind {
    /// Every pipeline, in the order the automatic choice prefers on ties.
    pub const ALL: [Self; 3] = [Self::Riemann, Self::Shrinkage, Self::Paper];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Shrinkage => "shrinkage",
            Self::Riemann => "riemann",
        }
    }
}

impl std::fmt::Display for PipelineKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which pipeline training uses: one, or the automatic per-participant choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum PipelineChoice {
    /// Always the paper's pipeline (default: the Riemannian pipeline scores higher in
    /// trial-wise CV but its label stream leans to rest online and steers worse in closed loop;
    /// see docs/performance.md and docs/results.md §7).
    #[default]
    Paper,
    /// Always the shrinkage pipeline.
    Shrinkage,
    /// Always the Riemannian pipeline (the best trial-wise mean on the development set; see
    /// docs/performance.md).
    Riemann,
    /// Nested cross-validation picks per participant.
    Auto,
}

impl PipelineChoice {
    /// Every choice name, for messages.
    pub const NAMES: &'static str = "paper, shrinkage, riemann or auto";

    /// Parses `paper`, `shrinkage`, `riemann` or `auto`.
    pub fn parse(text: &str) -> Option<Self> {
        match text.trim().to_lowercase().as_str() {
            "paper" => Some(Self::Paper),
            "shrinkage" => Some(Self::Shrinkage),
            "riemann" | "riemannian" => Some(Self::Riemann),
            "auto" => Some(Self::Auto),
            _ => None,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Shrinkage => "shrinkage",
            Self::Riemann => "riemann",
            Self::Auto => "auto",
        }
    }

    /// The pipelines this choice considers, preferred first.
    pub fn pipelines(self) -> Vec<PipelineKind> {
        match self {
            Self::Paper => vec![PipelineKind::Paper],
            Self::Shrinkage => vec![PipelineKind::Shrinkage],
            Self::Riemann => vec![PipelineKind::Riemann],
            Self::Auto => PipelineKind::ALL.to_vec(),
        }
    }
}

impl From<PipelineKind> for PipelineChoice {
    /// Always that pipeline.
    fn from(kind: PipelineKind) -> Self {
        match kind {
            PipelineKind::Paper => Self::Paper,
            PipelineKind::Shrinkage => Self::Shrinkage,
            PipelineKind::Riemann => Self::Riemann,
        }
    }
}

/// The shrinkage pipeline's default filter bank, Hz (chosen on the development set S001 +
/// S007–S014 among the banks docs/performance.md lists).
pub const DEFAULT_WIDE_BANDS: [(f64, f64); 7] = [
    (8.0, 10.0),
    (10.0, 12.0),
    (12.0, 15.0),
    (15.0, 20.0),
    (20.0, 25.0),
    (25.0, 30.0),
    (30.0, 42.0),
];

/// The Riemannian pipeline's default bands, Hz (chosen on the development set S001 +
/// S007–S014 among the sets docs/performance.md lists).
pub const DEFAULT_RIEMANN_BANDS: [(f64, f64); 4] =
    [(4.0, 8.0), (8.0, 15.0), (15.0, 30.0), (30.0, 42.0)];

/// A default bank as [`Band`]s.
pub fn bands(list: &[(f64, f64)]) -> Vec<Band> {
    list.iter().map(|&(lo, hi)| Band::new(lo, hi)).collect()
}

/// A fitted classifier of one pipeline.
#[derive(Debug, Clone, PartialEq)]
pub enum Fitted {
    /// LDA on the features.
    Linear(Lda),
    /// LDA on the tangent vectors of the covariance features.
    Tangent(TangentSpace, Lda),
}

impl Fitted {
    /// Fits on `rows` (features of the pipeline's front end) with boolean labels.
    ///
    /// # Errors
    /// [`FitError`] from the LDA or the tangent-space reference.
    pub fn fit<R: AsRef<[f64]>>(
        pipeline: PipelineKind,
        n_bands: usize,
        rows: &[R],
        positive: &[bool],
        lda: impl Into<LdaSpec>,
    ) -> Result<Self, FitError> {
        let lda = lda.into();
        match pipeline {
            PipelineKind::Paper | PipelineKind::Shrinkage => {
                Ok(Self::Linear(Lda::fit(rows, positive, lda)?))
            }
            PipelineKind::Riemann => {
                let ts = TangentSpace::fit(rows, n_bands)?;
                let mapped: Vec<Vec<f64>> = rows
                    .iter()
                    .map(|r| {
                        let mut v = vec![0.0; r.as_ref().len()];
                        ts.transform(r.as_ref(), &mut v);
                        v
                    })
                    .collect();
                let lda = Lda::fit(&mapped, positive, lda)?;
                Ok(Self::Tangent(ts, lda))
            }
        }
    }

    /// Probability of the positive class for one feature row (allocates for the tangent map:
    /// training and evaluation only; online, the streaming decoder uses its own buffer).
    pub fn probability(&self, row: &[f64]) -> f64 {
        match self {
            Self::Linear(lda) => lda.probability(row),
            Self::Tangent(ts, lda) => {
                let mut v = vec![0.0; row.len()];
                ts.transform(row, &mut v);
                lda.probability(&v)
            }
        }
    }

    /// The parts a model stores.
    pub fn into_parts(self) -> (Lda, Option<TangentSpace>) {
        match self {
            Self::Linear(l) => (l, None),
            Self::Tangent(t, l) => (l, Some(t)),
        }
    }
}

/// One candidate: a pipeline with one ICA variant, and its feature windows.
#[derive(Debug, Clone)]
pub struct Candidate<'a> {
    /// Pipeline.
    pub pipeline: PipelineKind,
    /// ICA components removed in this variant.
    pub removed: Vec<usize>,
    /// Whether this is the artifact rule's proposed removal (decided by CV) rather than the
    /// pipeline's baseline.
    pub proposed_removal: bool,
    /// LDA estimator and priors.
    pub lda: LdaSpec,
    /// Bands of the front end.
    pub n_bands: usize,
    /// Feature windows (every candidate has the same trials, windows and labels).
    pub set: &'a WindowSet,
}

impl Candidate<'_> {
    /// Short name, e.g. `paper` or `paper − IC 1`.
    pub fn label(&self) -> String {
        if self.removed.is_empty() {
            self.pipeline.name().to_string()
        } else {
            let ics: Vec<String> = self.removed.iter().map(ToString::to_string).collect();
            format!("{} − IC {}", self.pipeline.name(), ics.join("+"))
        }
    }
}

/// Cross-validated trial probabilities of one candidate over the trials `trials` (ids into the
/// window set), folds stratified on those trials' labels.
fn cv_trial_probability(
    c: &Candidate<'_>,
    trials: &[usize],
    labels: &[bool],
    k: usize,
) -> Result<Vec<f64>, FitError> {
    let folds = stratified_folds(labels, k);
    let mut slot = vec![usize::MAX; c.set.n_trials()];
    for (i, &t) in trials.iter().enumerate() {
        slot[t] = i;
    }
    let mut sum = vec![0.0; trials.len()];
    let mut count = vec![0usize; trials.len()];
    for f in 0..k {
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for (j, &t) in c.set.trial.iter().enumerate() {
            let s = slot[t];
            if s != usize::MAX && folds[s] != f {
                rows.push(c.set.rows[j].as_slice());
                y.push(c.set.positive[j]);
            }
        }
        if rows.len()
            == c.set
                .trial
                .iter()
                .filter(|t| slot[**t] != usize::MAX)
                .count()
        {
            continue; // empty test fold
        }
        let model = Fitted::fit(c.pipeline, c.n_bands, &rows, &y, c.lda)?;
        for (j, &t) in c.set.trial.iter().enumerate() {
            let s = slot[t];
            if s != usize::MAX && folds[s] == f {
                sum[s] += model.probability(&c.set.rows[j]);
                count[s] += 1;
            }
        }
    }
    Ok(sum
        .iter()
        .zip(&count)
        .map(|(s, n)| if *n > 0 { s / *n as f64 } else { 0.5 })
        .collect())
}

/// Balanced accuracy and ROC-AUC of trial probabilities.
fn score(labels: &[bool], prob: &[f64]) -> (f64, f64) {
    let pred: Vec<bool> = prob.iter().map(|p| *p > 0.5).collect();
    let m = binary_metrics(labels, &pred, prob);
    (m.balanced_accuracy, m.roc_auc.unwrap_or(0.5))
}

/// A fixed candidate's `k`-fold CV `(balanced accuracy, ROC-AUC)` over the trials `trials`.
///
/// # Errors
/// [`FitError`] from a fit.
pub fn candidate_score(
    c: &Candidate<'_>,
    trials: &[usize],
    labels: &[bool],
    k: usize,
) -> Result<(f64, f64), FitError> {
    Ok(score(labels, &cv_trial_probability(c, trials, labels, k)?))
}

/// Applies the rule (module docs) to per-candidate scores `(balanced accuracy, AUC)`; returns the
/// chosen candidate's index.
pub fn choose(candidates: &[Candidate<'_>], scores: &[(f64, f64)]) -> usize {
    // Per pipeline: the baseline, replaced by the proposed removal iff that does not lower the
    // balanced accuracy.
    let mut finalists: Vec<usize> = Vec::new();
    for (i, c) in candidates.iter().enumerate() {
        if c.proposed_removal {
            continue;
        }
        let mut pick = i;
        if let Some(r) = candidates
            .iter()
            .position(|o| o.proposed_removal && o.pipeline == c.pipeline)
            && scores[r].0 >= scores[i].0
        {
            pick = r;
        }
        finalists.push(pick);
    }
    let mut best = finalists.first().copied().unwrap_or(0);
    for &i in finalists.iter().skip(1) {
        let (a, b) = (scores[i], scores[best]);
        if a.0 > b.0 || (a.0 == b.0 && a.1 > b.1) {
            best = i;
        }
    }
    best
}

/// Inner folds for a training subset: `k`, limited by the smaller class; `None` below 3.
pub fn inner_folds(labels: &[bool], k: usize) -> Option<usize> {
    let pos = labels.iter().filter(|p| **p).count();
    let smaller = pos.min(labels.len() - pos);
    let k = k.min(smaller);
    (k >= 3).then_some(k)
}

/// Scores every candidate by `k`-fold CV on the trials `trials` and applies the rule.
///
/// # Errors
/// [`FitError`] from a fit.
pub fn choose_on(
    candidates: &[Candidate<'_>],
    trials: &[usize],
    labels: &[bool],
    k: usize,
) -> Result<(usize, Vec<(f64, f64)>), FitError> {
    if candidates.len() == 1 {
        return Ok((0, Vec::new()));
    }
    let mut scores = Vec::with_capacity(candidates.len());
    for c in candidates {
        scores.push(candidate_score(c, trials, labels, k)?);
    }
    Ok((choose(candidates, &scores), scores))
}

/// The honest cross-validation of "apply the rule, then fit": outer `k`-fold over trials, the
/// rule decided by inner CV on each outer training fold. Also returns the candidate each outer
/// fold chose.
///
/// # Errors
/// [`FitError`] from a fit, or [`FitError::TooFewSamples`] when an outer training fold has too
/// few trials of a class for inner folds (the caller falls back to one candidate).
pub fn nested_cv(
    candidates: &[Candidate<'_>],
    k: usize,
) -> Result<(TrialwiseCv, Vec<usize>), FitError> {
    let Some(first) = candidates.first() else {
        return Err(FitError::Shape("no candidate pipelines".into()));
    };
    let set = first.set;
    let trial_labels = set.trial_labels();
    let n_trials = trial_labels.len();
    let k = k.clamp(2, n_trials.max(2));
    let outer = stratified_folds(&trial_labels, k);
    let mut prob = vec![0.0; set.len()];
    let mut chosen = Vec::with_capacity(k);
    for f in 0..k {
        let train: Vec<usize> = (0..n_trials).filter(|t| outer[*t] != f).collect();
        if train.len() == n_trials {
            continue;
        }
        let labels: Vec<bool> = train.iter().map(|t| trial_labels[*t]).collect();
        let pick = if candidates.len() == 1 {
            0
        } else {
            let Some(k_in) = inner_folds(&labels, k) else {
                let pos = labels.iter().filter(|p| **p).count();
                return Err(FitError::TooFewSamples {
                    negative: labels.len() - pos,
                    positive: pos,
                    needed: 3,
                });
            };
            choose_on(candidates, &train, &labels, k_in)?.0
        };
        chosen.push(pick);
        let c = &candidates[pick];
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for (j, t) in c.set.trial.iter().enumerate() {
            if outer[*t] != f {
                rows.push(c.set.rows[j].as_slice());
                y.push(c.set.positive[j]);
            }
        }
        let model = Fitted::fit(c.pipeline, c.n_bands, &rows, &y, c.lda)?;
        for (j, t) in c.set.trial.iter().enumerate() {
            if outer[*t] == f {
                prob[j] = model.probability(&c.set.rows[j]);
            }
        }
    }
    let trial_probability = trial_mean_probability(&set.trial, &prob, n_trials);
    let trial_pred: Vec<bool> = trial_probability.iter().map(|p| *p > 0.5).collect();
    let window_pred: Vec<bool> = prob.iter().map(|p| *p > 0.5).collect();
    Ok((
        TrialwiseCv {
            folds: k,
            trial_metrics: binary_metrics(&trial_labels, &trial_pred, &trial_probability),
            window_metrics: binary_metrics(&set.positive, &window_pred, &prob),
            trial_probability,
        },
        chosen,
    ))
}

/// One candidate's figures on all calibration trials.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CandidateReport {
    /// Pipeline.
    pub pipeline: PipelineKind,
    /// ICA components removed in this variant.
    pub ica_removed: Vec<usize>,
    /// Trial-wise CV balanced accuracy of this fixed variant (the rule's input on all trials).
    pub cv_balanced_accuracy: f64,
    /// Trial-wise CV ROC-AUC of this fixed variant.
    pub cv_roc_auc: f64,
    /// Whether the final model uses it.
    pub chosen: bool,
}

/// One pipeline's honest figure, its ICA decision made inside the folds.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PipelineReport {
    /// Pipeline.
    pub pipeline: PipelineKind,
    /// Trial-wise CV metrics (nested over the ICA decision when one was proposed).
    pub cv: BinaryMetrics,
    /// Balanced accuracy not above the 95 % chance bound for this many trials.
    pub at_chance: bool,
}

/// How the classifier's pipeline and ICA components were chosen.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SelectionReport {
    /// What was asked for.
    pub requested: PipelineChoice,
    /// The pipeline the model uses.
    pub chosen: PipelineKind,
    /// ICA components the model removes.
    pub ica_removed: Vec<usize>,
    /// Every candidate's CV on all trials (what the final choice looked at).
    pub candidates: Vec<CandidateReport>,
    /// Every pipeline's honest CV, side by side.
    pub pipelines: Vec<PipelineReport>,
    /// Per outer fold of the honest CV, the candidate the rule chose (`paper − IC 1`, …).
    pub fold_choices: Vec<String>,
    /// Why: the decision in words.
    pub reason: String,
}

/// Whether `m` is not above the 95 % chance bound of its trial counts.
pub fn at_chance(m: &BinaryMetrics) -> bool {
    m.balanced_accuracy <= m.chance.balanced_accuracy_upper_95
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set() -> WindowSet {
        WindowSet {
            rows: vec![vec![0.0]; 4],
            positive: vec![false, true, false, true],
            trial: vec![0, 1, 2, 3],
        }
    }

    fn cand(s: &WindowSet, p: PipelineKind, proposed: bool) -> Candidate<'_> {
        Candidate {
            pipeline: p,
            removed: if proposed { vec![1] } else { vec![] },
            proposed_removal: proposed,
            lda: crate::decode::LdaKind::LedoitWolf.into(),
            n_bands: 1,
            set: s,
        }
    }

    #[test]
    fn removal_needs_at_least_equal_accuracy_and_ties_keep_the_preferred_pipeline() {
        let s = set();
        let c = [
            cand(&s, PipelineKind::Riemann, false),
            cand(&s, PipelineKind::Paper, false),
            cand(&s, PipelineKind::Paper, true),
        ];
        // Removal lowers paper's accuracy: kept; riemann wins the tie with paper on AUC.
        assert_eq!(choose(&c, &[(0.7, 0.8), (0.7, 0.7), (0.69, 0.9)]), 0);
        // Removal equal: removed; then better than riemann.
        assert_eq!(choose(&c, &[(0.6, 0.8), (0.7, 0.7), (0.7, 0.6)]), 2);
        // Full tie: the first (preferred) candidate.
        assert_eq!(choose(&c, &[(0.7, 0.7), (0.7, 0.7), (0.6, 0.7)]), 0);
    }

    #[test]
    fn inner_folds_need_three_trials_of_the_smaller_class() {
        assert_eq!(inner_folds(&[true, true, false, false, false], 5), None);
        assert_eq!(
            inner_folds(&[true, true, true, false, false, false, false], 5),
            Some(3)
        );
        assert_eq!(
            inner_folds(
                &[true; 10]
                    .iter()
                    .chain(&[false; 10])
                    .copied()
                    .collect::<Vec<_>>(),
                5
            ),
            Some(5)
        );
    }
}
