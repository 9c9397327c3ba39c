//! Conformance against the reference vectors of the original implementation
//! (`shared/reference/`, format and tolerances in its README).
//!
//! The directory is `$SOFTBCI_REFERENCE_DIR` (a relative path is taken from the workspace root),
//! else `reference/` in `$SOFTBCI_SHARED_DIR`, else `../shared/reference` from the workspace root. Every `*.json` file is read and recognised
//! by its structure, every case in it is checked, whatever the number or names of the cases;
//! an unrecognised file fails the test. Prints `reference: <N> cases checked from <dir>`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "reference/closed_loop.rs"]
mod closed_loop;
#[path = "reference/controller.rs"]
mod controller;
#[path = "reference/edge.rs"]
mod edge;
#[path = "reference/model.rs"]
mod model;
#[path = "reference/steady.rs"]
mod steady;
#[path = "support/reference.rs"]
mod support;

use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::Value;

use closed_loop::check_closed_loop;
use controller::check_controller_evals;
use edge::check_edge_cases;
use model::check_random_configs;
use steady::{check_steady_state, check_targets};
use support::*;

#[test]
fn reference_vectors() {
    let dir = reference_dir();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot read reference directory {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    let mut ck = Checker::default();
    for path in &files {
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(path).unwrap();
        let doc: Value = serde_json::from_str(&text).unwrap();
        match classify(&doc) {
            Kind::RandomConfigs => check_random_configs(&mut ck, &name, &doc),
            Kind::EdgeCases => check_edge_cases(&mut ck, &name, &doc),
            Kind::ControllerEvals => check_controller_evals(&mut ck, &name, &doc),
            Kind::ClosedLoop => check_closed_loop(&mut ck, &name, &doc),
            Kind::SteadyState => check_steady_state(&mut ck, &name, &doc),
            Kind::Targets => check_targets(&mut ck, &name, &doc),
            Kind::Timing => {}
            Kind::Unknown => ck
                .failures
                .push(format!("{name}: unrecognised reference file")),
        }
    }
    eprintln!("worst error / tolerance per quantity:");
    for (what, (ratio, ctx)) in &ck.worst {
        eprintln!("  {ratio:9.3e}  {what}  [{ctx}]");
    }
    // Written to the process's stdout directly so it shows even when the harness captures
    // the print! output of passing tests.
    let line = format!(
        "reference: {} cases checked from {}\n",
        ck.cases,
        dir.display()
    );
    std::io::stdout().write_all(line.as_bytes()).unwrap();
    assert!(
        ck.cases > 0,
        "no reference cases found in {}",
        dir.display()
    );
    assert!(
        ck.failures.is_empty(),
        "{} of {} comparisons out of tolerance:\n{}",
        ck.failures.len(),
        ck.comparisons,
        ck.failures.join("\n")
    );
}

#[test]
fn reference_dir_is_its_variable_else_the_shared_folder_s_else_beside_the_root() {
    // Paths that do not exist, so `canonicalize` leaves them as joined.
    let root = Path::new("/nonexistent-softbci-root/ws");
    let os = |s: &str| Some(std::ffi::OsString::from(s));
    assert_eq!(
        reference_dir_from(root, os("/r/ref"), os("/s/shared")),
        PathBuf::from("/r/ref")
    );
    assert_eq!(
        reference_dir_from(root, os("rel/ref"), None),
        root.join("rel/ref")
    );
    assert_eq!(
        reference_dir_from(root, None, os("/s/shared")),
        PathBuf::from("/s/shared/reference")
    );
    assert_eq!(
        reference_dir_from(root, None, os("../sh")),
        PathBuf::from("../sh/reference")
    );
    assert_eq!(
        reference_dir_from(root, None, None),
        root.join("../shared/reference")
    );
}

enum Kind {
    RandomConfigs,
    ControllerEvals,
    ClosedLoop,
    SteadyState,
    Targets,
    EdgeCases,
    Timing,
    Unknown,
}

fn classify(doc: &Value) -> Kind {
    let first_sample = doc
        .get("samples")
        .and_then(|s| s.as_array())
        .and_then(|a| a.first());
    if let Some(s) = first_sample {
        if s.get("inputs").is_some() && s.get("outputs").is_some() {
            return Kind::ControllerEvals;
        }
        if s.as_object()
            .is_some_and(|o| o.keys().any(|k| k.starts_with("eps=")))
        {
            return Kind::EdgeCases;
        }
        if s.get("M").is_some() || doc.get("constants").is_some() {
            return Kind::RandomConfigs;
        }
    }
    if doc.get("runs").is_some_and(|r| r.is_object()) {
        return Kind::ClosedLoop;
    }
    if doc.get("targets").is_some_and(|t| t.is_array()) {
        return Kind::Targets;
    }
    if doc.as_object().is_some_and(|o| {
        o.values()
            .any(|v| v.get("phi_ss").is_some_and(|p| p.is_array()))
    }) {
        return Kind::SteadyState;
    }
    if doc.get("controller").is_some() && doc.get("simulator").is_some() {
        return Kind::Timing;
    }
    Kind::Unknown
}
