// The study panel: a participant code and a protocol of ordered steps (the configuration's, by
// default the paper's seven), walked through one step at a time — what is done, what runs, what
// is next — with the training's go/no-go shown before the accept step. The server keeps the
// study (it survives a console restart); this panel only shows it and asks for the next step,
// naming it, so a stale page can never run another step than the one it shows.

import { get, post } from "/js/api.js";
import { el, byId } from "/js/dom.js";
import { SESSION_KINDS } from "/js/protocol.js";

const ACTION_TEXT = { train: "Train the decoder", accept: "Accept the decoder" };

/** What a step runs, with its settings. @param {import("/js/protocol.js").StudyStepSpec} s */
function describe(s) {
  const parts = [];
  if (s.trials_per_class != null) parts.push(`${s.trials_per_class} trials per class`);
  if (s.setpoints != null) parts.push(`${s.setpoints} setpoints`);
  if (s.step_secs != null) parts.push(`${s.step_secs} s per setpoint`);
  if (s.duration_secs != null) parts.push(`${s.duration_secs} s limit`);
  if (s.pipeline != null) parts.push(`${s.pipeline} pipeline`);
  if (s.prior != null) parts.push(`${s.prior} class priors`);
  const name = ACTION_TEXT[s.kind] ?? SESSION_KINDS[s.kind] ?? s.kind;
  return parts.length ? `${name} (${parts.join(", ")})` : name;
}

/** Whether two step lists say the same (unset and null settings alike). */
function sameSteps(a, b) {
  const norm = (l) => JSON.stringify((l ?? []).map((st) =>
    Object.fromEntries(Object.entries(st).filter(([, v]) => v != null).sort(([x], [y]) => (x < y ? -1 : 1)))));
  return Array.isArray(a) && norm(a) === norm(b);
}

/**
 * Wires the panel. `deps` are the dashboard's own helpers, so refusals read the same everywhere
 * and the training report appears in the training panel.
 * @param {{act: Function, say: Function, showTraining: Function, refreshSessions: Function,
 *   refreshModel: Function}} deps
 */
