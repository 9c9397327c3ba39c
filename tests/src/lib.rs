//! Helpers for softbci's end-to-end tests (`tests/e2e.rs`): start the console on a loopback
//! port, find the shared reference data, drive a real browser.

use std::path::PathBuf;

/// The project's shared folder (`../shared` beside the project root), or `SOFTBCI_SHARED_DIR`.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("SOFTBCI_SHARED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}
