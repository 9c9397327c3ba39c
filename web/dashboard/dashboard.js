// The experimenter's dashboard. Read-only views come from the /ws stream; every action is a REST
// call with the operator token, and every refusal is shown next to the control that caused it,
// in the server's own words (a 409 while a session runs, a 422 naming the bad value).
//
// Forms are filled from the state in force once (and on "Load current"), never while the
// operator types: the 50 Hz stream would otherwise overwrite what is being edited.

import { openStream } from "/js/socket.js";
import { ApiError, checkToken, get, post, put, setToken, token } from "/js/api.js";
import { el, byId, fmt, pct } from "/js/dom.js";
import { estop as sendEstop } from "/js/estop.js";
import { SESSION_KINDS, MARKER } from "/js/protocol.js";
import { TimePlot } from "./plots.js";
import { renderReport } from "./report.js";
import { initStudy } from "./study.js";

// --- messages -------------------------------------------------------------------------------

/** Shows `text` in the message line `id` (`kind`: ok | error | info). */
function say(id, text, kind = "info") {
  const m = byId(id);
  m.textContent = text;
  m.className = `msg ${kind}`;
}

/** Runs one REST action, reporting success or the server's refusal in message line `id`. */
async function act(id, fn, okText) {
  try {
    const r = await fn();
    if (okText) say(id, typeof okText === "function" ? okText(r) : okText, "ok");
    return r;
  } catch (e) {
    if (e instanceof ApiError) {
      const hint = e.status === 401 ? " — log in with the operator token (top right)." : "";
      say(id, e.describe() + hint, "error");
    } else {
      say(id, String(e), "error");
    }
    return undefined;
  }
}

// --- login ----------------------------------------------------------------------------------

function showLogin() {
  const inside = Boolean(token());
  byId("login-state").textContent = inside ? "operator logged in" : "not logged in";
  byId("login-state").className = inside ? "ok" : "dim";
  byId("token").classList.toggle("hidden", inside);
  byId("login-btn").classList.toggle("hidden", inside);
  byId("logout-btn").classList.toggle("hidden", !inside);
}

byId("login").addEventListener("submit", async (e) => {
  e.preventDefault();
  const candidate = byId("token").value.trim();
  if (!candidate) return say("login-msg", "enter the token printed when the console started", "error");
  try {
    if (await checkToken(candidate)) {
      setToken(candidate);
      byId("token").value = "";
      say("login-msg", "", "info");
    } else {
      say("login-msg", "wrong token", "error");
    }
  } catch (err) {
    say("login-msg", err.describe?.() ?? String(err), "error");
  }
  showLogin();
});
byId("logout-btn").addEventListener("click", () => { setToken(""); showLogin(); });
showLogin();

// --- safety ---------------------------------------------------------------------------------

// Needs no token: stopping is always possible, logged in or not (resume needs the token).
function estop() {
  act("safety-msg", sendEstop, "E-stopped");
}
byId("estop").addEventListener("click", estop);
byId("resume").addEventListener("click", () => act("safety-msg", () => post("/api/resume"), "resumed"));
// Esc stops from anywhere on the page, even while typing in a field.
window.addEventListener("keydown", (e) => {
  if (e.key === "Escape") {
    e.preventDefault();
    estop();
  }
}, true);

// --- sessions -------------------------------------------------------------------------------

const kindSelect = byId("session-kind");
for (const [k, name] of Object.entries(SESSION_KINDS)) kindSelect.append(el("option", { value: k, text: name }));

function showSessionOptions() {
  const k = kindSelect.value;
  const tags = [k, k.endsWith("_calibration") ? "calibration" : ""];
  for (const l of document.querySelectorAll("#session-form [data-for]")) {
    l.classList.toggle("hidden", !l.dataset.for.split(" ").some((t) => tags.includes(t)));
  }
}
kindSelect.addEventListener("change", showSessionOptions);
showSessionOptions();

/** Reads a number field: undefined when empty (the server's default applies). */
function num(id) {
  const v = byId(id).value.trim();
  return v === "" ? undefined : Number(v);
}