export function initStudy({ act, say, showTraining, refreshSessions, refreshModel }) {
  /** @type {import("/js/protocol.js").StudyMsg|null} */
  let study = null;
  let poll = null;
  /** The training id whose report the training panel shows. */
  let shownTraining = null;

  const nextStep = () => (study && study.next != null ? study.steps[study.next] : null);
  /** The nearest train step before step `i`. */
  const trainBefore = (i) => study.steps.slice(0, i).reverse().find((st) => st.spec.kind === "train");

  async function showReport(id) {
    if (!id || id === shownTraining) return;
    try {
      showTraining(await get(`/api/train/${encodeURIComponent(id)}`));
      shownTraining = id;
    } catch { /* gone after a restart: the train step is pending again */ }
  }

  function render() {
    const s = study;
    const next = nextStep();
    byId("study-current").textContent = !s ? "No study yet: type the participant's code and start one."
      : `Study ${s.id}: participant ${s.participant}, protocol ${s.protocol} — ` +
        (s.complete ? "complete" : `${s.steps.filter((st) => st.status === "done" || st.status === "skipped").length}/${s.steps.length} steps done`);
    byId("study-steps").replaceChildren(...(s?.steps ?? []).map((st, i) => {
      const shown = i === s.next && st.status === "pending" ? "next" : st.status;
      const extra = [st.sessions.length ? st.sessions[st.sessions.length - 1] : null,
        st.training_id, st.go ? `go/no-go: ${st.go}` : null,
        st.accepted_anyway ? "accepted anyway" : null,
        st.skip_reason ? `skipped: ${st.skip_reason}` : null, st.note].filter(Boolean).join(" · ");
      return el("li", { "data-step": st.spec.id, "data-status": shown, class: shown },
        el("span", { class: "step-status", text: shown }), ` ${st.spec.id}: ${describe(st.spec)}`,
        extra ? el("small", { class: "dim", text: ` ${extra}` }) : null);
    }));
    // The go/no-go of the training an accept step would use.
    let gate = "";
    let noGo = false;
    if (next?.spec.kind === "accept") {
      const t = trainBefore(s.next);
      if (t?.status === "done") {
        noGo = t.go === "no-go";
        gate = noGo
          ? `no-go: ${t.training_id} has a classifier at chance — tick "accept anyway", or skip the step with a reason`
          : `go: ${t.training_id} is above chance${t.meets_paper_thresholds ? " and meets the paper's thresholds" : " (below the paper's thresholds: the report says by how much)"}`;
        showReport(t.training_id);
      }
    }
    byId("study-gate").textContent = gate;
    byId("study-gate").className = noGo ? "msg error" : gate ? "msg ok" : "dim";
    byId("study-anyway-label").hidden = !noGo;
    if (!noGo) byId("study-anyway").checked = false;
    const running = next?.status === "running";
    const nextBtn = byId("study-next");
    nextBtn.textContent = next ? (running ? `${next.spec.id} is running…` : `Run next step: ${next.spec.id}`) : "Run next step";
    nextBtn.disabled = !next || running || (noGo && !byId("study-anyway").checked);
    byId("study-skip").disabled = !next || running;
    // While a step's session records, follow it until it is done.
    if (running && !poll) poll = setInterval(refresh, 1000);
    if (!running && poll) { clearInterval(poll); poll = null; }
  }

  async function refresh() {
    try {
      const before = nextStep()?.status;
      study = await get("/api/study");
      render();
      if (before === "running" && nextStep()?.status !== "running") refreshSessions();
    } catch (e) {
      say("study-msg", e.describe?.() ?? String(e), "error");
    }
  }

  /** @type {import("/js/protocol.js").StudyProtocolMsg|null} The configured protocol. */
  let configured = null;
  const showProtocol = (p) => {
    byId("study-protocol-name").value = p.name;
    byId("study-protocol").value = JSON.stringify(p.steps.map((st) =>
      Object.fromEntries(Object.entries(st).filter(([, v]) => v != null))), null, 1);
  };
  (async () => {
    try { configured = await get("/api/study/protocol"); showProtocol(configured); } catch { /* offline: shown on retry */ }
  })();
  byId("study-protocol-reset").addEventListener("click", () => configured && showProtocol(configured));

  byId("study-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    /** @type {import("/js/protocol.js").StartStudyRequest} */
    const body = { participant: byId("study-participant").value.trim() };
    // The protocol as edited, sent only when it is not the configured one.
    let steps;
    try {
      steps = JSON.parse(byId("study-protocol").value || "null");
    } catch (err) {
      return say("study-msg", `protocol steps: not JSON (${err.message})`, "error");
    }
    const name = byId("study-protocol-name").value.trim();
    if (configured && !(name === configured.name && sameSteps(steps, configured.steps))) {
      body.protocol = name;
      body.steps = steps;
    }
    const r = await act("study-msg", () => post("/api/study", body),
      (s) => `study ${s.id} started for ${s.participant}`);
    if (r) { study = r; render(); }
  });

  byId("study-anyway").addEventListener("change", render);

  byId("study-next").addEventListener("click", async () => {
    const next = nextStep();
    if (!next) return;
    const body = { step: next.spec.id };
    if (next.spec.kind === "accept") body.accept_anyway = byId("study-anyway").checked;
    byId("study-next").disabled = true;
    if (next.spec.kind === "train") say("study-msg", "training…", "info");
    const r = await act("study-msg", () => post("/api/study/next", body), (s) => {
      const st = s.steps.find((x) => x.spec.id === next.spec.id);
      return st.status === "running" ? `${next.spec.id}: recording ${st.sessions[st.sessions.length - 1]}`
        : `${next.spec.id}: ${st.status}${st.training_id ? ` (${st.training_id})` : ""}`;
    });
    if (r) {
      study = r;
      const st = r.steps.find((x) => x.spec.id === next.spec.id);
      if (next.spec.kind === "train") await showReport(st.training_id);
      if (next.spec.kind === "accept") refreshModel();
      refreshSessions();
    }
    render();
  });

  byId("study-skip").addEventListener("click", async () => {
    const next = nextStep();
    if (!next) return;
    const reason = byId("study-skip-reason").value.trim();
    if (!reason) return say("study-msg", "give a reason to skip (it is recorded with the study)", "error");
    const r = await act("study-msg", () => post("/api/study/skip", { step: next.spec.id, reason }),
      `${next.spec.id} skipped`);
    if (r) { study = r; byId("study-skip-reason").value = ""; render(); }
  });

  return {
    refresh,
    /** The study as last shown (test hook). */
    get study() { return study; },
  };
}
