// The training report: both cross-validations side by side (the honest trial-wise one and the
// OpenViBE-compatible one the paper's thresholds refer to), the metrics, chance levels,
// confusion matrices, the pipeline choice (every candidate's CV, the decision and why), a
// chance-level flag, ERD/ERS curves and the ICA components with their flags and the proposal.

import { el, fmt, pct } from "/js/dom.js";
import { PAPER_THRESHOLD } from "/js/protocol.js";
import { accuracyBars, svgLinePlot } from "./plots.js";

const CLASS_COLOUR = { rest: "#5aa9ff", imagery: "#ff9f43", relax: "#5aa9ff", clench: "#ff5f7e" };
const CLASS_NAME = { rest: "rest", imagery: "right-hand imagery", relax: "relax", clench: "clench" };

function confusion(m, neg, pos) {
  const c = m.confusion;
  return el("table", { class: "confusion" },
    el("tr", {}, el("th", { text: "truth ↓ / predicted →" }), el("th", { text: CLASS_NAME[neg] }), el("th", { text: CLASS_NAME[pos] })),
    el("tr", {}, el("th", { text: CLASS_NAME[neg] }), el("td", { text: c[0][0] }), el("td", { text: c[0][1] })),
    el("tr", {}, el("th", { text: CLASS_NAME[pos] }), el("td", { text: c[1][0] }), el("td", { text: c[1][1] })));
}

/**
 * @param {"imagery"|"jaw"} which
 * @param {import("/js/protocol.js").ClassifierReport} r
 */
function classifier(which, r) {
  const threshold = PAPER_THRESHOLD[which];
  const ov = r.openvibe_cv;
  const tw = r.trialwise_cv;
  const meets = ov.mean_accuracy >= threshold;
  const row = (name, a, b) => el("tr", {}, el("th", { text: name }), el("td", { text: a }), el("td", { text: b }));
  return el("section", { class: "classifier", "data-classifier": which },
    el("h4", {},
      `${which === "imagery" ? "Imagery" : "Jaw"} classifier: ${CLASS_NAME[r.negative]} vs ${CLASS_NAME[r.positive]} `,
      el("span", { class: meets ? "badge good" : "badge bad",
        text: meets ? `meets the paper's ${pct(threshold, 0)}` : `below the paper's ${pct(threshold, 0)}` }),
      r.at_chance ? el("span", { class: "badge bad at-chance", text: "at chance: would steer at random" }) : null),
    selection(r),
    el("p", { class: "dim" },
      `${r.n_negative_trials} + ${r.n_positive_trials} trials, ${r.n_windows} windows (${r.windows_per_trial} per trial); ` +
      `training accuracy ${pct(r.training_accuracy)} (optimistic).`),
    accuracyBars({
      bars: [
        { name: "OpenViBE-compatible CV", value: ov.mean_accuracy },
        { name: "trial-wise CV (honest)", value: tw.trial_metrics.accuracy },
        { name: "trial-wise balanced acc.", value: tw.trial_metrics.balanced_accuracy },
      ],
      thresholds: [
        { value: PAPER_THRESHOLD.imagery, label: "75 %", active: which === "imagery" },
        { value: PAPER_THRESHOLD.jaw, label: "85 %", active: which === "jaw" },
      ],
      chance: tw.trial_metrics.chance.accuracy_upper_95,
    }),
    el("p", { class: "dim small" },
      "Lines: the paper's acceptance thresholds (75 % imagery, 85 % jaw; the one for this classifier bold); " +
      "dashed: chance level, upper end of its 95 % interval for this many trials."),
    el("table", { class: "metrics" },
      el("tr", {}, el("th"), el("th", { text: `OpenViBE-compatible (${ov.folds} contiguous folds of windows)` }),
        el("th", { text: `trial-wise (${tw.folds} stratified folds of trials)` })),
      row("accuracy", `${pct(ov.mean_accuracy)} ± ${pct(ov.sd_accuracy)}`, pct(tw.trial_metrics.accuracy)),
      row("balanced accuracy", pct(ov.window_metrics.balanced_accuracy), pct(tw.trial_metrics.balanced_accuracy)),
      row("Cohen's kappa", fmt(ov.window_metrics.kappa, 3), fmt(tw.trial_metrics.kappa, 3)),
      row("ROC-AUC", fmt(ov.window_metrics.roc_auc, 3), fmt(tw.trial_metrics.roc_auc, 3)),
      row("chance (accuracy)", `${pct(ov.window_metrics.chance.accuracy)}, 95 % bound ${pct(ov.window_metrics.chance.accuracy_upper_95)}`,
        `${pct(tw.trial_metrics.chance.accuracy)}, 95 % bound ${pct(tw.trial_metrics.chance.accuracy_upper_95)}`),
      row("chance (balanced)", `50 %, 95 % bound ${pct(ov.window_metrics.chance.balanced_accuracy_upper_95)}`,
        `50 %, 95 % bound ${pct(tw.trial_metrics.chance.balanced_accuracy_upper_95)}`),
      row("items", `${ov.window_metrics.n} windows`, `${tw.trial_metrics.n} trials`),
      row("fold accuracies", ov.fold_accuracy.map((a) => pct(a, 0)).join(" "), "")),
    el("div", { class: "row" },
      el("div", {}, el("p", { class: "dim", text: "OpenViBE-compatible CV, windows" }), confusion(ov.window_metrics, r.negative, r.positive)),
      el("div", {}, el("p", { class: "dim", text: "trial-wise CV, trials" }), confusion(tw.trial_metrics, r.negative, r.positive))));
}

