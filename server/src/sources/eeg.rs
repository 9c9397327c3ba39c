//! EEG inputs besides the simulator: an LSL stream into decoder frames, a replayed recording.

use super::*;

/// Derivation + resampling of an LSL stream into decoder frames with engine-clock times.
pub(super) struct LslFrontEnd {
    pub(super) montage: Option<Montage>,
    pub(super) resampler: Option<StreamingResampler>,
    pub(super) delay_secs: f64,
    pub(super) clock_offset_secs: f64,
    pub(super) anchor: Option<f64>,
    pub(super) emitted: u64,
    pub(super) scale_to_uv: f64,
}

/// One replayed recording.
pub(super) struct Replay {
    pub(super) frames: Vec<Frame>,
    pub(super) next: usize,
    pub(super) t0: Option<f64>,
    pub(super) loop_playback: bool,
    pub(super) lap: u64,
}

pub(super) fn read_replay(cfg: &ReplaySourceConfig) -> Result<Vec<Frame>, SourceError> {
    let err = |m: String| SourceError::Replay(format!("{}: {m}", cfg.file.display()));
    let file = softbci_hardware::edf::read_edf_with(
        &cfg.file,
        softbci_hardware::edf::ReadOptions { recover: true },
    )
    .map_err(|e| err(e.to_string()))?;
    // A softbci recording carries the derivations themselves.
    let own: Vec<_> = crate::record::DERIVATIONS
        .iter()
        .filter_map(|d| file.signal(&format!("EEG {d}")))
        .collect();
    if own.len() == 3 {
        let n = own.iter().map(|s| s.samples.len()).min().unwrap_or(0);
        return Ok((0..n)
            .map(|i| [own[0].samples[i], own[1].samples[i], own[2].samples[i]])
            .collect());
    }
    let derivations = cfg
        .derivations
        .iter()
        .map(|d| Derivation::parse(d))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| err(e.to_string()))?;
    let labels: Vec<&str> = file.signals.iter().map(|s| s.label.as_str()).collect();
    let channels: Vec<&[f64]> = file.signals.iter().map(|s| s.samples.as_slice()).collect();
    let fs = file.signals.first().map_or(0.0, |s| s.fs_hz);
    let rec = softbci_core::decode::TrainingRecording::from_channels(
        &cfg.file.display().to_string(),
        &labels,
        &channels,
        fs,
        &derivations,
        DECODER_RATE_HZ,
        Vec::new(),
    )
    .map_err(|e| err(e.to_string()))?;
    Ok(rec.samples)
}

impl LslFrontEnd {
    pub(super) fn convert(
        &mut self,
        c: &softbci_hardware::lsl::EegChunk,
        out: &mut Vec<(f64, Frame)>,
    ) {
        let ch = c.channels.max(1);
        for (i, ts_lsl) in c.timestamps_secs.iter().enumerate() {
            let row = &c.samples[i * ch..(i + 1) * ch];
            let frame: Frame = match &self.montage {
                Some(m) => {
                    let mut f = [0.0; 3];
                    for (k, &(p, n)) in m.pairs().iter().enumerate().take(3) {
                        f[k] = (f64::from(row[p]) - f64::from(row[n])) * self.scale_to_uv;
                    }
                    f
                }
                None => [
                    f64::from(row[0]) * self.scale_to_uv,
                    f64::from(row.get(1).copied().unwrap_or(0.0)) * self.scale_to_uv,
                    f64::from(row.get(2).copied().unwrap_or(0.0)) * self.scale_to_uv,
                ],
            };
            let t_engine = ts_lsl - self.clock_offset_secs;
            match self.resampler.as_mut() {
                None => out.push((t_engine, frame)),
                Some(r) => {
                    let anchor = *self.anchor.get_or_insert(t_engine - self.delay_secs);
                    let emitted = &mut self.emitted;
                    r.push_frame(&frame, |y| {
                        let ts = anchor + *emitted as f64 / DECODER_RATE_HZ;
                        *emitted += 1;
                        out.push((ts, [y[0], y[1], y[2]]));
                    });
                }
            }
        }
    }
}
