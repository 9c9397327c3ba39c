//! EEG faults on the live path: an LSL EEG outlet (the pure-Rust `labstream`, inside a private
//! network namespace) feeds the console's LSL inlet; the Engine decodes it with a trained
//! decoder in free control. A stall, a NaN burst and a short gap must hold the attractor, say
//! why in the state the dashboard shows, and let control resume when good data returns; the
//! recording marks the gaps and holds.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU32, Ordering};
use std::time::{Duration, Instant};

use labstream::{Format, Outlet, StreamInfo};
use softbci_core::engine::HoldKind;
use softbci_core::sim::participant::{Intent, SignalConfig, SignalParticipant};
use softbci_e2e::Console;
use softbci_e2e::reliability::{in_private_netns, operator, state_json};
use softbci_server::live::Request;
use softbci_server::wire::StateFrame;

const RATE_HZ: f64 = 125.0;
const STREAM: &str = "softbci-e2e-eeg";
const T: Duration = Duration::from_secs(10);

const NORMAL: u8 = 0;
const STALL: u8 = 1;
const NAN: u8 = 2;

/// The amplifier's electrodes: the console takes the bipolar derivations FC3−CP3, FCz−CPz and
/// FC4−CP4 (`[sources] derivations`) by label.
const ELECTRODES: [&str; 6] = ["FC3", "CP3", "FCz", "CPz", "FC4", "CP4"];

