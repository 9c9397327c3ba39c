//! The recorder: its thread behind a bounded queue writing EDF+, JSONL and the manifest.

use super::*;

/// What the control loop sends to the recorder.
#[derive(Debug)]
pub enum RecMsg {
    /// EEG samples starting at `t_first_secs` (engine clock), delivered to the Engine at `t_secs`.
    Eeg {
        /// Arrival time, s.
        t_secs: f64,
        /// First sample time, s.
        t_first_secs: f64,
        /// Samples.
        frames: Vec<Frame>,
    },
    /// A marker: an EDF+ annotation and a JSONL line.
    /// A journal line; a marker is also written as an EDF+ annotation.
    Line(Entry),
    /// Close the session (`complete` true: normal stop).
    Close {
        /// Normal stop.
        complete: bool,
        /// Final manifest back to the caller.
        reply: Option<std::sync::mpsc::SyncSender<Manifest>>,
    },
}

/// The loop's end of an open recording.
#[derive(Debug)]
pub struct Recorder {
    tx: SyncSender<RecMsg>,
    folder: PathBuf,
    started_secs: f64,
    dropped: u64,
    eeg_samples: u64,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// How a recording starts.
#[derive(Debug, Clone)]
pub struct SessionSpec {
    /// Kind.
    pub kind: SessionKind,
    /// Operator note.
    pub note: Option<String>,
    /// Settings to store in the manifest.
    pub settings: serde_json::Value,
    /// EEG rate, Hz.
    pub eeg_rate_hz: f64,
    /// The decoder in use (written to `model.json`).
    pub model_json: Option<String>,
    /// The participant's code (a session of a study).
    pub participant: Option<String>,
    /// The study step it records.
    pub study: Option<StudyRef>,
}

impl Recorder {
    /// Opens a new session folder under `root` and starts the recorder thread.
    ///
    /// # Errors
    /// [`RecordError`] if the folder or files cannot be created.
    pub fn start(root: &Path, spec: SessionSpec, t0_engine_secs: f64) -> Result<Self, RecordError> {
        let now = UtcTime::now();
        let folder = new_session_folder(root, &spec.kind.to_string(), &now)?;
        let samples_per_record = spec.eeg_rate_hz.round() as usize;
        let edf_path = folder.join("eeg.edf");
        let edf = EdfWriter::create(
            &edf_path,
            &WriterConfig {
                // EDF+ patient subfields: code, sex, birthdate, name — only the study's
                // participant code is known (X: not given).
                patient: spec
                    .participant
                    .as_deref()
                    .map_or_else(|| "X X X X".to_owned(), |p| format!("{p} X X X")),
                recording: format!("softbci-{} {} X", env!("CARGO_PKG_VERSION"), spec.kind),
                start: EdfDateTime {
                    year: now.year.clamp(1985, 2084) as u16,
                    month: now.month as u8,
                    day: now.day as u8,
                    hour: now.hour as u8,
                    minute: now.minute as u8,
                    second: now.second as u8,
                },
                record_duration_secs: 1.0,
                signals: DERIVATIONS
                    .iter()
                    .map(|d| {
                        let mut s = SignalSpec::eeg_uv_levels(
                            &format!("EEG {d}"),
                            EEG_RESOLUTION_UV,
                            samples_per_record,
                        );
                        s.prefilter = "HP:0Hz LP:0Hz N:0Hz".into();
                        s
                    })
                    .collect(),
                annotation_bytes_per_record: 512,
            },
        )?;
        let events_path = folder.join("events.jsonl");
        let events = BufWriter::new(File::create(&events_path).map_err(io(&events_path))?);
        let model_file = match &spec.model_json {
            Some(json) => {
                let p = folder.join("model.json");
                fs::write(&p, json).map_err(io(&p))?;
                Some("model.json".to_owned())
            }
            None => None,
        };
        let manifest = Manifest {
            format: "softbci-session".into(),
            version: 1,
            folder: folder
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            kind: spec.kind,
            status: SessionStatus::Recording,
            started_utc: now.rfc3339(),
            ended_utc: None,
            t0_engine_secs,
            duration_secs: 0.0,
            note: spec.note.clone(),
            softbci_version: env!("CARGO_PKG_VERSION").into(),
            settings: spec.settings.clone(),
            eeg: EegInfo {
                file: "eeg.edf".into(),
                rate_hz: spec.eeg_rate_hz,
                derivations: DERIVATIONS.iter().map(|s| (*s).to_owned()).collect(),
                samples: 0,
                range_uv: EEG_RANGE_UV,
                resolution_uv: EEG_RESOLUTION_UV,
                tail_padding_samples: 0,
            },
            cues: BTreeMap::new(),
            dropped_messages: 0,
            padded_samples: 0,
            model_file,
            participant: spec.participant.clone(),
            study: spec.study.clone(),
        };
        manifest.write(&folder)?;
        let (tx, rx) = sync_channel(QUEUE);
        let mut writer = Writer {
            folder: folder.clone(),
            edf: Some(edf),
            events,
            manifest,
            rate_hz: spec.eeg_rate_hz,
            next_sample_secs: None,
            last_flush: Instant::now(),
            last_t: t0_engine_secs,
            eeg_started: false,
            pending: Vec::new(),
        };
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || writer.run(&rx))
            .map_err(io(&folder))?;
        Ok(Self {
            tx,
            folder,
            started_secs: t0_engine_secs,
            dropped: 0,
            eeg_samples: 0,
            thread: Some(thread),
        })
    }

