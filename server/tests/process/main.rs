//! Tests that run the real `softbci` binary as a child process (one test binary, one link):
//! `kill -9` during a recording, the command line's security rules, the one-hour soak.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod cli_security;
mod common;
mod kill9;
mod soak;
