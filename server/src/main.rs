//! `softbci`: the console (`serve`, the default) and the offline tools.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use softbci_core::offline::world::ParticipantLevel;
use softbci_server::config::{Config, EegSource, PoseSource, RobotSource, parse_name};
use tokio_util::sync::CancellationToken;
use tracing_subscriber::EnvFilter;

/// softbci: steer a soft robot with motor-imagery EEG.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the console (default): web pages, REST + WebSocket API, the live pipeline.
    Serve(Box<ServeArgs>),
    /// Train and cross-validate the decoder over EDF/EDF+ recordings, one subject per folder.
    Evaluate(Box<softbci_server::evaluate::EvaluateArgs>),
    /// Replay a recorded session through the Engine and compare its labels with the live run.
    Replay(softbci_server::replay::ReplayArgs),
    /// Run the paper's experiments in simulation (setpoint, privileged, adl) or fit the participant.
    Experiment(Box<softbci_server::experiment::ExperimentArgs>),
    /// Emulate a device (Dynamixel servos, OptiTrack NatNet, OpenViBE labels) for a dry run.
    Emulate(softbci_server::emulate::EmulateArgs),
    /// Export recorded sessions (EEG-BIDS).
    Export(softbci_server::export::ExportArgs),
    /// Write a recorded session's report: figures and metrics as self-contained HTML.
    Report(softbci_server::report::ReportArgs),
}

#[derive(Debug, Default, clap::Args)]
struct ServeArgs {
    /// Configuration file layered over the defaults.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Listen address (overrides `server.bind`).
    #[arg(long, value_name = "ADDR")]
    bind: Option<SocketAddr>,
    /// Allow a listen address other than loopback (the operator token then crosses the network).
    #[arg(long)]
    allow_remote: bool,
    /// Recordings folder (overrides `server.recordings`).
    #[arg(long, value_name = "DIR")]
    recordings: Option<PathBuf>,
    /// Simulated participant: `label`, `signal`, `eeg` or `none` (overrides `sources.participant`).
    #[arg(long, value_name = "LEVEL", value_parser = parse_name::<ParticipantLevel>)]
    participant: Option<ParticipantLevel>,
    /// Robot: `sim` or `dynamixel` (overrides `sources.robot`).
    #[arg(long, value_name = "ROBOT", value_parser = parse_name::<RobotSource>)]
    robot: Option<RobotSource>,
    /// Pose source: `sim` or `natnet` (overrides `sources.pose`).
    #[arg(long, value_name = "POSE", value_parser = parse_name::<PoseSource>)]
    pose: Option<PoseSource>,
    /// EEG source: `simulated`, `replay`, `lsl`, `openvibe` or `none` (overrides `sources.eeg`).
    #[arg(long, value_name = "EEG", value_parser = parse_name::<EegSource>)]
    eeg: Option<EegSource>,
    /// With `--participant eeg`: the recording (given `--eeg-dir`, these replace
    /// `[participant.eeg]`).
    #[command(flatten)]
    eeg_source: softbci_server::eeg_input::EegSourceArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let cli = Cli::parse();
    let subscriber = tracing_subscriber::fmt().with_env_filter(filter);
    if matches!(cli.command, Some(Command::Emulate(_))) {
        // An emulator's stdout is the configuration it prints; its log goes to stderr.
        subscriber.with_writer(std::io::stderr).init();
    } else {
        subscriber.init();
    }
    match cli.command.unwrap_or(Command::Serve(Box::default())) {
        Command::Serve(args) => serve(*args).await,
        Command::Evaluate(args) => softbci_server::evaluate::run(*args),
        Command::Replay(args) => softbci_server::replay::run(args),
        Command::Experiment(args) => softbci_server::experiment::run(*args),
        Command::Emulate(args) => {
            let shutdown = CancellationToken::new();
            tokio::spawn(cancel_on_signal(shutdown.clone()));
            softbci_server::emulate::run(args, shutdown).await
        }
        Command::Export(args) => softbci_server::export::run(args),
        Command::Report(args) => softbci_server::report::run(&args),
    }
}

async fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let mut config = Config::load(args.config.as_deref())?;
    if let Some(p) = args.participant {
        config.sources.participant = p;
    }
    if let Some(r) = args.robot {
        config.sources.robot = r;
    }
    if let Some(p) = args.pose {
        config.sources.pose = p;
    }
    if let Some(e) = args.eeg {
        config.sources.eeg = e;
    }
    if args.eeg_source.eeg_dir.is_some() {
        config.participant.eeg = Some(args.eeg_source);
    }
    let mut settings = config.validate()?;
    if let Some(bind) = args.bind {
        settings.bind = bind;
    }
    if let Some(dir) = args.recordings {
        settings.recordings = dir;
    }
    if !settings.bind.ip().is_loopback() {
        if !args.allow_remote {
            anyhow::bail!(
                "refusing to listen on {} (not loopback): pass --allow-remote to expose the console beyond this machine",
                settings.bind
            );
        }
        tracing::warn!(
            bind = %settings.bind,
            "listening beyond loopback: anyone who can reach this address can watch the session, \
             and the operator token travels unencrypted"
        );
    }
    let (token, generated) = softbci_server::token::resolve(settings.token.clone())?;
    let shutdown = CancellationToken::new();
    tokio::spawn(cancel_on_signal(shutdown.clone()));

    let (live, loop_thread) = softbci_server::startup::start(&settings, shutdown.clone())
        .context("starting the pipeline")?;
    let listener = tokio::net::TcpListener::bind(settings.bind)
        .await
        .with_context(|| format!("binding {}", settings.bind))?;
    let addr = listener.local_addr()?;
    // Printed once on the console, never logged.
    if generated {
        println!("operator token (generated; set SOFTBCI_TOKEN to choose one): {token}");
    }
    println!("softbci console:  http://{addr}/");
    println!("  projection:     http://{addr}/projection");
    println!("  dashboard:      http://{addr}/dashboard");
    let state = softbci_server::http::AppState {
        token: token.into(),
        live,
        trainings: Default::default(),
        origins: std::sync::Arc::new(settings.origins.clone()),
        studies: softbci_server::study::StudyStore::for_settings(&settings),
    };
    let served = softbci_server::http::serve(listener, state, shutdown.clone()).await;
    shutdown.cancel();
    tokio::task::spawn_blocking(move || loop_thread.join())
        .await?
        .map_err(|_| anyhow::anyhow!("the control loop panicked"))?;
    served.context("serving HTTP")?;
    tracing::info!("stopped");
    Ok(())
}

async fn cancel_on_signal(shutdown: CancellationToken) {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(term) => term,
                Err(err) => {
                    tracing::error!(error = %err, "cannot listen for SIGTERM");
                    let _ = ctrl_c.await;
                    shutdown.cancel();
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    let _ = ctrl_c.await;
    tracing::info!("shutdown requested");
    shutdown.cancel();
}
