//! Tests that run the real `softbci` binary as a child process (one test binary, one link):
//! `kill -9` during a recording, the command line's security rules, the one-hour soak, the device
//! emulators and a dry run against them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod cli_security;
mod common;
mod emulate;
mod export_bids;
mod kill9;
#[path = "../../../tests/src/ports.rs"]
#[allow(dead_code)] // free_tcp_port: the e2e kit's
mod ports;
mod report;
mod soak;
