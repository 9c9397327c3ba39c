//! Publishing: latest-value snapshots and lossy markers for the WebSocket clients.

use super::*;

impl ControlLoop {
    pub(super) fn publish_outputs(&self, outputs: &[Output]) {
        for o in outputs {
            if let Output::Marker(m) = o {
                let json = to_json(&ServerMsg::Marker(wire::MarkerMsg::from(m)));
                // No receivers is fine (no browser open).
                let _ = self.markers_tx.send(json);
            }
        }
    }

    pub(super) fn session_msg(&self) -> Option<SessionMsg> {
        self.session.as_ref().map(|s| SessionMsg {
            folder: s.manifest.folder.clone(),
            kind: s.kind,
            started_secs: s.manifest.t0_engine_secs,
            eeg_samples: s.recorder.as_ref().map_or(0, Recorder::eeg_samples),
        })
    }

    pub(super) fn publish_snapshot(&self) {
        let dropped = self
            .session
            .as_ref()
            .and_then(|s| s.recorder.as_ref())
            .map_or(0, Recorder::dropped);
        let mut frame = StateFrame::from_snapshot(
            &self.engine.snapshot(),
            self.engine.model(),
            self.stats.msg(dropped),
            self.session_msg(),
        );
        frame.adl = self
            .session
            .as_ref()
            .and_then(|s| s.button.as_ref())
            .map(LiveButton::msg);
        let json = to_json(&ServerMsg::Snapshot(Box::new(frame.clone())));
        self.state_tx.send_replace(Arc::new(frame));
        self.frames_tx.send_replace(json);
    }
}