const PIPELINE_NAME = { paper: "paper (2 bands, log power, LDA)", shrinkage: "shrinkage (6-band bank, shrinkage LDA)", riemann: "Riemannian (covariances, tangent space, shrinkage LDA)" };

/** The pipeline choice: every pipeline's honest CV, the candidates, the decision and why. */
function selection(r) {
  const s = r.selection;
  if (!s) return null;
  const icLabel = (c) => c.ica_removed.length ? ` − IC ${c.ica_removed.join("+")}` : "";
  return el("div", { class: "selection", "data-chosen": s.chosen },
    el("p", {},
      el("strong", { text: `Pipeline: ${PIPELINE_NAME[s.chosen] ?? s.chosen}` }),
      el("span", { class: "dim", text: ` (asked: ${s.requested}; ICA removed: ${s.ica_removed.length ? s.ica_removed.join(", ") : "none"})` })),
    el("table", { class: "metrics pipelines" },
      el("tr", {}, el("th", { text: "pipeline" }), el("th", { text: "balanced acc. (honest CV, ICA decided inside the folds)" }), el("th", { text: "vs chance" })),
      s.pipelines.map((p) => el("tr", { class: p.pipeline === s.chosen ? "chosen" : "", "data-pipeline": p.pipeline },
        el("td", { text: PIPELINE_NAME[p.pipeline] ?? p.pipeline }), el("td", { text: pct(p.cv.balanced_accuracy) }),
        el("td", { text: p.at_chance ? `at chance (95 % bound ${pct(p.cv.chance.balanced_accuracy_upper_95)})` : "above chance" })))),
    el("table", { class: "metrics candidates" },
      el("tr", {}, el("th", { text: "candidate" }), el("th", { text: "CV balanced acc. (all trials)" }), el("th", { text: "ROC-AUC" }), el("th", { text: "" })),
      s.candidates.map((c) => el("tr", { class: c.chosen ? "chosen" : "" },
        el("td", { text: `${c.pipeline}${icLabel(c)}` }), el("td", { text: pct(c.cv_balanced_accuracy) }),
        el("td", { text: fmt(c.cv_roc_auc, 3) }), el("td", { text: c.chosen ? "chosen" : "" })))),
    el("p", { class: "dim small reason", text: s.reason }),
    s.fold_choices.length ? el("p", { class: "dim small", text: `Choice per outer fold of the honest CV: ${s.fold_choices.join(", ")}.` }) : null);
}

function erds(report) {
  const curves = report.erds ?? [];
  if (!curves.length) return el("p", { class: "dim", text: "No ERD/ERS curves (too few clean trials)." });
  const cfg = report.config?.erds;
  // Small multiples: one plot per (band, derivation), the classes overlaid.
  const groups = new Map();
  for (const c of curves) {
    const key = `${c.band.lo_hz}-${c.band.hi_hz}|${c.channel}`;
    if (!groups.has(key)) groups.set(key, []);
    groups.get(key).push(c);
  }
  const plots = [...groups.values()].map((g) => {
    const c0 = g[0];
    const name = c0.channel_name || `derivation ${c0.channel + 1}`;
    return svgLinePlot({
      width: 300, height: 170,
      title: `${name}, ${c0.band.lo_hz}–${c0.band.hi_hz} Hz`,
      xLabel: "s from cue", yLabel: "%",
      lines: g.map((c) => ({ name: `${CLASS_NAME[c.class]} (${c.series.n_trials})`, colour: CLASS_COLOUR[c.class] ?? "#ccc",
        x: c.series.t_secs, y: c.series.percent })),
      spans: cfg ? [
        { x0: cfg.baseline_start_secs, x1: cfg.baseline_end_secs, fill: "rgba(255,255,255,0.06)" },
        { x0: cfg.task_start_secs, x1: cfg.task_end_secs, fill: "rgba(255,200,0,0.07)" },
      ] : [],
      vlines: [{ x: 0, colour: "#888", dash: "3 3" }],
      hlines: [{ y: 0, colour: "#555" }],
    });
  });
  return el("div", {},
    el("p", { class: "dim small", text: "ERD/ERS in % of the fixation-period baseline (grey band); yellow band: the task interval; dashed: the cue. Negative = desynchronisation." }),
    el("div", { class: "plots" }, plots),
    el("table", { class: "metrics" },
      el("tr", {}, el("th", { text: "class" }), el("th", { text: "derivation" }), el("th", { text: "band" }), el("th", { text: "task ERD/ERS" })),
      curves.map((c) => el("tr", {}, el("td", { text: CLASS_NAME[c.class] }), el("td", { text: c.channel_name || c.channel + 1 }),
        el("td", { text: `${c.band.lo_hz}–${c.band.hi_hz} Hz` }), el("td", { text: `${fmt(c.series.task_percent, 1)} %` })))));
}

