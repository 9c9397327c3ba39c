//! Candidates (pipelines × ICA variants) and the CV rule that chooses among them.

use super::*;

/// One candidate's front end: a pipeline with one set of removed ICA components.
pub(super) struct Variant {
    pub(super) pipeline: PipelineKind,
    pub(super) front_end: FrontEndConfig,
    pub(super) lda: LdaSpec,
    pub(super) removed: Vec<usize>,
    /// The artifact rule's proposed removal (kept only if CV agrees).
    pub(super) proposed: bool,
}

/// The front end and LDA of `pipeline` under `config` (every pipeline uses the configured
/// class priors).
pub fn pipeline_front_end(
    pipeline: PipelineKind,
    config: &DecoderConfig,
) -> (FrontEndConfig, LdaSpec) {
    let mut fe = config.front_end.clone();
    let kind = match pipeline {
        PipelineKind::Paper => config.lda,
        PipelineKind::Shrinkage => {
            fe.bands = config.wide_bands.clone();
            LdaKind::LedoitWolf
        }
        PipelineKind::Riemann => {
            fe.bands = config.riemann_bands.clone();
            fe.feature = FeatureKind::Covariance;
            LdaKind::LedoitWolf
        }
    };
    (fe, LdaSpec::new(kind, config.prior))
}

/// Pipelines × ICA variants for `config`: each pipeline's baseline (the operator's components,
/// or none) and, for the log-power pipelines, the rule's proposed removal.
pub(super) fn plan_variants(
    config: &DecoderConfig,
    ica: Option<&IcaReport>,
    warnings: &mut Vec<String>,
) -> Result<Vec<Variant>, TrainError> {
    let pipelines = config.pipeline.pipelines();
    let operator = match (&config.ica.removal, ica) {
        (IcaRemoval::Components(c), Some(_)) => Some(c.clone()),
        _ => None,
    };
    let proposal = ica.and_then(|r| r.proposed);
    let mut variants = Vec::new();
    for &p in &pipelines {
        let (front_end, lda) = pipeline_front_end(p, config);
        let base = operator.clone().unwrap_or_default();
        if p == PipelineKind::Riemann && !base.is_empty() {
            if pipelines.len() == 1 {
                return Err(TrainError::Config {
                    field: "ica.removal".into(),
                    problem: "the riemann pipeline needs all three ICA components (removing one makes every covariance singular): remove none, or use the paper or shrinkage pipeline".into(),
                });
            }
            warnings.push(
                "riemann pipeline not considered: the operator removes ICA components, which makes its covariances singular".into(),
            );
            continue;
        }
        variants.push(Variant {
            pipeline: p,
            front_end: front_end.clone(),
            lda,
            removed: base,
            proposed: false,
        });
        if let (None, Some(c), false) = (&operator, proposal, p == PipelineKind::Riemann) {
            variants.push(Variant {
                pipeline: p,
                front_end,
                lda,
                removed: vec![c],
                proposed: true,
            });
        }
    }
    Ok(variants)
}

