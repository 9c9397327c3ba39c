//! Helpers for softbci's end-to-end tests (`tests/e2e.rs`): start the console on a loopback
//! port with the simulated robot, find the shared reference data, drive a real browser.

pub mod browser;
pub mod http;
pub mod netns;
pub mod ports;

use std::net::SocketAddr;
use std::path::PathBuf;

use softbci_server::config::Config;
use softbci_server::http::AppState;
use tokio_util::sync::CancellationToken;

/// The operator token the test consoles use.
pub const TOKEN: &str = "e2e-operator-token-0123456789";

/// The project's shared folder (`../shared` beside the project root), or `SOFTBCI_SHARED_DIR`.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("SOFTBCI_SHARED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

static NEXT_RIG: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// A console serving on 127.0.0.1 on a free port.
pub struct Console {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Its state (token, loop handles).
    pub state: AppState,
    /// Its recordings folder (a fresh temporary folder).
    pub recordings: PathBuf,
    shutdown: CancellationToken,
    server: tokio::task::JoinHandle<std::io::Result<()>>,
    loop_thread: Option<std::thread::JoinHandle<()>>,
}

impl Console {
    /// Starts a console with `overlay` TOML layered over the defaults.
    ///
    /// # Panics
    /// If the configuration is invalid or the port cannot be bound (a test failure).
    pub async fn start(overlay: &str) -> Self {
        Self::start_with(overlay, |_| {}).await
    }

    /// Like [`Console::start`], with `adjust` applied to the validated settings (to hand the
    /// console devices that TOML cannot name, e.g. the servo emulator's pty).
    ///
    /// # Panics
    /// If the configuration is invalid or the port cannot be bound (a test failure).
    pub async fn start_with(
        overlay: &str,
        adjust: impl FnOnce(&mut softbci_server::config::Settings),
    ) -> Self {
        let mut settings = Config::from_layers(Some((overlay, "e2e.toml")))
            .expect("e2e config parses")
            .validate()
            .expect("e2e config validates");
        adjust(&mut settings);
        // Every console records into its own fresh folder.
        let recordings = std::env::temp_dir().join(format!(
            "softbci-e2e-{}-{}",
            std::process::id(),
            NEXT_RIG.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&recordings);
        settings.recordings = recordings.clone();
        let shutdown = CancellationToken::new();
        let (live, loop_thread) =
            softbci_server::startup::start(&settings, shutdown.clone()).expect("pipeline starts");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind loopback");
        let addr = listener.local_addr().expect("local addr");
        let state = AppState {
            token: TOKEN.into(),
            live,
            trainings: Default::default(),
            origins: std::sync::Arc::new(settings.origins.clone()),
            studies: softbci_server::study::StudyStore::for_settings(&settings),
        };
        let server = tokio::spawn(softbci_server::http::serve(
            listener,
            state.clone(),
            shutdown.clone(),
        ));
        Self {
            addr,
            state,
            recordings,
            shutdown,
            server,
            loop_thread: Some(loop_thread),
        }
    }

    /// A console with the label-level simulated participant (starts fast: no decoder training).
    pub async fn start_label_level() -> Self {
        Self::start("[sources]\nparticipant = \"label\"\n").await
    }

    /// Stops the server and the control loop.
    ///
    /// # Panics
    /// If either ended with an error.
    pub async fn stop(mut self) {
        self.shutdown.cancel();
        (&mut self.server)
            .await
            .expect("server task")
            .expect("server ran");
        if let Some(t) = self.loop_thread.take() {
            tokio::task::spawn_blocking(move || t.join())
                .await
                .expect("join task")
                .expect("control loop did not panic");
        }
    }
}

pub mod reliability;
pub mod timing;
