//! Pacing: the loop thread's ticks on absolute deadlines (or the virtual clock), waking for
//! inputs between ticks, stepping the simulated world, the loop's own statistics.

use super::*;

pub(super) struct LoopStats {
    pub(super) rate_hz: f64,
    pub(super) ticks: u64,
    pub(super) missed: u64,
    pub(super) label_steps: u64,
    pub(super) jitter: LatencyHistogram,
    pub(super) compute: LatencyHistogram,
    pub(super) realtime: wire::RealtimeMsg,
}

impl LoopStats {
    pub(super) fn new(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            ticks: 0,
            missed: 0,
            label_steps: 0,
            jitter: LatencyHistogram::new(),
            compute: LatencyHistogram::new(),
            realtime: wire::RealtimeMsg::default(),
        }
    }

    pub(super) fn msg(&self, recorder_dropped: u64) -> LoopMsg {
        let j = self.jitter.summary();
        LoopMsg {
            rate_hz: self.rate_hz,
            ticks: self.ticks,
            missed_ticks: self.missed,
            jitter_p99_ms: j.p99_secs * 1e3,
            jitter_max_ms: j.max_secs * 1e3,
            compute_p99_ms: self.compute.summary().p99_secs * 1e3,
            recorder_dropped,
            label_steps: self.label_steps,
            realtime: self.realtime.clone(),
        }
    }
}

/// The ADL push button in the simulated world (the same [`ButtonTask`] that
/// `softbci experiment adl` steps headless).
pub(super) struct LiveButton(pub(super) ButtonTask);

impl LiveButton {
    pub(super) fn msg(&self) -> wire::AdlMsg {
        let t = &self.0;
        let c = t.button.config();
        let r = t.monitor.report();
        wire::AdlMsg {
            centre_m: c.centre_m,
            push_dir_rad: c.push_dir_rad,
            cap_half_width_m: c.cap_half_width_m,
            travel_m: c.travel_m,
            depth_m: t.contact.depth_m.max(0.0),
            normal_force_n: t.contact.normal_n,
            spraying: t.spraying,
            time_to_first_spray_secs: r.time_to_first_spray_secs,
            spray_duration_secs: r.spray_duration_secs,
            sprays: r.sprays,
            peak_force_n: r.peak_force_n,
            max_attractor_offset_spraying_m: r.max_attractor_offset_spraying_m,
        }
    }
}

impl ControlLoop {
    pub(super) fn now_secs(&self) -> f64 {
        self.origin.elapsed().as_secs_f64() * self.clock_speed
    }