    /// The session folder.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// The folder name.
    pub fn name(&self) -> String {
        self.folder
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    }

    /// Engine time of the start, s.
    pub fn started_secs(&self) -> f64 {
        self.started_secs
    }

    /// Messages dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// EEG samples sent.
    pub fn eeg_samples(&self) -> u64 {
        self.eeg_samples
    }

    /// Queues a message without waiting; a full queue drops it (counted).
    pub fn send(&mut self, msg: RecMsg) {
        if let RecMsg::Eeg { frames, .. } = &msg {
            self.eeg_samples += frames.len() as u64;
        }
        match self.tx.try_send(msg) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.dropped += 1,
            Err(TrySendError::Disconnected(_)) => self.dropped += 1,
        }
    }

    /// Closes the session (blocking until the files are complete) and returns the manifest.
    pub fn close(mut self, complete: bool) -> Option<Manifest> {
        self.finish(complete)
    }

    fn finish(&mut self, complete: bool) -> Option<Manifest> {
        let (reply_tx, reply_rx) = sync_channel(1);
        // Blocking send here is fine: closing is not on the tick path, and the queue drains.
        if self
            .tx
            .send(RecMsg::Close {
                complete,
                reply: Some(reply_tx),
            })
            .is_err()
        {
            return None;
        }
        let manifest = reply_rx.recv_timeout(Duration::from_secs(10)).ok();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        manifest.map(|mut m| {
            m.dropped_messages += self.dropped;
            let _ = m.write(&self.folder);
            m
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.thread.is_some() {
            // Dropped without close (shutdown path): finish the files, mark the session as not
            // ended by the operator.
            self.finish(false);
        }
    }
}

struct Writer {
    folder: PathBuf,
    edf: Option<EdfWriter>,
    events: BufWriter<File>,
    manifest: Manifest,
    rate_hz: f64,
    next_sample_secs: Option<f64>,
    last_flush: Instant,
    last_t: f64,
    /// Whether the EDF clock is fixed (at the first EEG sample).
    eeg_started: bool,
    /// Annotations waiting for the EDF clock.
    pending: Vec<(f64, String)>,
}

impl Writer {
    fn run(&mut self, rx: &Receiver<RecMsg>) {
        loop {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(RecMsg::Close { complete, reply }) => {
                    let m = self.close(complete);
                    if let Some(r) = reply {
                        let _ = r.send(m);
                    }
                    return;
                }
                Ok(msg) => {
                    if let Err(e) = self.handle(msg) {
                        tracing::error!(error = %e, folder = %self.folder.display(), "recording write failed");
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    self.close(false);
                    return;
                }
            }
            if self.last_flush.elapsed().as_secs_f64() >= FLUSH_SECS
                && let Err(e) = self.flush()
            {
                tracing::error!(error = %e, "recording flush failed");
            }
        }
    }

    fn line(&mut self, v: &Entry) -> Result<(), RecordError> {
        let path = self.folder.join("events.jsonl");
        serde_json::to_writer(&mut self.events, v).map_err(|e| RecordError::Io {
            path: path.clone(),
            source: std::io::Error::other(e),
        })?;
        self.events.write_all(b"\n").map_err(io(&path))
    }

    fn handle(&mut self, msg: RecMsg) -> Result<(), RecordError> {
        match msg {
            RecMsg::Eeg {
                t_secs,
                t_first_secs,
                frames,
            } => {
                self.last_t = self.last_t.max(t_secs);
                let period = 1.0 / self.rate_hz;
                let Some(edf) = self.edf.as_mut() else {
                    return Ok(());
                };
                if !self.eeg_started {
                    // EDF time 0 is the first sample; annotations that came before it wait.
                    self.eeg_started = true;
                    self.manifest.t0_engine_secs = t_first_secs;
                    for (t, text) in std::mem::take(&mut self.pending) {
                        edf.annotate((t - t_first_secs).max(0.0), None, &text)?;
                    }
                }
                // Keep EDF time equal to engine time: pad a gap with zeros and say so.
                let expected = self.next_sample_secs.unwrap_or(t_first_secs);
                let missing = ((t_first_secs - expected) / period).round();
                if missing >= 1.0 {
                    let n = missing as usize;
                    let zeros = vec![0.0; n * 3];
                    edf.write_frames(&zeros)?;
                    self.manifest.padded_samples += n as u64;
                    let onset = expected - self.manifest.t0_engine_secs;
                    edf.annotate(onset, Some(n as f64 * period), "eeg/gap")?;
                }
                let flat: Vec<f64> = frames.iter().flat_map(|f| f.iter().copied()).collect();
                edf.write_frames(&flat)?;
                self.manifest.eeg.samples += frames.len() as u64 + missing.max(0.0) as u64;
                let start = self.manifest.t0_engine_secs;
                let n_total = self.manifest.eeg.samples;
                self.next_sample_secs = Some(start + n_total as f64 * period);
                self.line(&Entry::Eeg {
                    t_secs,
                    t_first_sample_secs: t_first_secs,
                    samples: frames.len(),
                })?;
            }
            RecMsg::Line(entry) => {
                if let Some(t) = entry.t_secs() {
                    self.last_t = self.last_t.max(t);
                }
                if let Entry::Marker { t_secs, text, .. } = &entry {
                    if let Some(class) = text.strip_prefix("cue/") {
                        *self.manifest.cues.entry(class.to_owned()).or_insert(0) += 1;
                    }
                    match self.edf.as_mut() {
                        Some(edf) if self.eeg_started => {
                            let onset = (t_secs - self.manifest.t0_engine_secs).max(0.0);
                            edf.annotate(onset, None, text)?;
                        }
                        _ => self.pending.push((*t_secs, text.clone())),
                    }
                }
                self.line(&entry)?;
            }
            RecMsg::Close { .. } => {}
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        self.last_flush = Instant::now();
        if let Some(edf) = self.edf.as_mut() {
            edf.flush()?;
        }
        let path = self.folder.join("events.jsonl");
        self.events.flush().map_err(io(&path))?;
        self.manifest.duration_secs = self.last_t - self.manifest.t0_engine_secs;
        self.manifest.write(&self.folder)
    }

    fn close(&mut self, complete: bool) -> Manifest {
        // A session without EEG: its markers go into the EDF+ file relative to its start.
        if let Some(edf) = self.edf.as_mut() {
            for (t, text) in std::mem::take(&mut self.pending) {
                let onset = (t - self.manifest.t0_engine_secs).max(0.0);
                if let Err(e) = edf.annotate(onset, None, &text) {
                    tracing::error!(error = %e, "annotation lost at close");
                }
            }
        }
        if let Err(e) = self.flush() {
            tracing::error!(error = %e, "recording flush failed at close");
        }
        if let Some(edf) = self.edf.take() {
            match edf.finish() {
                Ok(stats) => self.manifest.eeg.tail_padding_samples = stats.tail_padding_samples,
                Err(e) => tracing::error!(error = %e, "closing the EDF+ file failed"),
            }
        }
        let _ = self.events.get_ref().sync_all();
        self.manifest.status = if complete {
            SessionStatus::Complete
        } else {
            SessionStatus::Incomplete
        };
        self.manifest.ended_utc = Some(UtcTime::now().rfc3339());
        if let Err(e) = self.manifest.write(&self.folder) {
            tracing::error!(error = %e, "writing the final manifest failed");
        }
        self.manifest.clone()
    }
}