byId("session-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const kind = kindSelect.value;
  /** @type {import("/js/protocol.js").StartSessionRequest} */
  const body = { kind };
  const visible = (id) => !byId(id).closest("label").classList.contains("hidden");
  if (visible("opt-trials") && num("opt-trials") !== undefined) body.trials_per_class = num("opt-trials");
  if (visible("opt-seed") && num("opt-seed") !== undefined) body.seed = num("opt-seed");
  if (visible("opt-setpoints") && byId("opt-setpoints").value) body.setpoints = byId("opt-setpoints").value;
  if (visible("opt-step") && num("opt-step") !== undefined) body.step_secs = num("opt-step");
  if (visible("opt-duration") && num("opt-duration") !== undefined) body.duration_secs = num("opt-duration");
  if (byId("opt-note").value.trim()) body.note = byId("opt-note").value.trim();
  const info = await act("session-msg", () => post("/api/sessions", body),
    (r) => `started ${r.kind.replace(/_/g, " ")}: ${r.folder}`);
  if (info) refreshSessions();
});
byId("session-stop").addEventListener("click", async () => {
  const info = await act("session-msg", () => post("/api/sessions/stop"),
    (r) => `stopped ${r.folder} (${r.status})`);
  if (info) refreshSessions();
});
byId("sessions-refresh").addEventListener("click", () => refreshSessions());

/** Folders ticked for training, by classifier. Survives list refreshes. */
const ticked = { imagery: new Set(), jaw: new Set() };
const classifierOf = (kind) => (kind === "imagery_calibration" ? "imagery" : kind === "jaw_calibration" ? "jaw" : null);

async function refreshSessions() {
  const list = await act("session-msg", () => get("/api/sessions"));
  if (!Array.isArray(list)) return;
  const table = byId("sessions");
  table.replaceChildren(
    el("tr", {}, ["train", "folder", "kind", "status", "started (UTC)", "length", "cues", "note", "report"].map((h) => el("th", { text: h }))),
    ...list.map((s) => {
      const c = classifierOf(s.kind);
      const box = c ? el("input", { type: "checkbox", "data-folder": s.folder, "data-classifier": c,
        checked: ticked[c].has(s.folder), disabled: s.status === "recording",
        onchange: (ev) => { ev.target.checked ? ticked[c].add(s.folder) : ticked[c].delete(s.folder); showSelection(); } }) : null;
      const cues = Object.entries(s.cues ?? {}).map(([k, n]) => `${k} ${n}`).join(", ");
      return el("tr", { "data-folder": s.folder, class: s.status },
        el("td", {}, box), el("td", { text: s.folder }), el("td", { text: s.kind.replace(/_/g, " ") }),
        el("td", { text: s.status }), el("td", { text: s.started_utc.replace("T", " ").replace(/\.\d+Z$|Z$/, "") }),
        el("td", { text: `${fmt(s.duration_secs, 0)} s` }), el("td", { text: cues }), el("td", { text: s.note ?? "" }),
        el("td", {}, el("a", { class: "report-link", href: `/api/sessions/${encodeURIComponent(s.folder)}/report`,
          target: "_blank", rel: "noopener", text: "report" })));
    }));
  // Forget ticks of sessions that disappeared.
  const present = new Set(list.map((s) => s.folder));
  for (const set of Object.values(ticked)) for (const f of [...set]) if (!present.has(f)) set.delete(f);
  showSelection();
}

function showSelection() {
  const parts = [];
  if (ticked.imagery.size) parts.push(`imagery: ${[...ticked.imagery].join(", ")}`);
  if (ticked.jaw.size) parts.push(`jaw: ${[...ticked.jaw].join(", ")}`);
  byId("train-selection").textContent = parts.length ? parts.join(" · ") : "no sessions ticked";
}

// --- training and model ---------------------------------------------------------------------

/** @type {import("/js/protocol.js").TrainingResult|null} */
let training = null;

async function train(icaRemove) {
  /** @type {import("/js/protocol.js").TrainRequest} */
  const body = { imagery: [...ticked.imagery], jaw: [...ticked.jaw], lda: byId("train-lda").value,
    pipeline: byId("train-pipeline").value, mains: byId("train-mains").value,
    prior: byId("train-prior").value };
  if (icaRemove) body.ica_remove = icaRemove;
  if (!body.imagery.length && !body.jaw.length) {
    return say("train-msg", "tick at least one calibration session in the list", "error");
  }
  byId("train").disabled = true;
  say("train-msg", "training…", "info");
  const r = await act("train-msg", () => post("/api/train", body),
    (res) => `trained ${res.training_id}: review the report, then accept or retrain`);
  byId("train").disabled = false;
  if (r) showTraining(r);
}

