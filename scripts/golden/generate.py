"""Regenerate the golden vectors in core/tests/data/golden/ from scipy and scikit-learn.

The Rust conformance tests (core/tests/dsp_golden.rs, core/tests/decode_golden.rs) read the JSON
files this script writes; CI needs no Python for them. Run it only to regenerate:

    python3 -m pip install -r scripts/requirements-golden.txt
    python3 scripts/golden/generate.py

Everything is seeded, so a rerun with the pinned versions rewrites identical files.
"""
import json
import pathlib

import numpy as np
import scipy
import scipy.signal as ss
import scipy.stats as st
import sklearn
from sklearn.decomposition import FastICA
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.covariance import ledoit_wolf_shrinkage
from sklearn.preprocessing import StandardScaler
from sklearn.metrics import (accuracy_score, balanced_accuracy_score, cohen_kappa_score,
                             confusion_matrix, roc_auc_score)
from sklearn.model_selection import StratifiedKFold

OUT = pathlib.Path(__file__).resolve().parents[2] / "core" / "tests" / "data" / "golden"
VERSIONS = {"numpy": np.__version__, "scipy": scipy.__version__, "sklearn": sklearn.__version__}


def dump(name, obj):
    OUT.mkdir(parents=True, exist_ok=True)
    obj = {"generator": "scripts/golden/generate.py", "versions": VERSIONS, **obj}
    (OUT / name).write_text(json.dumps(obj, indent=None, separators=(",", ":")) + "\n")
    print("wrote", OUT / name)


def filters():
    rng = np.random.default_rng(1)
    x = rng.normal(size=600) * 20.0 + 5.0  # offset: exercises the DC response too
    designs = [
        (4, "bandpass", [8.0, 15.0], 125.0),
        (4, "bandpass", [15.0, 42.0], 125.0),
        (4, "bandpass", [7.0, 42.0], 125.0),
        (6, "bandpass", [7.0, 15.0], 125.0),
        (6, "bandpass", [7.0, 42.0], 125.0),
        (4, "bandpass", [1.0, 40.0], 125.0),
        (5, "bandpass", [8.0, 30.0], 160.0),
        (4, "lowpass", 4.0, 125.0),
        (3, "lowpass", 10.0, 100.0),
        (2, "highpass", 1.0, 160.0),
        (5, "highpass", 0.5, 125.0),
    ]
    butter = []
    for order, btype, wn, fs in designs:
        sos = ss.butter(order, wn, btype, fs=fs, output="sos")
        butter.append({"order": order, "btype": btype, "wn": wn, "fs": fs,
                       "sos": sos.tolist(), "y": ss.sosfilt(sos, x).tolist()})
    notch = []
    for f0, q, fs in [(50.0, 30.0, 125.0), (60.0, 30.0, 160.0), (60.0, 30.0, 125.0), (50.0, 10.0, 250.0)]:
        b, a = ss.iirnotch(f0, q, fs)
        notch.append({"f0": f0, "q": q, "fs": fs, "b": b.tolist(), "a": a.tolist(),
                      "y": ss.lfilter(b, a, x).tolist()})
    dump("filters.json", {"x": x.tolist(), "butter": butter, "notch": notch})


def resample():
    rng = np.random.default_rng(2)
    x = rng.normal(size=800) * 10.0 + 3.0
    cases = []
    for up, down in [(25, 32), (1, 2), (125, 128), (5, 4)]:
        cases.append({"up": up, "down": down, "y": ss.resample_poly(x, up, down).tolist()})
    dump("resample.json", {"x": x.tolist(), "cases": cases})


def ica():
    rng = np.random.default_rng(3)
    n = 2000
    t = np.arange(n) / 125.0
    s1 = np.sin(2 * np.pi * 1.3 * t)                       # sub-Gaussian
    s2 = np.sign(np.sin(2 * np.pi * 0.7 * t + 0.3)) * 0.8  # square wave
    s3 = rng.laplace(size=n)                               # super-Gaussian
    S = np.c_[s1, s2, s3]
    A = np.array([[1.0, 0.5, 0.2], [0.4, 1.2, -0.3], [-0.6, 0.3, 0.9]])
    X = S @ A.T + np.array([3.0, -2.0, 1.0])
    est = FastICA(n_components=3, whiten="unit-variance", random_state=0, max_iter=2000, tol=1e-12)
    est.fit(X)
    w_init = np.random.RandomState(0).normal(size=(3, 3))
    dump("ica.json", {"x": X.tolist(), "tol": 1e-12, "max_iter": 2000, "w_init": w_init.tolist(),
                      "components": est.components_.tolist(), "mixing": est.mixing_.tolist(),
                      "mean": est.mean_.tolist(), "n_iter": int(est.n_iter_)})


