"""Python reference recipe for `softbci evaluate` on PhysioNet S001 (right fist imagery vs rest).

Independent of the Rust code (MNE reads the EDF files, scipy filters, scikit-learn classifies):
FC3−CP3, FCz−CPz, FC4−CP4 → resample_poly 160 → 125 Hz → causal 50 Hz iirnotch (Q 30) → causal
4th-order Butterworth 8–15 and 15–42 Hz (sosfilt) → one 2 s window 0.5–2.5 s after each T0/T2
onset → ln(mean power) per band and derivation → LDA → trial-wise StratifiedKFold(5), no
shuffle (the same folds as the Rust code). "aligned" shifts each band's window by that band's
group delay at its geometric centre (what softbci's band alignment does); "zero-phase" uses
sosfiltfilt/filtfilt, which no online decoder can do, for comparison.

    python3 scripts/golden/reference_recipe.py [PHYSIONET_S001_DIR]

Compare with:

    softbci evaluate --derivation FC3-CP3,FCz-CPz,FC4-CP4 --rate 125 --classes T0=rest,T2=imagery \
        --runs R04,R08,R12 --window 0.5,2.5 ../shared/data/eeg/physionet-eegmmidb/S001
"""
import pathlib
import sys

import mne
import numpy as np
import scipy.signal as ss
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.metrics import accuracy_score, balanced_accuracy_score
from sklearn.model_selection import StratifiedKFold, cross_val_predict

ROOT = pathlib.Path(__file__).resolve().parents[2]
DEFAULT = ROOT.parent / "shared" / "data" / "eeg" / "physionet-eegmmidb" / "S001"
PAIRS = [("Fc3.", "Cp3."), ("Fcz.", "Cpz."), ("Fc4.", "Cp4.")]
BANDS = [(8.0, 15.0), (15.0, 42.0)]
FS = 125.0


def group_delay_secs(lo, hi):
    sos = ss.butter(4, [lo, hi], "bandpass", fs=FS, output="sos")
    b, a = ss.sos2tf(sos)
    return ss.group_delay((b, a), w=[np.sqrt(lo * hi)], fs=FS)[1][0] / FS


def features(folder, align, zero_phase, win=(0.5, 2.5)):
    X, y = [], []
    taus = [group_delay_secs(*b) if align else 0.0 for b in BANDS]
    for run in ("R04", "R08", "R12"):
        raw = mne.io.read_raw_edf(folder / f"S001{run}.edf", preload=True, verbose="ERROR")
        d = raw.get_data(picks=[c for p in PAIRS for c in p]) * 1e6
        x = ss.resample_poly(np.stack([d[2 * i] - d[2 * i + 1] for i in range(3)]), 25, 32, axis=1)
        b, a = ss.iirnotch(50.0, 30.0, FS)
        x = ss.filtfilt(b, a, x, axis=1) if zero_phase else ss.lfilter(b, a, x, axis=1)
        filtered = []
        for lo, hi in BANDS:
            sos = ss.butter(4, [lo, hi], "bandpass", fs=FS, output="sos")
            filtered.append(ss.sosfiltfilt(sos, x, axis=1) if zero_phase else ss.sosfilt(sos, x, axis=1))
        n = int(round((win[1] - win[0]) * FS))
        for ann in raw.annotations:
            if ann["description"] not in ("T0", "T2"):
                continue
            start = int(np.ceil((ann["onset"] + win[0]) * FS - 1e-9))
            f = []
            for tau, band in zip(taus, filtered):
                s = start + int(round(tau * FS))
                if s + n > band.shape[1]:
                    f = None
                    break
                f += list(np.log((band[:, s:s + n] ** 2).mean(axis=1)))
            if f is not None:
                X.append(f)
                y.append(int(ann["description"] == "T2"))
    return np.array(X), np.array(y)


def score(X, y, shrinkage=None):
    lda = LinearDiscriminantAnalysis(solver="lsqr", shrinkage=shrinkage) if shrinkage else LinearDiscriminantAnalysis()
    pred = cross_val_predict(lda, X, y, cv=StratifiedKFold(5))
    return accuracy_score(y, pred), balanced_accuracy_score(y, pred)


def main():
    folder = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    print(f"{'variant':<42} {'trials':>7} {'acc':>6} {'bal.acc':>8}")
    for name, kw, shrink in [
        ("causal, bands aligned (softbci default)", dict(align=True, zero_phase=False), None),
        ("causal, not aligned (softbci --no-align)", dict(align=False, zero_phase=False), None),
        ("causal, aligned, Ledoit-Wolf LDA", dict(align=True, zero_phase=False), "auto"),
        ("zero-phase filtfilt (offline only)", dict(align=False, zero_phase=True), None),
    ]:
        X, y = features(folder, **kw)
        acc, bacc = score(X, y, shrink)
        print(f"{name:<42} {len(y):>3}/{int(y.sum()):<3} {acc:>6.3f} {bacc:>8.3f}")


if __name__ == "__main__":
    main()