function showTraining(r) {
  training = r;
  try { sessionStorage.setItem("softbci.training", r.training_id); } catch { /* private mode */ }
  byId("report").replaceChildren(renderReport(r, { onRetrain: (remove) => train(remove) }));
  // A decoder at chance is accepted only after ticking "accept anyway".
  const atChance = [r.report.imagery, r.report.jaw].some((c) => c?.at_chance);
  const anyway = byId("accept-anyway");
  anyway.checked = false;
  byId("accept-anyway-label").hidden = !atChance;
  byId("accept").disabled = atChance;
}

byId("accept-anyway").addEventListener("change", (e) => {
  if (training) byId("accept").disabled = !e.target.checked;
});

byId("train-form").addEventListener("submit", (e) => { e.preventDefault(); train(); });
byId("accept").addEventListener("click", async () => {
  if (!training) return;
  const ok = await act("train-msg", () => post("/api/model/accept", { training_id: training.training_id }),
    `model ${training.training_id} accepted: the decoder uses it from now on`);
  if (ok !== undefined) refreshModel();
});

async function refreshModel() {
  try {
    /** @type {import("/js/protocol.js").ModelInfo|null} */
    const m = await get("/api/model");
    byId("model").textContent = m
      ? `Decoder in use: ${m.source} (imagery ${m.imagery ? pct(m.imagery_cv_accuracy) : "none"}, jaw ${m.jaw ? pct(m.jaw_cv_accuracy) : "none"})`
      : "No decoder in use.";
  } catch (e) {
    byId("model").textContent = `Decoder: ${e.describe?.() ?? e}`;
  }
}

// A reload keeps the report under review.
(async () => {
  let id = null;
  try { id = sessionStorage.getItem("softbci.training"); } catch { /* private mode */ }
  if (!id) return;
  try { showTraining(await get(`/api/train/${encodeURIComponent(id)}`)); } catch { /* gone after a restart */ }
})();

// --- control: keyboard, goal ----------------------------------------------------------------

byId("keyboard").addEventListener("change", (e) => {
  const on = e.target.checked;
  act("keyboard-msg", () => put("/api/keyboard", { enabled: on }),
    on ? "keyboard mode on: focus the projection page and use the arrow keys (space switches the axis)" : "keyboard mode off");
});
byId("goal-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const goal = [num("goal-x") / 1000, num("goal-y") / 1000];
  act("goal-msg", () => put("/api/setpoint", { goal_m: goal }), "goal set");
});
byId("goal-clear").addEventListener("click", () => act("goal-msg", () => put("/api/setpoint", { goal_m: null }), "goal cleared"));

// --- impedance ------------------------------------------------------------------------------

const impMode = () => document.querySelector("input[name=imp-mode]:checked").value;
function showImpedanceMode() {
  for (const n of document.querySelectorAll("#impedance-form [data-mode]")) {
    n.classList.toggle("hidden", !n.dataset.mode.split(" ").includes(impMode()));
  }
}
for (const r of document.querySelectorAll("input[name=imp-mode]")) r.addEventListener("change", showImpedanceMode);
showImpedanceMode();

function loadImpedance(imp) {
  const { kp_n_per_m: kp, kd_ns_per_m: kd } = imp;
  byId("imp-kp").value = kp[0][0];
  byId("imp-kd").value = kd[0][0];
  [["00", 0, 0], ["01", 0, 1], ["10", 1, 0], ["11", 1, 1]].forEach(([s, i, j]) => {
    byId(`imp-kp${s}`).value = kp[i][j];
    byId(`imp-kd${s}`).value = kd[i][j];
  });
}

byId("impedance-form").addEventListener("submit", (e) => {
  e.preventDefault();
  /** @type {import("/js/protocol.js").ImpedanceRequest} */
  let body;
  const mode = impMode();
  if (mode === "isotropic") {
    body = { mode, kp_n_per_m: num("imp-kp"), kd_ns_per_m: num("imp-kd") };
  } else if (mode === "oriented") {
    body = { mode, k_perp_n_per_m: num("imp-kperp"), k_par_n_per_m: num("imp-kpar"),
      theta_perp_rad: (num("imp-theta") * Math.PI) / 180, kd_ns_per_m: num("imp-kd") };
  } else {
    const m = (p) => [[num(`${p}00`), num(`${p}01`)], [num(`${p}10`), num(`${p}11`)]];
    body = { mode, kp_n_per_m: m("imp-kp"), kd_ns_per_m: m("imp-kd") };
  }
  // An empty field would be sent as null and refused anyway; say which one it is instead.
  const missing = JSON.stringify(body).includes("null");
  if (missing) return say("impedance-msg", "fill in every field of this mode", "error");
  act("impedance-msg", () => put("/api/impedance", body), "impedance applied");
});
byId("impedance-load").addEventListener("click", () => last && loadImpedance(last.impedance));

