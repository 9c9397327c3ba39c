#!/usr/bin/env python3
"""Decoding -> control across people: the real-EEG participant on every development subject.

For each subject folder (S001, S007-S014 of ../shared/data/eeg/physionet-eegmmidb by default) it
runs

    softbci experiment setpoint --participant eeg --eeg-dir DIR --eeg-train-runs R04,R08 \
        --eeg-play-runs R12 --seeds 0..10 --no-clamp --no-figures --out OUT/eeg-SUBJECT

then the label-level participant at the accuracies that subject's decoder reached during the task
(imagery and jaw balanced accuracy: the label-level classifiers are right with the same
probability whatever the class, so the balanced accuracy is the figure that matches; independent
errors):

    softbci experiment setpoint --participant label --imagery-accuracy A --jaw-accuracy J \
        --seeds 0..10 --no-clamp --no-figures --out OUT/label-SUBJECT

then the same with the imagery errors as bursty as the real ones (`--imagery-correlation` = the
measured lag-1 correlation of the errors), and a label-level curve over imagery accuracy
(jaw 0.95). It writes the table (Markdown, stdout),
every number (docs/figures/eeg_participant.json) and the scatter figure
(docs/figures/eeg_participant_scatter.png). Needs matplotlib (3.x) and a built `softbci`
(`--bin`, default target/release/softbci).

    python3 scripts/eeg_participant_results.py --bin /path/to/softbci
"""

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SUBJECTS = ["S001", "S007", "S008", "S009", "S010", "S011", "S012", "S013", "S014"]
CURVE = [0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9]


def run(binary, args, out):
    # The original's planner (no workspace clamp), as the paper's run and docs/results.md §1-§6.
    cmd = [binary, "experiment", "setpoint", *args, "--no-clamp", "--no-figures", "--out", out]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, "report.json")) as f:
        return json.load(f)