/// A 6-electrode, 125 Hz float32 EEG outlet that pushes in real time from its own thread.
struct Amplifier {
    mode: Arc<AtomicU8>,
    skip: Arc<AtomicU32>,
    stop: Arc<AtomicU8>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Amplifier {
    fn start() -> Self {
        let info = StreamInfo::builder(STREAM, "EEG", Format::Float32)
            .rate(RATE_HZ)
            .channel_labels(ELECTRODES)
            .source_id("softbci-e2e-eeg-1")
            .build()
            .unwrap();
        let outlet = Outlet::new(info).unwrap();
        let mode = Arc::new(AtomicU8::new(NORMAL));
        let skip = Arc::new(AtomicU32::new(0));
        let stop = Arc::new(AtomicU8::new(0));
        let (m, sk, st) = (mode.clone(), skip.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("fake-amplifier".into())
            .spawn(move || {
                // EEG as the demo decoder was calibrated on: the signal-level participant,
                // alternating 2 s of right-hand imagery and rest (white noise would read as a
                // jaw clench and never move the attractor). Each derivation is an electrode
                // over a zero reference.
                let mut participant = SignalParticipant::new(SignalConfig::default(), 5);
                let t0 = labstream::clock();
                let started = Instant::now();
                let mut next = 0u64;
                let mut chunk = Vec::new();
                while st.load(Ordering::Relaxed) == 0 {
                    std::thread::sleep(Duration::from_millis(40));
                    let due = (started.elapsed().as_secs_f64() * RATE_HZ) as u64;
                    next += u64::from(sk.swap(0, Ordering::Relaxed));
                    if due <= next {
                        continue;
                    }
                    match m.load(Ordering::Relaxed) {
                        // The amplifier delivers nothing; those samples are lost for good.
                        STALL => next = due,
                        mode => {
                            chunk.clear();
                            for k in next..due {
                                participant.set_intent(if (k / 250) % 2 == 0 {
                                    Intent::Imagery
                                } else {
                                    Intent::Rest
                                });
                                let d = participant.sample();
                                for v in [d[0], 0.0, d[1], 0.0, d[2], 0.0] {
                                    chunk.push(if mode == NAN { f32::NAN } else { v as f32 });
                                }
                            }
                            let end = t0 + (due - 1) as f64 / RATE_HZ;
                            outlet.push_chunk(&chunk, end).unwrap();
                            next = due;
                        }
                    }
                }
            })
            .unwrap();
        Self {
            mode,
            skip,
            stop,
            thread: Some(thread),
        }
    }

    fn set(&self, mode: u8) {
        self.mode.store(mode, Ordering::Relaxed);
    }

    /// Loses `n` samples once (a gap in the timestamps; the stream goes on).
    fn drop_samples(&self, n: u32) {
        self.skip.store(n, Ordering::Relaxed);
    }
}

impl Drop for Amplifier {
    fn drop(&mut self) {
        self.stop.store(1, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn holds(f: &StateFrame) -> Vec<String> {
    let mut h: Vec<String> = f.holds.iter().map(|k| k.as_str().to_owned()).collect();
    h.sort();
    h
}

/// While the attractor is held it must not move: sampled for `d`.
async fn attractor_still(rig: &Console, d: Duration) -> [f64; 2] {
    let a = rig.frame().attractor_m;
    let end = Instant::now() + d;
    while Instant::now() < end {
        assert_eq!(
            rig.frame().attractor_m,
            a,
            "the attractor moved during a hold"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    a
}

/// Control runs: labels arrive, no hold, and the attractor moves.
async fn wait_control(rig: &Console, what: &str) -> Duration {
    let t0 = Instant::now();
    let labels = rig.frame().labels;
    let a = rig.frame().attractor_m;
    rig.wait_for(T, what, |f| {
        f.holds.is_empty() && f.labels >= labels + 5 && f.attractor_m != a
    })
    .await;
    t0.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn eeg_stall_nan_burst_and_gap_hold_the_attractor_and_control_resumes() {
    if !in_private_netns(
        "faults_eeg::eeg_stall_nan_burst_and_gap_hold_the_attractor_and_control_resumes",
    ) {
        return;
    }
    let amp = Amplifier::start();
    let mut settings = None;
    let rig = Console::start_with(
        &format!("[sources]\neeg = \"lsl\"\n[eeg.lsl]\nname = \"{STREAM}\"\n"),
        |s| settings = Some(s.clone()),
    )
    .await;
    let settings = settings.unwrap();
    // A decoder, as the dashboard's calibration would give (the demo decoder's simulated
    // calibration), loaded into the running console.
    let t_train = Instant::now();
    let model = tokio::task::spawn_blocking(move || {
        softbci_server::startup::demo_decoder(&settings).unwrap()
    })
    .await
    .unwrap();
    let (reply, rx) = tokio::sync::oneshot::channel();
    rig.state
        .live
        .requests
        .send(Request::LoadDecoder {
            model: Box::new(model),
            source: "e2e".into(),
            cv: (None, None),
            reply,
        })
        .await
        .unwrap();
    rx.await.unwrap().unwrap();
    eprintln!("decoder trained and loaded in {:?}", t_train.elapsed());
    let first = wait_control(&rig, "labels from the LSL EEG").await;
    eprintln!("control running {first:?} after loading");

    // --- stall: the amplifier delivers nothing for 1.5 s -------------------------------------
    let t0 = Instant::now();
    amp.set(STALL);
    let f = rig
        .wait_for(T, "the no-EEG hold", |f| f.holds.contains(&HoldKind::NoEeg))
        .await;
    let detected = t0.elapsed();
    assert_eq!(holds(&f), ["no_eeg", "no_labels"]);
    let s = state_json(rig.addr).await;
    assert_eq!(
        s["holds"],
        serde_json::json!(["no_eeg", "no_labels"]),
        "{s}"
    );
    assert_eq!(s["mode"]["kind"], "running", "a hold is not a robot fault");
    attractor_still(&rig, Duration::from_millis(1000)).await;
    amp.set(NORMAL);
    let resumed = wait_control(&rig, "control after the stall").await;
    eprintln!("stall: hold after {detected:?}, control back {resumed:?} after the data");

    // --- NaN burst: 1 s of NaN samples ------------------------------------------------------
    let rejected = rig.frame().rejected;
    let t0 = Instant::now();
    amp.set(NAN);
    let f = rig
        .wait_for(T, "NaN chunks rejected and held", |f| {
            f.rejected > rejected && f.holds.contains(&HoldKind::NoEeg)
        })
        .await;
    let detected = t0.elapsed();
    let (_, why) = f.last_rejection.clone().unwrap();
    assert!(why.contains("not finite"), "{why}");
    let s = state_json(rig.addr).await;
    assert!(
        s["last_rejection"][1]
            .as_str()
            .unwrap()
            .contains("not finite"),
        "{s}"
    );
    attractor_still(&rig, Duration::from_millis(700)).await;
    amp.set(NORMAL);
    let resumed = wait_control(&rig, "control after the NaN burst").await;
    let rejected_chunks = rig.frame().rejected - rejected;
    eprintln!(
        "NaN burst: {rejected_chunks} chunks rejected, hold after {detected:?}, control back \
         {resumed:?} after the data"
    );

    // --- gap: 40 samples (0.32 s) lost, the stream goes on ---------------------------------
    amp.drop_samples(40);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let resumed = wait_control(&rig, "control after the gap").await;
    eprintln!("gap of 40 samples: control back {resumed:?} later");

    // --- the recording says what happened ---------------------------------------------------
    let stopped = operator(rig.addr, "POST", "/api/sessions/stop", "").await;
    assert_eq!(stopped.status, 200, "{}", stopped.body);
    let folder = stopped.json()["folder"].as_str().unwrap().to_owned();
    let dir = rig.recordings.join(&folder);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["status"], "complete");
    let padded = manifest["padded_samples"].as_u64().unwrap();
    // The stall (≈1.5 s), the NaN burst (≈1 s, rejected) and the gap (40 samples) are padded.
    assert!(padded >= 40 + 125 + 100, "padded {padded} samples");
    let file = softbci_hardware::edf::read_edf(dir.join("eeg.edf")).unwrap();
    let texts: Vec<&str> = file.annotations.iter().map(|a| a.text.as_str()).collect();
    let gaps = texts.iter().filter(|t| **t == "eeg/gap").count();
    assert!(gaps >= 3, "{texts:?}");
    for t in [
        "hold/no_eeg/on",
        "hold/no_eeg/off",
        "hold/no_labels/on",
        "hold/no_labels/off",
    ] {
        assert!(texts.contains(&t), "{t} not in {texts:?}");
    }
    eprintln!("recording: {padded} samples padded in {gaps} gaps");
    drop(amp);
    rig.stop().await;
}