// --- planner --------------------------------------------------------------------------------

function loadPlanner(p) {
  byId("pl-step").value = p.step_mm;
  byId("pl-dead").value = p.dead_band;
  byId("pl-clamp").checked = p.clamp_to_workspace;
  byId("pl-jaw-window").value = p.jaw_window_labels;
  byId("pl-jaw-ratio").value = p.jaw_ratio;
  byId("pl-jaw-refr").value = p.jaw_refractory_labels;
}
byId("planner-form").addEventListener("submit", (e) => {
  e.preventDefault();
  /** @type {import("/js/protocol.js").PlannerRequest} */
  const body = { clamp_to_workspace: byId("pl-clamp").checked };
  for (const [id, key] of [["pl-step", "step_mm"], ["pl-dead", "dead_band"], ["pl-jaw-window", "jaw_window_labels"],
    ["pl-jaw-ratio", "jaw_ratio"], ["pl-jaw-refr", "jaw_refractory_labels"]]) {
    const v = num(id);
    if (v !== undefined) body[key] = v;
  }
  act("planner-msg", () => put("/api/planner", body), "planner applied");
});
byId("planner-load").addEventListener("click", () => last && loadPlanner(last.planner));

// --- live plots -----------------------------------------------------------------------------

const mm = (v) => (v == null ? null : v * 1000);
const plots = [
  new TimePlot(byId("plot-x"), { unit: "x, mm", series: [
    { name: "end effector", colour: "#ffffff", get: (f) => mm(f.robot?.ee_m[0]) },
    { name: "attractor", colour: "#2ecc71", get: (f) => mm(f.attractor_m[0]) },
    { name: "goal", colour: "#ff4d4d", get: (f) => mm(f.goal_m?.[0]) },
  ] }),
  new TimePlot(byId("plot-y"), { unit: "y, mm", series: [
    { name: "end effector", colour: "#ffffff", get: (f) => mm(f.robot?.ee_m[1]) },
    { name: "attractor", colour: "#2ecc71", get: (f) => mm(f.attractor_m[1]) },
    { name: "goal", colour: "#ff4d4d", get: (f) => mm(f.goal_m?.[1]) },
  ] }),
  new TimePlot(byId("plot-q"), { unit: "q", series: [
    { name: "κb, rad/m", colour: "#5aa9ff", get: (f) => f.q?.[0] },
    { name: "σsh", colour: "#ff9f43", get: (f) => f.q?.[1] },
    { name: "σa", colour: "#c56cf0", get: (f) => f.q?.[2] },
  ] }),
  new TimePlot(byId("plot-phi"), { unit: "φ, rad", series: [
    { name: "φ1 cmd", colour: "#5aa9ff", get: (f) => f.phi_cmd_rad[0] },
    { name: "φ2 cmd", colour: "#ff9f43", get: (f) => f.phi_cmd_rad[1] },
    { name: "φ1 servo", colour: "#2e6fbf", get: (f) => f.phi_present_rad?.[0] },
    { name: "φ2 servo", colour: "#b36b1f", get: (f) => f.phi_present_rad?.[1] },
  ] }),
  new TimePlot(byId("plot-labels"), { unit: "classifiers", yRange: [-0.05, 1.05], series: [
    { name: "P(imagery)", colour: "#ff9f43", get: (f) => f.imagery?.probability },
    { name: "P(clench)", colour: "#ff5f7e", get: (f) => f.jaw?.probability },
    { name: "imagery label", colour: "#ffd24d", style: "dots", get: (f) => (f.imagery ? (f.imagery.positive ? 1 : 0) : null) },
    { name: "clench fraction", colour: "#888", get: (f) => f.clench_fraction },
  ] }),
  new TimePlot(byId("plot-latency"), { unit: "end-to-end latency, ms", series: [
    { name: "p50", colour: "#2ecc71", get: (f) => f.latency.end_to_end.p50_ms },
    { name: "p99", colour: "#ff9f43", get: (f) => f.latency.end_to_end.p99_ms },
  ] }),
];
setInterval(() => { if (!document.hidden) plots.forEach((p) => p.draw()); }, 100);