def lda():
    rng = np.random.default_rng(4)
    d = 6
    L = rng.normal(size=(d, d)) * 0.4 + np.eye(d)
    cov = L @ L.T
    n0, n1 = 120, 80
    mu0 = np.zeros(d)
    mu1 = rng.normal(size=d) * 0.8
    X = np.r_[rng.multivariate_normal(mu0, cov, n0), rng.multivariate_normal(mu1, cov, n1)] + 2.0
    y = np.r_[np.zeros(n0, int), np.ones(n1, int)]
    perm = rng.permutation(n0 + n1)
    X, y = X[perm], y[perm]
    Xt = np.r_[rng.multivariate_normal(mu0, cov, 60), rng.multivariate_normal(mu1, cov, 40)] + 2.0
    cases = []
    # The *_balanced cases: priors ½ each (softbci's `ClassPrior::Balanced`) on the 120/80 classes.
    for name, kw in [("plain", dict(solver="lsqr")), ("ledoit_wolf", dict(solver="lsqr", shrinkage="auto")),
                     ("plain_balanced", dict(solver="lsqr", priors=[0.5, 0.5])),
                     ("ledoit_wolf_balanced", dict(solver="lsqr", shrinkage="auto", priors=[0.5, 0.5]))]:
        m = LinearDiscriminantAnalysis(**kw).fit(X, y)
        cases.append({"kind": name, "coef": m.coef_[0].tolist(), "intercept": float(m.intercept_[0]),
                      "predict": m.predict(Xt).tolist(), "proba": m.predict_proba(Xt)[:, 1].tolist()})
    svd = LinearDiscriminantAnalysis().fit(X, y)
    # Ledoit–Wolf shrinkage of each standardised class (what `shrinkage='auto'` uses).
    lw = [float(ledoit_wolf_shrinkage(StandardScaler().fit_transform(X[y == k]))) for k in (0, 1)]
    dump("lda.json", {"x": X.tolist(), "y": y.tolist(), "x_test": Xt.tolist(), "cases": cases,
                      "svd_predict": svd.predict(Xt).tolist(), "lw_shrinkage_per_class": lw})


def metrics():
    rng = np.random.default_rng(5)
    n = 67
    y = (rng.uniform(size=n) < 0.33).astype(int)
    score = np.round(np.clip(0.5 + 0.3 * (y - 0.4) + rng.normal(size=n) * 0.25, 0, 1), 1)  # ties
    pred = (score > 0.5).astype(int)
    cm = confusion_matrix(y, pred, labels=[0, 1])
    binom = []
    for nn, p in [(67, 0.5), (67, 45 / 67), (45, 0.5), (10, 0.5), (200, 0.5), (1000, 0.5), (9, 0.7), (1, 0.5)]:
        binom.append({"n": nn, "p": p, "ppf95": float(st.binom.ppf(0.95, nn, p))})
    y_folds = np.r_[np.zeros(45, int), np.ones(22, int)][rng.permutation(67)]
    folds = np.zeros(67, int)
    for i, (_, test) in enumerate(StratifiedKFold(5).split(np.zeros(67), y_folds)):
        folds[test] = i
    dump("metrics.json", {"y_true": y.tolist(), "score": score.tolist(), "y_pred": pred.tolist(),
                          "accuracy": accuracy_score(y, pred),
                          "balanced_accuracy": balanced_accuracy_score(y, pred),
                          "kappa": cohen_kappa_score(y, pred), "roc_auc": roc_auc_score(y, score),
                          "confusion": cm.tolist(), "binom": binom,
                          "stratified_y": y_folds.tolist(), "stratified_fold_of": folds.tolist()})


if __name__ == "__main__":
    filters()
    resample()
    ica()
    lda()
    metrics()
