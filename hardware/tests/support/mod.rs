//! Rigs shared by the hardware crate's integration tests (each test file takes what it uses).
#![allow(dead_code)]

/// The private network namespace for LSL: the e2e kit's own file, included because the hardware
/// crate cannot depend on the e2e crate (which depends on it).
#[path = "../../../tests/src/netns.rs"]
pub mod netns;