// --- state → views --------------------------------------------------------------------------

/** @type {import("/js/protocol.js").StateFrame|null} */
let last = null;
let filled = false;

const MODE_TEXT = {
  waiting_for_robot: ["waiting for the robot", "warn"],
  running: ["running", "good"],
  pose_lost: ["pose lost", "bad"],
  e_stopped: ["E-STOPPED", "bad"],
  faulted: ["FAULT", "bad"],
};

function showBanner(f) {
  const [text, cls] = MODE_TEXT[f.mode.kind] ?? [f.mode.kind, "warn"];
  const mode = byId("mode");
  mode.textContent = f.mode.kind === "pose_lost" ? `${text} (${f.mode.safe ? "made safe" : "holding"})`
    : f.mode.kind === "faulted" ? `${text}: ${f.mode.source}: ${f.mode.message}` : text;
  mode.className = `pill ${cls}`;
  document.body.classList.toggle("stopped", f.mode.kind === "e_stopped" || f.mode.kind === "faulted");
  byId("holds").textContent = f.holds.length ? `holding: ${f.holds.map((h) => h.replace("no_", "no ")).join(", ")}` : "";
  byId("holds").className = f.holds.length ? "pill warn" : "";
  const flags = [f.decoding ? "decoder loaded" : "no decoder", f.keyboard ? "keyboard mode" : null,
    `axis ${f.axis}`, f.no_motion ? `no motion: ${f.no_motion.replace(/_/g, " ")}` : null].filter(Boolean);
  byId("flags").textContent = flags.join(" · ");
  const p = f.protocol;
  byId("protocol").textContent = p
    ? `${p.name.replace(/_/g, " ")} ${p.total > 1 ? `${Math.min(p.index + 1, p.total)}/${p.total}` : ""}${p.cue_phase ? ` · ${p.cue_phase}${p.cue_class ? ` ${p.cue_class}` : ""}` : ""}`
    : "no protocol";
  if (f.adl) {
    const a = f.adl;
    byId("protocol").textContent += ` · button ${fmt(a.normal_force_n, 2)} N${a.spraying ? " SPRAYING" : ""}` +
      (a.time_to_first_spray_secs != null ? ` · first spray at ${fmt(a.time_to_first_spray_secs, 1)} s, ${a.sprays}×, ${fmt(a.spray_duration_secs, 1)} s` : "");
  }
  const problems = [];
  if (f.last_control_error) problems.push(`controller: ${f.last_control_error[1]} (t = ${fmt(f.last_control_error[0], 1)} s)`);
  if (f.loop.missed_ticks) problems.push(`${f.loop.missed_ticks} missed ticks`);
  if (f.loop.recorder_dropped) problems.push(`${f.loop.recorder_dropped} recorder messages dropped`);
  byId("problems").textContent = problems.join(" · ");
}

function showSession(f) {
  const s = f.session;
  byId("session-current").textContent = s
    ? `Recording ${s.folder} (${s.kind.replace(/_/g, " ")}), ${s.eeg_samples} EEG samples.`
    : "No session recording.";
}

const LIGHT_RANK = { unknown: 0, good: 1, warn: 2, bad: 3 };
function showQuality(f) {
  const rows = f.quality.map((q, i) => el("tr", {},
    el("td", {}, el("span", { class: `light ${q.status}`, title: q.status })),
    el("td", { text: `derivation ${i + 1}` }), el("td", { text: fmt(q.rms_uv, 1) }), el("td", { text: fmt(q.line_ratio, 3) }),
    el("td", { text: fmt(q.emg_uv, 1) }),
    el("td", { text: [q.flat ? "FLAT" : null, q.railing ? "RAILING" : null].filter(Boolean).join(" ") || "ok" })));
  byId("quality").replaceChildren(
    el("tr", {}, ["", "derivation", "RMS, µV", "line ratio", "EMG, µV", "channel"].map((h) => el("th", { text: h }))), ...rows);
  const worst = f.quality.reduce((w, q) => (LIGHT_RANK[q.status] > LIGHT_RANK[w] ? q.status : w), "unknown");
  byId("quality-light").className = `light ${worst}`;
}

