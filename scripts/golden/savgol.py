"""Golden vectors for core::estimate::SavGolDerivative (causal Savitzky–Golay derivative).

Writes core/tests/data/savgol.json:
  * coefficients: scipy.signal.savgol_coeffs(N, p, deriv=1, delta=1, pos=N-1, use='dot') for
    several (N, p), the paper's (20, 3) among them;
  * a trajectory sampled at an irregular ~200 Hz (seeded jitter) and, for every index once the
    window is full, the derivative the original ROS estimator computes:
    savgol_filter(last N samples, N, 3, deriv=1, delta=mean spacing)[-1], cross-checked against
    the dot product with savgol_coeffs.

Run from the repository root: python3 scripts/golden/savgol.py
(needs numpy and scipy, pinned in scripts/requirements-golden.txt).
"""
import json
import pathlib

import numpy as np
import scipy
from scipy.signal import savgol_coeffs, savgol_filter

OUT = pathlib.Path(__file__).resolve().parents[2] / "core" / "tests" / "data" / "savgol.json"


def main():
    coefficients = []
    for n, p in [(20, 3), (21, 3), (9, 2), (5, 1), (31, 4)]:
        c = savgol_coeffs(n, p, deriv=1, delta=1.0, pos=n - 1, use="dot")
        coefficients.append({"window": n, "polyorder": p, "coeffs": c.tolist()})

    rng = np.random.default_rng(0)
    count = 120
    dt = rng.uniform(0.0045, 0.0055, size=count)
    t = np.cumsum(dt)
    # Three channels shaped like a pose (m, m, rad): smooth motion plus small noise.
    x = np.stack(
        [
            0.02 * np.sin(2 * np.pi * 0.8 * t) + 1e-5 * rng.standard_normal(count),
            0.13 + 0.01 * np.cos(2 * np.pi * 0.5 * t) + 1e-5 * rng.standard_normal(count),
            0.3 * np.sin(2 * np.pi * 0.3 * t + 0.4) + 1e-4 * rng.standard_normal(count),
        ],
        axis=1,
    )
    n, p = 20, 3
    c = savgol_coeffs(n, p, deriv=1, delta=1.0, pos=n - 1, use="dot")
    derivative = []
    for i in range(n - 1, count):
        window_t = t[i - n + 1 : i + 1]
        window_x = x[i - n + 1 : i + 1]
        delta = float(np.mean(np.diff(window_t)))
        by_filter = savgol_filter(window_x, n, p, deriv=1, delta=delta, axis=0)[-1]
        by_dot = c @ window_x / delta
        assert np.allclose(by_filter, by_dot, rtol=1e-9, atol=1e-12), (i, by_filter, by_dot)
        derivative.append({"index": i, "value": by_filter.tolist()})

    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(
        json.dumps(
            {
                "generator": "scripts/golden/savgol.py",
                "numpy": np.__version__,
                "scipy": scipy.__version__,
                "coefficients": coefficients,
                "trajectory": {
                    "window": n,
                    "polyorder": p,
                    "t_secs": t.tolist(),
                    "values": x.tolist(),
                    "derivative": derivative,
                },
            },
            indent=1,
        )
        + "\n"
    )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
