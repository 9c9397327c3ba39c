//! The text table of `softbci evaluate`.

use softbci_core::decode::{PipelineChoice, PipelineKind};

use super::{AcrossRuns, EvaluationOutput, SubjectResult};

/// The per-subject table with the mean row: every pipeline's honest balanced accuracy side by
/// side, the automatic choice, and the headline figure of `--pipeline`.
pub fn table(out: &EvaluationOutput) -> String {
    let folds = out.config.cv.folds;
    let mut s = format!(
        "trial-wise stratified {folds}-fold CV, balanced accuracy per pipeline (ICA decision inside the folds); \
         auto = nested CV of the per-subject choice, chosen = its pick on all trials; * = not above the 95 % chance bound\n\
         {:<12} {:<8} {:>7} {:>6} {:>7} {:>9} {:>8} {:>7} {:>9} {:>8} {:>8} {:>8} {:>9} {:>5}\n",
        "subject",
        "clf",
        "trials",
        "mains",
        "paper",
        "shrinkage",
        "riemann",
        "auto",
        "chosen",
        "chance95",
        "acc",
        "bal.acc",
        "OpenViBE",
        "ICA-"
    );
    let ba = |r: &SubjectResult, p: PipelineKind| {
        r.pipelines.iter().find(|x| x.pipeline == p).map_or_else(
            || "–".into(),
            |x| {
                format!(
                    "{:.3}{}",
                    x.cv.balanced_accuracy,
                    if x.at_chance { "*" } else { " " }
                )
            },
        )
    };
    for r in &out.subjects {
        let ica = if r.ica_removed.is_empty() {
            "none".to_string()
        } else {
            r.ica_removed
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("+")
        };
        let mains = r
            .report
            .config
            .front_end
            .notch_hz
            .map_or_else(|| "off".into(), |f| format!("{f}"));
        s += &format!(
            "{:<12} {:<8} {:>7} {:>6} {:>7} {:>9} {:>8} {:>7.3} {:>9} {:>8.3} {:>8.3} {:>7.3}{} {:>9.3} {:>5}\n",
            r.subject,
            r.classifier,
            format!("{}/{}", r.n_negative, r.n_positive),
            mains,
            ba(r, PipelineKind::Paper),
            ba(r, PipelineKind::Shrinkage),
            ba(r, PipelineKind::Riemann),
            r.auto_balanced_accuracy,
            r.chosen_pipeline.name(),
            r.chance_balanced_upper_95,
            r.accuracy,
            r.balanced_accuracy,
            if r.at_chance { "*" } else { " " },
            r.openvibe_cv_accuracy,
            ica
        );
    }
    let mean = |name: PipelineChoice| {
        out.mean_balanced_accuracy_by_pipeline
            .iter()
            .find(|(n, _)| *n == name)
            .map_or_else(|| "–".into(), |(_, v)| format!("{v:.3} "))
    };
    s += &format!(
        "{:<12} {:<8} {:>7} {:>6} {:>7} {:>9} {:>8} {:>7} {:>9} {:>8} {:>8.3} {:>7.3}\n",
        "mean",
        "",
        "",
        "",
        mean(PipelineChoice::Paper),
        mean(PipelineChoice::Shrinkage),
        mean(PipelineChoice::Riemann),
        mean(PipelineChoice::Auto),
        "",
        "",
        out.mean_accuracy,
        out.mean_balanced_accuracy
    );
    s += &format!(
        "headline (acc, bal.acc): --pipeline {}, class priors {}\n",
        out.pipeline.name(),
        out.config.prior.name()
    );
    let ar: Vec<(&SubjectResult, &AcrossRuns)> = out
        .subjects
        .iter()
        .filter_map(|r| r.across_runs.as_ref().map(|a| (r, a)))
        .collect();
    if !ar.is_empty() {
        s += &format!(
            "\nacross runs: trained on the earlier runs, tested on the last (balanced accuracy of its trials); \
             pseudo-online: its labels every {:.0} ms, share correct in imagery / rest periods, flips/s, \
             attractor drift toward the intended direction (0.2 mm per label)\n\
             {:<12} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8} {:>12} {:>12}\n",
            ar[0].1.online.label_period_secs * 1e3,
            "subject",
            "pipeline",
            "fixed",
            "adapted",
            "img.ok",
            "rest.ok",
            "flips/s",
            "img mm/s",
            "rest mm/s"
        );
        let n = ar.len() as f64;
        let mut sums = [0.0; 7];
        for (r, a) in &ar {
            let v = [
                a.trials.fixed.balanced_accuracy,
                a.trials.adapted.balanced_accuracy,
                a.online.imagery_period_accuracy,
                a.online.rest_period_accuracy,
                a.online.flips_per_sec,
                a.online.imagery_drift_mm_per_s,
                a.online.rest_drift_mm_per_s,
            ];
            for (s, x) in sums.iter_mut().zip(v) {
                *s += x / n;
            }
            s += &format!(
                "{:<12} {:>9} {:>7.3} {:>8.3} {:>8.3} {:>8.3} {:>8.2} {:>12.2} {:>12.2}\n",
                r.subject,
                a.pipeline.name(),
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                v[5],
                v[6]
            );
        }
        s += &format!(
            "{:<12} {:>9} {:>7.3} {:>8.3} {:>8.3} {:>8.3} {:>8.2} {:>12.2} {:>12.2}\n",
            "mean", "", sums[0], sums[1], sums[2], sums[3], sums[4], sums[5], sums[6]
        );
    }
    s
}
