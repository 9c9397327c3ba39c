//! What the server's unit tests share (compiled for tests only).

use std::ffi::OsString;
use std::path::PathBuf;

#[derive(clap::Parser)]
struct Wrapped<A: clap::Args> {
    #[command(flatten)]
    args: A,
}

/// `words` (program name first) parsed as a subcommand's flattened arguments `A`.
///
/// # Panics
/// When they do not parse (the test's own command line is wrong).
pub fn parse_args<A: clap::Args, W: Into<OsString> + Clone>(
    words: impl IntoIterator<Item = W>,
) -> A {
    use clap::Parser;
    match Wrapped::<A>::try_parse_from(words) {
        Ok(w) => w.args,
        Err(e) => panic!("test command line: {e}"),
    }
}

/// `../shared` beside the project root, or `$SOFTBCI_SHARED_DIR`.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("SOFTBCI_SHARED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}
