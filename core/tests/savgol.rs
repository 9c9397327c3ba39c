//! Conformance of the causal Savitzky–Golay derivative with SciPy (golden values from
//! `scripts/golden/savgol.py`, stored in `tests/data/savgol.json`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use softbci_core::estimate::{SavGolDerivative, savgol_derivative_coefficients};
use softbci_core::nalgebra::SVector;

#[path = "support/golden.rs"]
mod golden;

use golden::vec_f64;

fn golden() -> serde_json::Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/savgol.json"
    ))
    .expect("golden file");
    serde_json::from_str(&text).expect("golden json")
}

#[test]
fn coefficients_match_scipy_savgol_coeffs() {
    let g = golden();
    for case in g["coefficients"].as_array().unwrap() {
        let n = case["window"].as_u64().unwrap() as usize;
        let p = case["polyorder"].as_u64().unwrap() as usize;
        let want = vec_f64(&case["coeffs"]);
        let got = savgol_derivative_coefficients(n, p).unwrap();
        assert_eq!(got.len(), want.len());
        for (k, (a, b)) in got.iter().zip(&want).enumerate() {
            // Tolerance 1e-10 absolute (weights are O(0.01–1)): SciPy solves the unscaled
            // Vandermonde system and loses ~1e-12 at window 31, order 4.
            assert!(
                (a - b).abs() < 1e-10,
                "window {n} order {p} weight {k}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn streaming_derivative_matches_scipy_savgol_filter_on_irregular_samples() {
    let g = golden();
    let tr = &g["trajectory"];
    let t = vec_f64(&tr["t_secs"]);
    let values: Vec<SVector<f64, 3>> = tr["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| SVector::from_column_slice(&vec_f64(row)))
        .collect();
    let mut expected = std::collections::BTreeMap::new();
    for d in tr["derivative"].as_array().unwrap() {
        expected.insert(d["index"].as_u64().unwrap() as usize, vec_f64(&d["value"]));
    }
    let mut sg = SavGolDerivative::<3>::paper().unwrap();
    let mut checked = 0;
    for (i, (ti, xi)) in t.iter().zip(&values).enumerate() {
        let out = sg.push(*ti, xi).unwrap();
        match (out, expected.get(&i)) {
            (None, None) => {}
            (Some(v), Some(want)) => {
                for c in 0..3 {
                    // Relative 1e-8 (or 1e-10 absolute): derivatives are O(0.01–1) per second.
                    let tol = 1e-10 + 1e-8 * want[c].abs();
                    assert!(
                        (v[c] - want[c]).abs() < tol,
                        "index {i} channel {c}: {} vs {}",
                        v[c],
                        want[c]
                    );
                }
                checked += 1;
            }
            (got, want) => panic!("index {i}: got {got:?}, want {want:?}"),
        }
    }
    assert_eq!(checked, expected.len());
    assert!(checked > 90);
}