/// Applies the rule: honest CV of the whole choice, the final choice on all trials, the report.
pub(super) fn select(
    candidates: &[Candidate<'_>],
    config: &DecoderConfig,
    ica: Option<&IcaReport>,
) -> Result<(SelectionReport, TrialwiseCv, usize), FitError> {
    let k = config.cv.folds;
    let first = candidates
        .first()
        .ok_or_else(|| FitError::Shape("no candidate pipelines".into()))?;
    let labels = first.set.trial_labels();
    let all: Vec<usize> = (0..labels.len()).collect();
    let mut notes = Vec::new();
    // Too few trials for inner folds: the preferred pipeline's baseline, stated.
    let fallback = candidates.len() > 1 && inner_folds_everywhere(&labels, k).is_none();
    let candidates: &[Candidate<'_>] = if fallback {
        notes.push(format!(
            "too few trials for nested cross-validation (every training fold needs ≥ 3 trials of each class): no choice made, {} used as the preferred pipeline without ICA removal",
            first.label()
        ));
        std::slice::from_ref(first)
    } else {
        candidates
    };
    // Scores of every fixed candidate on all trials, and the final choice.
    let mut scores = Vec::with_capacity(candidates.len());
    for c in candidates {
        scores.push(candidate_score(c, &all, &labels, k)?);
    }
    let pick = if candidates.len() > 1 {
        choose(candidates, &scores)
    } else {
        0
    };
    // Honest figures: per pipeline (ICA decision inside the folds), and of the whole choice.
    let mut pipelines = Vec::new();
    let mut seen: Vec<PipelineKind> = Vec::new();
    for c in candidates {
        if seen.contains(&c.pipeline) {
            continue;
        }
        seen.push(c.pipeline);
        let own: Vec<Candidate<'_>> = candidates
            .iter()
            .filter(|o| o.pipeline == c.pipeline)
            .cloned()
            .collect();
        let (cv, _) = nested_cv(&own, k)?;
        pipelines.push(PipelineReport {
            pipeline: c.pipeline,
            at_chance: pipeline::at_chance(&cv.trial_metrics),
            cv: cv.trial_metrics,
        });
    }
    let (overall, fold_picks) = nested_cv(candidates, k)?;
    let chosen = &candidates[pick];
    // The decision in words.
    let fmt = |i: usize| format!("{} {:.3}", candidates[i].label(), scores[i].0);
    if candidates.len() > 1 {
        let others: Vec<String> = (0..candidates.len())
            .filter(|i| *i != pick)
            .map(fmt)
            .collect();
        notes.push(format!(
            "{}: chose {} (CV balanced accuracy on all calibration trials; {})",
            config.pipeline.name(),
            fmt(pick),
            others.join(", ")
        ));
    }
    if let Some(r) = ica {
        notes.push(match (r.proposed, &config.ica.removal) {
            (_, IcaRemoval::Components(c)) => format!("ICA: the operator removes {c:?}"),
            (None, _) => format!("ICA: no component removed ({})", r.evidence),
            (Some(ic), _) => {
                let removed = chosen.removed.contains(&ic);
                let pair = candidates
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| c.pipeline == chosen.pipeline)
                    .map(|(i, _)| fmt(i))
                    .collect::<Vec<_>>()
                    .join(" vs ");
                if chosen.pipeline == PipelineKind::Riemann {
                    format!(
                        "ICA: component {ic} proposed ({}), not removed: the riemann pipeline keeps all components",
                        r.evidence
                    )
                } else if removed {
                    format!(
                        "ICA: component {ic} removed ({}); removing it did not lower the CV ({pair})",
                        r.evidence
                    )
                } else {
                    format!(
                        "ICA: component {ic} proposed ({}) but kept: removing it lowered the CV ({pair})",
                        r.evidence
                    )
                }
            }
        });
    }
    let report = SelectionReport {
        requested: config.pipeline,
        chosen: chosen.pipeline,
        ica_removed: chosen.removed.clone(),
        candidates: candidates
            .iter()
            .zip(&scores)
            .enumerate()
            .map(|(i, (c, s))| CandidateReport {
                pipeline: c.pipeline,
                ica_removed: c.removed.clone(),
                cv_balanced_accuracy: s.0,
                cv_roc_auc: s.1,
                chosen: i == pick,
            })
            .collect(),
        pipelines,
        fold_choices: fold_picks.iter().map(|i| candidates[*i].label()).collect(),
        reason: notes.join("; "),
    };
    Ok((report, overall, pick))
}

/// Inner folds available in every outer training fold (`None` when one has too few trials).
pub(super) fn inner_folds_everywhere(labels: &[bool], k: usize) -> Option<usize> {
    let outer = stratified_folds(labels, k.clamp(2, labels.len().max(2)));
    let mut least = usize::MAX;
    for f in 0..k {
        let train: Vec<bool> = labels
            .iter()
            .zip(&outer)
            .filter(|(_, o)| **o != f)
            .map(|(l, _)| *l)
            .collect();
        least = least.min(inner_folds(&train, k)?);
    }
    inner_folds(labels, k).map(|k_all| k_all.min(least))
}