function showControl(f) {
  byId("keyboard").checked = f.keyboard;
  byId("goal-current").textContent = f.goal_m
    ? `goal (${fmt(f.goal_m[0] * 1000, 1)}, ${fmt(f.goal_m[1] * 1000, 1)}) mm`
    : "no goal (free control)";
  const m = (a) => `[[${a[0].map((v) => fmt(v, 1)).join(", ")}], [${a[1].map((v) => fmt(v, 1)).join(", ")}]]`;
  byId("impedance-current").textContent = `in force: Kp ${m(f.impedance.kp_n_per_m)} N/m, Kd ${m(f.impedance.kd_ns_per_m)} N·s/m`;
  const l = f.loop, lat = f.latency.end_to_end;
  const rt = l.realtime;
  byId("rt-light").className = `light ${rt.fifo ? "good" : rt.requested ? "bad" : "warn"}`;
  byId("rt-text").textContent = rt.fifo
    ? `real-time scheduling in force: SCHED_FIFO ${rt.priority}${rt.memory_locked ? ", memory locked" : ""}` +
      (rt.cpus.length ? `, CPU ${rt.cpus.join(",")}` : "") + (rt.note ? ` (${rt.note})` : "")
    : rt.requested
      ? `real-time scheduling NOT in force: ${rt.note}`
      : "real-time scheduling off (server.realtime = false)";
  byId("loop").textContent = `loop ${fmt(l.rate_hz, 0)} Hz · ${l.ticks} ticks · missed ${l.missed_ticks} · jitter p99 ${fmt(l.jitter_p99_ms)} ms ` +
    `(max ${fmt(l.jitter_max_ms)}) · compute p99 ${fmt(l.compute_p99_ms)} ms · labels ${f.labels} · rejected ${f.rejected}` +
    ` · latency to servo p50 ${fmt(lat.p50_ms, 1)} / p99 ${fmt(lat.p99_ms, 1)} ms (n ${lat.count})` +
    ` · label steps ${l.label_steps}` +
    (f.last_rejection ? ` · last rejection: ${f.last_rejection[1]}` : "");
}

// --- stiffness presets and contact ---------------------------------------------------------

/** @type {import("/js/protocol.js").PresetsMsg|null} */
let presets = null;
const PRESET_FIELDS = [
  ["name", "name", "text"],
  ["k⊥, N/m", "k_perp_n_per_m", "number"],
  ["k∥, N/m", "k_par_n_per_m", "number"],
  ["θ⊥, deg", "theta_perp_rad", "number"],
  ["kd, N·s/m", "kd_ns_per_m", "number"],
];

function presetRow(p, inCycle) {
  const cells = PRESET_FIELDS.map(([, key, type]) => {
    const v = key === "theta_perp_rad" ? fmt((p[key] * 180) / Math.PI, 2) : p[key];
    return el("td", {}, [el("input", { type, step: "any", value: String(v), "data-key": key })]);
  });
  const cycle = el("input", { type: "checkbox", "data-key": "cycle" });
  cycle.checked = inCycle;
  return el("tr", {}, [...cells, el("td", {}, [cycle])]);
}

function showPresetList(msg) {
  presets = msg;
  byId("preset-buttons").replaceChildren(...msg.presets.map((p) => {
    const b = el("button", { type: "button", text: p.name });
    b.addEventListener("click", () =>
      act("presets-msg", () => post("/api/presets/select", { name: p.name }), `switching to ${p.name}`));
    return b;
  }));
  byId("presets-table").replaceChildren(
    el("tr", {}, [...PRESET_FIELDS.map(([h]) => el("th", { text: h })), el("th", { text: "clench cycle" })]),
    ...msg.presets.map((p) => presetRow(p, msg.cycle.includes(p.name))));
  byId("presets-lock").checked = msg.locked;
  byId("contact-on").checked = msg.contact.enabled;
  byId("contact-orient").checked = msg.contact.orient_stiffness;
}

async function loadPresets() {
  const r = await act("presets-msg", () => get("/api/presets"));
  if (r) showPresetList(r);
}

