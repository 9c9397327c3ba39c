//! `softbci evaluate`: offline training and cross-validation of the decoder over EDF/EDF+ recordings.

use std::path::PathBuf;

/// Arguments of `softbci evaluate`.
#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// Subject folders holding EDF/EDF+ recordings.
    #[arg(value_name = "DIR", required = true)]
    pub dirs: Vec<PathBuf>,
}

/// Runs the evaluation.
///
/// # Errors
/// Always, until the decoder lands.
pub fn run(_args: EvaluateArgs) -> anyhow::Result<()> {
    anyhow::bail!("softbci evaluate is not available yet")
}