    pub(super) fn run(&mut self, shutdown: &CancellationToken) {
        let rt = crate::realtime::apply_to_current_thread(&self.config.realtime);
        if rt.refused.is_empty() {
            tracing::info!("control loop: {}", rt.summary());
        } else {
            tracing::warn!("control loop: {}", rt.summary());
        }
        self.stats.realtime = rt.msg();
        let sleeper = crate::realtime::DeadlineSleeper::new();
        let mut deadline = Instant::now();
        let mut last_snapshot = f64::NEG_INFINITY;
        // Faster (or slower) than real time the Engine clock is virtual: one control period per
        // tick, paced by the wall clock at `clock_speed` when the machine keeps up. Config only
        // allows that speed with simulated sources, which follow the Engine clock.
        let virtual_clock = (self.clock_speed - 1.0).abs() > 1e-12;
        let control_period_secs = 1.0 / self.stats.rate_hz;
        let t_virtual_start = self.now_secs();
        // Inputs between ticks only on the wall clock (sped up, one period per tick).
        let between_ticks = !virtual_clock && self.config.step_on_label_secs.is_some();
        tracing::info!(
            rate_hz = self.stats.rate_hz,
            clock_speed = self.clock_speed,
            step_on_label = between_ticks,
            "control loop started"
        );
        while !shutdown.is_cancelled() {
            if between_ticks {
                if self.wait_for_input(&sleeper, deadline) {
                    self.input_step();
                    continue;
                }
            } else {
                sleeper.sleep_until(deadline);
            }
            let woke = Instant::now();
            let late = woke.saturating_duration_since(deadline);
            self.stats.jitter.record(late.as_secs_f64());
            let periods_late = (late.as_nanos() / self.period.as_nanos().max(1)) as u32;
            if virtual_clock {
                // Only simulated sources: when the machine cannot keep up, simulated time
                // slows down instead of stepping the plant over the ticks it slept through.
                if periods_late > 0 {
                    deadline = woke;
                }
            } else if periods_late > 0 {
                // Skip (never burst) the ticks we slept through.
                self.stats.missed += u64::from(periods_late);
                deadline += self.period * periods_late;
            }
            deadline += self.period;

            let t = if virtual_clock {
                t_virtual_start + self.stats.ticks as f64 * control_period_secs
            } else {
                self.now_secs()
            };
            self.out.clear();
            let requested = self.drain_requests(t);
            self.eeg.clear();
            self.demo_goal(t);
            self.devices
                .poll(t, &mut self.engine, &mut self.out, &mut self.eeg);
            if self.world.is_some() {
                let first = self.out.len();
                if self.advance_world(t) {
                    let _ = self.engine.handle(t, Event::Tick, &mut self.out);
                    // The plant takes the command over now (on the virtual clock: at t).
                    let t_written = if virtual_clock {
                        t
                    } else {
                        self.now_secs().max(t)
                    };
                    if let Some(world) = self.world.as_mut() {
                        world.hand_off(&mut self.engine, t_written, &mut self.out, first);
                        if let Some(b) = self.session.as_mut().and_then(|s| s.button.as_mut()) {
                            let attractor_m = self.engine.participant_view().attractor_m;
                            let plant = world.plant();
                            b.0.after_step(
                                t,
                                &plant.ee_pose(),
                                &plant.ee_velocity(),
                                &Vec2::from(attractor_m),
                            );
                        }
                    }
                }
            } else {
                // Ticks are strictly increasing; a rejected tick has nothing to undo.
                let _ = self.engine.handle(t, Event::Tick, &mut self.out);
            }
            self.note_command(t);
            self.devices.apply(&self.out);
            if let Some(o) = self.outlets.as_mut() {
                o.publish(t, &self.out, &self.engine);
            }
            self.stats.ticks += 1;
            let compute_secs = woke.elapsed().as_secs_f64();
            self.stats.compute.record(compute_secs);
            if virtual_clock && compute_secs > control_period_secs {
                // On the virtual clock a tick is missed when it would have missed its
                // deadline in real time.
                self.stats.missed += 1;
            }
            let out = std::mem::take(&mut self.out);
            self.publish_outputs(&out);
            self.record(t, &out);
            self.out = out;
            if let Some(reply) = self.pending_stop.take() {
                let m = self.close_session(t, true);
                let _ = reply.send(m.ok_or(SessionError::NoneRunning));
            }
            if t - last_snapshot >= self.snapshot_period_secs - 1e-4 {
                // Keep the snapshot phase (a tick woken a little late must not push the next
                // snapshot a whole tick later: at 50 Hz ticks that dropped frames to ~45 Hz);
                // after a real gap start again from now.
                last_snapshot = if t - last_snapshot < 2.0 * self.snapshot_period_secs {
                    last_snapshot + self.snapshot_period_secs
                } else {
                    t
                };
                self.publish_snapshot();
            } else if requested {
                // An operator's change is visible with its reply, not up to a period later
                // (off the snapshot phase, which stays as it is).
                self.publish_snapshot();
            }
        }
        let t = if virtual_clock {
            t_virtual_start + self.stats.ticks as f64 * control_period_secs
        } else {
            self.now_secs()
        };
        // Motors safe first, then the files.
        let mut out = Vec::new();
        let _ = self
            .engine
            .handle(t, Event::Command(Command::EStop), &mut out);
        self.devices.apply(&out);
        if self.session.is_some() {
            // Shutdown ends the session; it did not run to its end.
            self.close_session(t, false);
        }
        tracing::info!(
            ticks = self.stats.ticks,
            missed = self.stats.missed,
            "control loop stopped"
        );
    }

    /// The simulated world up to `t` (plant, participant's inputs, measurement; the ADL
    /// button's force on the plant). False if the plant failed (the robot is then e-stopped).
    pub(super) fn advance_world(&mut self, t: f64) -> bool {
        let Some(world) = self.world.as_mut() else {
            return false;
        };
        let record_eeg = self.session.as_ref().is_some_and(|s| s.recorder.is_some());
        let eeg = record_eeg.then_some(&mut self.eeg);
        let button = self.session.as_ref().and_then(|s| s.button.as_ref());
        let stepped = match button {
            Some(b) => {
                world.advance_with_force(&mut self.engine, t, &mut self.out, eeg, &b.0.button)
            }
            None => world.advance_with_force(
                &mut self.engine,
                t,
                &mut self.out,
                eeg,
                &softbci_core::sim::plant::NoForce,
            ),
        };
        if let Err(e) = stepped {
            tracing::error!(error = %e, "simulated robot failed; e-stopping");
            let _ = self
                .engine
                .handle(t, Event::Command(Command::EStop), &mut self.out);
            return false;
        }
        true
    }