def agg(report, key):
    s = report["aggregate"].get(key)
    return (s["mean"], s["sd"]) if s else (None, None)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target/release/softbci"))
    ap.add_argument(
        "--data",
        default=os.path.join(ROOT, "..", "shared", "data", "eeg", "physionet-eegmmidb"),
    )
    ap.add_argument("--seeds", default="0..10")
    ap.add_argument("--out", default="/tmp/softbci-eeg-results")
    ap.add_argument("--subjects", default=",".join(SUBJECTS))
    ap.add_argument("--plot-only", action="store_true",
                    help="redraw the figure from docs/figures/eeg_participant.json")
    a = ap.parse_args()
    figs = os.path.join(ROOT, "docs", "figures")
    if a.plot_only:
        with open(os.path.join(figs, "eeg_participant.json")) as fh:
            d = json.load(fh)
        plot(d["subjects"], d["label_curve"], figs)
        return
    seeds = ["--seeds", a.seeds]
    rows = []
    for s in a.subjects.split(","):
        eeg = run(
            a.bin,
            [
                "--participant", "eeg",
                "--eeg-dir", os.path.join(a.data, s),
                "--eeg-train-runs", "R04,R08",
                "--eeg-play-runs", "R12",
                *seeds,
            ],
            os.path.join(a.out, f"eeg-{s}"),
        )
        e = eeg["settings"]["eeg"]
        img_acc, _ = agg(eeg, "online_imagery_accuracy")
        img_ba, _ = agg(eeg, "online_imagery_balanced_accuracy")
        jaw_ba, _ = agg(eeg, "online_jaw_balanced_accuracy")
        rho, _ = agg(eeg, "online_imagery_error_correlation")
        # No balanced accuracy when the participant never played one of the classes during the
        # task (e.g. imagery all along, never getting there): no label-level twin to match.
        none = {"aggregate": {}}
        label = none if img_ba is None or jaw_ba is None else run(
            a.bin,
            [
                "--participant", "label",
                "--imagery-accuracy", f"{img_ba:.4f}",
                "--jaw-accuracy", f"{jaw_ba:.4f}",
                *seeds,
            ],
            os.path.join(a.out, f"label-{s}"),
        )
        bursty = none if img_ba is None or jaw_ba is None or rho is None else run(
            a.bin,
            [
                "--participant", "label",
                "--imagery-accuracy", f"{img_ba:.4f}",
                "--imagery-correlation", f"{max(rho, 0.0):.4f}",
                "--jaw-accuracy", f"{jaw_ba:.4f}",
                *seeds,
            ],
            os.path.join(a.out, f"bursty-{s}"),
        )
        row = {
            "subject": s,
            "cv_balanced_accuracy_trials": e["imagery_cv_balanced_accuracy_trials"],
            "cv_balanced_accuracy_windows": e["imagery_cv_balanced_accuracy_windows"],
            "online_imagery_accuracy": img_acc,
            "online_imagery_balanced_accuracy": img_ba,
            "online_jaw_balanced_accuracy": jaw_ba,
            "eeg_success_rate": agg(eeg, "success_rate"),
            "eeg_response_time_secs": agg(eeg, "mean_response_time_secs"),
            "eeg_axis_switches": agg(eeg, "axis_switches")[0],
            "imagery_reuse": agg(eeg, "imagery_reuse_factor")[0],
            "rest_reuse": agg(eeg, "rest_reuse_factor")[0],
            "label_success_rate": agg(label, "success_rate"),
            "label_response_time_secs": agg(label, "mean_response_time_secs"),
            "online_imagery_error_correlation": rho,
            "bursty_success_rate": agg(bursty, "success_rate"),
            "bursty_response_time_secs": agg(bursty, "mean_response_time_secs"),
        }
        rows.append(row)
        print(f"{s}: done", file=sys.stderr)
    curve = []
    for acc in CURVE:
        r = run(
            a.bin,
            ["--participant", "label", "--imagery-accuracy", str(acc), "--jaw-accuracy", "0.95",
             *seeds],
            os.path.join(a.out, f"curve-{acc}"),
        )
        curve.append({
            "imagery_accuracy": acc,
            "success_rate": agg(r, "success_rate"),
            "response_time_secs": agg(r, "mean_response_time_secs"),
        })

    def f(v, d=3, scale=1.0):
        return "–" if v is None else f"{v * scale:.{d}f}"

    print("| subject | CV bal. acc. (trials) | online imagery acc. | online imagery bal. acc. "
          "| online jaw bal. acc. | error lag-1 corr. "
          "| real EEG: success [%] | real EEG: response [s] "
          "| label, same acc., indep.: success [%] | response [s] "
          "| label, same acc. and corr.: success [%] | response [s] | imagery reuse |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in sorted(rows, key=lambda r: (r["online_imagery_balanced_accuracy"] or 0.0,
                                         r["subject"])):
        es, ess = r["eeg_success_rate"]
        et, ets = r["eeg_response_time_secs"]
        ls, lss = r["label_success_rate"]
        lt, lts = r["label_response_time_secs"]
        bs, bss = r["bursty_success_rate"]
        bt, bts = r["bursty_response_time_secs"]
        print(
            f"| {r['subject']} | {f(r['cv_balanced_accuracy_trials'])} "
            f"| {f(r['online_imagery_accuracy'])} | {f(r['online_imagery_balanced_accuracy'])} "
            f"| {f(r['online_jaw_balanced_accuracy'])} "
            f"| {f(r['online_imagery_error_correlation'], 2)} "
            f"| {f(es, 1, 100)} ± {f(ess, 1, 100)} | {f(et, 1)} ± {f(ets, 1)} "
            f"| {f(ls, 1, 100)} ± {f(lss, 1, 100)} | {f(lt, 1)} ± {f(lts, 1)} "
            f"| {f(bs, 1, 100)} ± {f(bss, 1, 100)} | {f(bt, 1)} ± {f(bts, 1)} "
            f"| {f(r['imagery_reuse'], 1)}× |"
        )
    print("\n| label level, imagery accuracy | success [%] | response [s] |")
    print("| --- | --- | --- |")
    for c in curve:
        print(f"| {c['imagery_accuracy']:.2f} | {f(c['success_rate'][0], 1, 100)} ± "
              f"{f(c['success_rate'][1], 1, 100)} | {f(c['response_time_secs'][0], 1)} ± "
              f"{f(c['response_time_secs'][1], 1)} |")
    with open(os.path.join(figs, "eeg_participant.json"), "w") as fh:
        json.dump({"seeds": a.seeds, "subjects": rows, "label_curve": curve}, fh, indent=1)
        fh.write("\n")

    plot(rows, curve, figs)

def plot(rows, curve, figs):
    """Success and response time against the decoder's calibration CV (real EEG) and against the
    label-level participant's accuracy (its curve)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, key, lkey, scale, ylabel, paper in [
        (ax1, "eeg_success_rate", "success_rate", 100, "setpoints reached [%]", 66.7),
        (ax2, "eeg_response_time_secs", "response_time_secs", 1, "mean response time [s]", 21.5),
    ]:
        pts = [(r["cv_balanced_accuracy_trials"], r[key][0] * scale, r[key][1] * scale,
                r["subject"]) for r in rows if r[key][0] is not None]
        ax.errorbar([p[0] for p in pts], [p[1] for p in pts], yerr=[p[2] for p in pts],
                    fmt="o", color="C0", capsize=3,
                    label="real-EEG participant: x = decoder CV (training runs)")
        for x, y, _, name in pts:
            ax.annotate(name, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
        cv = [(c["imagery_accuracy"], c[lkey][0] * scale) for c in curve if c[lkey][0] is not None]
        ax.plot([k[0] for k in cv], [k[1] for k in cv], "-s", color="C1", ms=3,
                label="label level: x = imagery accuracy (independent errors, jaw 0.95)")
        ax.axhline(paper, color="C3", ls="--", lw=1, label="paper (one run)")
        ax.set_xlabel("imagery accuracy (balanced)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    ax1.legend(fontsize=7, loc="center left")
    fig.suptitle("540 s setpoint run (paper sequence, no clamp), 10 seeds per point")
    fig.tight_layout()
    fig.savefig(os.path.join(figs, "eeg_participant_scatter.png"), dpi=100)


if __name__ == "__main__":
    main()