function ica(report, onRetrain) {
  const r = report.ica;
  if (!r) return el("p", { class: "dim", text: "ICA off." });
  const boxes = [];
  const table = el("table", { class: "metrics ica" },
    el("tr", {}, el("th", { text: "component" }), el("th", { text: "excess kurtosis" }), el("th", { text: "power < 4 Hz" }),
      el("th", { text: "pattern (per derivation)" }), el("th", { text: "flag" }), el("th", { text: "remove" })),
    r.components.map((c) => {
      const box = el("input", { type: "checkbox", "data-component": c.index, checked: c.removed });
      boxes.push(box);
      return el("tr", { class: c.flag ? "flagged" : "" },
        el("td", { text: c.index }), el("td", { text: fmt(c.excess_kurtosis, 2) }), el("td", { text: pct(c.low_freq_fraction, 0) }),
        el("td", { text: c.pattern.map((v) => fmt(v, 2)).join("  ") }),
        el("td", { text: c.flag ?? "" }), el("td", {}, box));
    }));
  const selected = () => boxes.filter((b) => b.checked).map((b) => Number(b.dataset.component));
  return el("div", {},
    el("p", { class: "dim" }, `FastICA on ${r.fit_samples} samples, ${r.n_iter} iterations, ${r.converged ? "converged" : "NOT converged"}; removed: ${r.removed.length ? r.removed.join(", ") : "none"}.`),
    el("p", { class: "dim ica-proposal" }, r.proposed === null || r.proposed === undefined
      ? `No component proposed for removal: ${r.evidence}.`
      : `Proposed for removal: component ${r.proposed} (${r.evidence}); removed only if that does not lower the cross-validated accuracy (see the classifier's reason).`),
    table,
    el("button", { id: "retrain", type: "button", onclick: () => onRetrain(selected()), text: "Retrain removing the ticked components" }));
}

/**
 * Builds the report view.
 * @param {import("/js/protocol.js").TrainingResult} result
 * @param {{onRetrain: (icaRemove: number[]) => void}} actions
 */
export function renderReport(result, actions) {
  const rep = result.report;
  const atChance = [rep.imagery, rep.jaw].some((c) => c?.at_chance);
  return el("div", { class: "report", "data-training-id": result.training_id },
    el("p", {},
      el("strong", { text: `Training ${result.training_id}: ` }),
      el("span", { id: "report-verdict", class: result.meets_paper_thresholds ? "badge good" : "badge bad",
        text: result.meets_paper_thresholds ? "meets the paper's thresholds" : "does not meet the paper's thresholds" }),
      el("span", { class: "dim", text: " (advisory: you decide)" })),
    atChance ? el("p", { id: "report-at-chance", class: "badge bad",
      text: "A classifier's cross-validated accuracy is at chance: this decoder would steer at random. Tick “accept anyway” to accept it." }) : null,
    (rep.warnings ?? []).length ? el("ul", { class: "warnings" }, rep.warnings.map((w) => el("li", { text: w }))) : null,
    el("table", { class: "metrics" },
      el("tr", {}, el("th", { text: "recording" }), el("th", { text: "duration" }), el("th", { text: "cues" }), el("th", { text: "used" }), el("th", { text: "skipped" })),
      (rep.recordings ?? []).map((r) => el("tr", {}, el("td", { text: r.name }), el("td", { text: `${fmt(r.duration_secs, 1)} s` }),
        el("td", { text: r.n_cues }), el("td", { text: r.n_used }), el("td", { text: r.skipped.join("; ") })))),
    rep.imagery ? classifier("imagery", rep.imagery) : null,
    rep.jaw ? classifier("jaw", rep.jaw) : null,
    el("h4", { text: "ERD/ERS" }), erds(rep),
    el("h4", { text: "ICA components" }), ica(rep, actions.onRetrain));
}