    /// Remembers when the last actuation command in this tick's outputs was computed.
    pub(super) fn note_command(&mut self, t: f64) {
        if self
            .out
            .iter()
            .any(|o| matches!(o, Output::Actuation { .. }))
        {
            self.last_command_t = t;
        }
    }

    /// When the next input is due between ticks, s on the Engine clock: the simulated
    /// participant's next sample or label, the replay's next sample, or a label step held back
    /// by `min_step_interval_ms`.
    pub(super) fn input_due_secs(&self) -> f64 {
        let mut due = self.devices.next_due_secs();
        if let Some(w) = &self.world {
            due = due.min(w.next_input_secs());
        }
        if let Some(min) = self.config.step_on_label_secs
            && self.engine.control_step_due()
        {
            due = due.min(self.last_command_t + min);
        }
        due
    }

    /// Waits for the tick `deadline`; true if woken before it for an input.
    pub(super) fn wait_for_input(
        &mut self,
        sleeper: &crate::realtime::DeadlineSleeper,
        deadline: Instant,
    ) -> bool {
        if Instant::now() >= deadline {
            // The tick is due: it comes first (inputs are taken with it), so a steady stream of
            // device reports cannot hold it back.
            return false;
        }
        let due_secs = self.input_due_secs();
        let wake = Duration::try_from_secs_f64(due_secs.max(0.0))
            .ok()
            .and_then(|d| self.origin.checked_add(d))
            .map_or(deadline, |due| due.min(deadline));
        if self.devices.wait_until(wake) {
            return true;
        }
        if !self.devices.has_threads() {
            sleeper.sleep_until(wake);
        }
        wake < deadline
    }

    /// Inputs between ticks: device reports, the simulated participant's samples or labels due
    /// by now, and a control step at once if they moved the attractor.
    pub(super) fn input_step(&mut self) {
        let t = self.now_secs();
        self.out.clear();
        self.eeg.clear();
        self.devices
            .poll(t, &mut self.engine, &mut self.out, &mut self.eeg);
        let world_due = self
            .world
            .as_ref()
            .is_some_and(|w| w.next_input_secs() <= t);
        if world_due {
            self.advance_world(t);
        }
        if let Some(min) = self.config.step_on_label_secs
            && self.engine.control_step_due()
        {
            let t_step = self.now_secs().max(t);
            if t_step >= self.last_command_t + min {
                let first = self.out.len();
                let ticked = self.engine.handle(t_step, Event::Tick, &mut self.out);
                if ticked.is_err() {
                    // Not retried before the interval has passed (the wait would spin).
                    self.last_command_t = t_step;
                }
                if ticked.is_ok() {
                    self.stats.label_steps += 1;
                    self.note_command(t_step);
                    let t_written = self.now_secs().max(t_step);
                    if let Some(world) = self.world.as_mut() {
                        world.hand_off(&mut self.engine, t_written, &mut self.out, first);
                    }
                }
            }
        }
        self.devices.apply(&self.out);
        if let Some(o) = self.outlets.as_mut() {
            o.publish(t, &self.out, &self.engine);
        }
        let out = std::mem::take(&mut self.out);
        self.publish_outputs(&out);
        self.record(t, &out);
        self.out = out;
    }

    /// A new random goal inside the workspace for the simulated participant (see
    /// [`LiveConfig::demo_goal_secs`]).
    pub(super) fn demo_goal(&mut self, t: f64) {
        let free = self
            .session
            .as_ref()
            .is_some_and(|s| s.protocol == "free_control");
        if !free {
            self.operator_goal = false;
        }
        if self.config.demo_goal_secs <= 0.0
            || !free
            || self.operator_goal
            || self.world.is_none()
            || self.config.world.level == softbci_core::offline::world::ParticipantLevel::None
            || t < self.demo_goal_next
        {
            return;
        }
        self.demo_goal_next = t + self.config.demo_goal_secs;
        let ws = self.engine.workspace();
        let (lo, hi) = ws.bounds();
        for _ in 0..100 {
            let p = [
                self.demo_rng.uniform_in(lo[0], hi[0]),
                self.demo_rng.uniform_in(lo[1], hi[1]),
            ];
            // Well inside: at least 3 mm from the boundary.
            let v = softbci_core::model::Vec2::from(p);
            if ws.contains(&v) && (ws.nearest_boundary_point(&v) - v).norm() > 0.003 {
                let _ =
                    self.engine
                        .handle(t, Event::Command(Command::SetGoal(Some(p))), &mut self.out);
                return;
            }
        }
    }
}