byId("presets-load").addEventListener("click", loadPresets);
byId("presets-add").addEventListener("click", () => byId("presets-table").append(
  presetRow({ name: "new", k_perp_n_per_m: 300, k_par_n_per_m: 300, theta_perp_rad: 0, kd_ns_per_m: 1.5 }, false)));
byId("presets-save").addEventListener("click", async () => {
  const rows = [...byId("presets-table").querySelectorAll("tr")].slice(1);
  const list = rows.map((tr) => {
    const p = {};
    for (const i of tr.querySelectorAll("input")) {
      const key = i.getAttribute("data-key");
      if (key === "cycle") p.cycle = i.checked;
      else if (key === "name") p.name = i.value.trim();
      else p[key] = key === "theta_perp_rad" ? (Number(i.value) * Math.PI) / 180 : Number(i.value);
    }
    return p;
  });
  const body = {
    presets: list.map(({ cycle, ...p }) => p),
    cycle: list.filter((p) => p.cycle).map((p) => p.name),
  };
  const r = await act("presets-msg", () => put("/api/presets", body), "presets saved");
  if (r) showPresetList(r);
});
byId("presets-lock").addEventListener("change", async (e) => {
  const locked = /** @type {HTMLInputElement} */ (e.target).checked;
  const r = await act("presets-msg", () => put("/api/presets/lock", { locked }), locked ? "presets locked" : "presets unlocked");
  if (r) showPresetList(r);
});
for (const id of ["contact-on", "contact-orient"]) {
  byId(id).addEventListener("change", async () => {
    const body = {
      enabled: byId("contact-on").checked,
      orient_stiffness: byId("contact-orient").checked,
      min_force_n: presets?.contact.min_force_n ?? 0.4,
    };
    const r = await act("presets-msg", () => put("/api/contact", body), "contact settings applied");
    if (r) showPresetList(r);
  });
}

function showPresets(f) {
  const p = f.presets;
  if (!p) return;
  const moving = p.transition != null ? ` (moving, ${pct(p.transition)})` : "";
  byId("presets-current").textContent =
    `active: ${p.active ?? "none (gains set directly)"}${moving}${p.locked ? " · locked" : ""}` +
    ` · sustained clench ${pct(p.sustained_clench_fraction)} of the window`;
  const c = f.contact;
  byId("contact-current").textContent = !c
    ? "contact estimation off"
    : c.in_contact
      ? `in contact: ${fmt(c.force_magnitude_n, 2)} N along ${fmt(((c.normal_rad ?? 0) * 180) / Math.PI, 1)}°`
      : `no contact (${fmt(c.force_magnitude_n, 2)} N)`;
}

// DOM text is refreshed at 10 Hz (plenty for reading); plots take every snapshot.
let domDue = 0;
/** The recording session of the previous snapshot (undefined before the first). */
let sessionFolder;
function onSnapshot(f) {
  last = f;
  // The list follows the recorder: the snapshot names no session only once its manifest is
  // written, whereas the protocol_ended marker can arrive before that.
  const folder = f.session?.folder ?? null;
  if (sessionFolder !== undefined && folder !== sessionFolder) refreshSessions();
  sessionFolder = folder;
  plots.forEach((p) => p.push(f));
  if (!filled) {
    loadImpedance(f.impedance);
    loadPlanner(f.planner);
    loadPresets();
    filled = true;
  }
  const now = performance.now();
  if (now < domDue) return;
  domDue = now + 100;
  showBanner(f);
  showSession(f);
  showQuality(f);
  showControl(f);
  showPresets(f);
}

function onMarker(m) {
  if (m.kind === MARKER.PROTOCOL_STARTED || m.kind === MARKER.PROTOCOL_ENDED) { refreshSessions(); study.refresh(); }
  if (m.kind === MARKER.DECODER) refreshModel();
}

const study = initStudy({ act, say, showTraining, refreshSessions, refreshModel });

openStream({
  snapshot: onSnapshot,
  marker: onMarker,
  connection(up) {
    const c = byId("conn");
    c.textContent = up ? "live" : "offline — reconnecting";
    c.className = `pill ${up ? "good" : "bad"}`;
    if (up) { refreshSessions(); refreshModel(); study.refresh(); }
  },
});

// --- test hook ------------------------------------------------------------------------------

window.softbciDashboard = {
  /** The newest snapshot received. */
  get last() { return last; },
  /** The training under review. */
  get training() { return training; },
  /** The study as the study panel shows it. */
  get study() { return study.study; },
};
