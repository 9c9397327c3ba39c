//! Stepping the world: the plant, the participant and the Engine up to a time.

use super::*;

impl SimWorld {
    /// Advances the world and the Engine to time `t_secs` (see the module docs). Outputs of
    /// every event are appended to `out`; the EEG samples produced are appended to `eeg_out`
    /// (for recording) when given.
    ///
    /// # Errors
    /// [`SimError`] if the plant fails (non-finite state).
    pub fn step(
        &mut self,
        engine: &mut Engine,
        t_secs: f64,
        out: &mut Vec<Output>,
        eeg_out: Option<&mut Vec<(f64, Frame)>>,
    ) -> Result<StepInfo, SimError> {
        self.step_with_force(engine, t_secs, out, eeg_out, &NoForce)
    }

    /// As [`SimWorld::step`] with an external force on the plant (contact).
    ///
    /// # Errors
    /// As [`SimWorld::step`].
    pub fn step_with_force<F: ExternalForce>(
        &mut self,
        engine: &mut Engine,
        t_secs: f64,
        out: &mut Vec<Output>,
        eeg_out: Option<&mut Vec<(f64, Frame)>>,
        force: &F,
    ) -> Result<StepInfo, SimError> {
        let first_output = out.len();
        let mut info = self.advance_with_force(engine, t_secs, out, eeg_out, force)?;
        if let Err(e) = engine.handle(t_secs, Event::Tick, out) {
            info.rejected += 1;
            self.last_error = Some(e);
        }
        if !self.hand_off(engine, t_secs, out, first_output) {
            info.rejected += 1;
        }
        Ok(info)
    }

    /// When the participant's next EEG sample or label is due, s (infinite without a
    /// participant): a driver that wants labels acted on at once advances the world then.
    pub fn next_input_secs(&self) -> f64 {
        match self.participant {
            Participant::None => f64::INFINITY,
            Participant::Label(_) => self.next_label_t,
            Participant::Signal(_) | Participant::Eeg(_) => self.next_sample_t,
        }
    }

    /// The plant takes over the actuation and make-safe outputs in `out[from..]` (the last one
    /// counts), and the Engine is told the command was written at `t_written_secs` (the driver's
    /// clock; not before the command's time). Returns false if the Engine refused the report.
    pub fn hand_off(
        &mut self,
        engine: &mut Engine,
        t_written_secs: f64,
        out: &mut Vec<Output>,
        from: usize,
    ) -> bool {
        let mut t_command = None;
        for o in &out[from.min(out.len())..] {
            match o {
                Output::Actuation { t_secs, phi_rad } => {
                    self.phi = Vec2::from(*phi_rad);
                    self.torque_on = true;
                    t_command = Some(*t_secs);
                }
                Output::MakeSafe { .. } => self.torque_on = false,
                _ => {}
            }
        }
        let Some(t_command_secs) = t_command else {
            return true;
        };
        let ev = Event::ActuationWritten {
            t_command_secs,
            t_written_secs,
        };
        match engine.handle(t_written_secs, ev, out) {
            Ok(()) => true,
            Err(e) => {
                self.last_error = Some(e);
                false
            }
        }
    }

    /// Steps 1–3 of [`SimWorld::step_with_force`] without the tick: the plant runs up to
    /// `t_secs`, the participant's inputs due by then go to the Engine, then the configuration
    /// measured at `t_secs`.
    ///
    /// # Errors
    /// As [`SimWorld::step`].
    pub fn advance_with_force<F: ExternalForce>(
        &mut self,
        engine: &mut Engine,
        t_secs: f64,
        out: &mut Vec<Output>,
        eeg_out: Option<&mut Vec<(f64, Frame)>>,
        force: &F,
    ) -> Result<StepInfo, SimError> {
        let mut info = StepInfo::default();
        // An e-stop or fault commanded between steps has already made the robot safe.
        if engine.robot_safe() {
            self.torque_on = false;
        }
        // 1. The plant runs up to now under the command in force.
        let dt = t_secs - self.t_plant;
        if dt > 1e-12 {
            let phi = self.applied_phi();
            self.plant.step_with_force(&phi, dt, force)?;
            self.t_plant = t_secs;
        }
        // 2. The participant looks at the projection and acts.
        let view = engine.participant_view();
        let cue = self.cue_now(t_secs, &view);
        let pview = View {
            goal_m: view.goal_m.map(nalgebra::Vector2::from),
            attractor_m: nalgebra::Vector2::from(view.attractor_m),
            end_effector_m: Some(self.plant.plant().ee_pose().position()),
            axis: view.axis,
        };
        match &mut self.participant {
            Participant::None => {}
            Participant::Label(p) => {
                while self.next_label_t <= t_secs + 1e-12 {
                    let t_label = self.next_label_t;
                    let task = engine.calibration_task_at(t_label).map(|(class, onset)| {
                        if t_label - onset >= self.config.cue_reaction_secs {
                            class
                        } else {
                            CueClass::Rest
                        }
                    });
                    let pair = match (self.intent_override, task.or(cue)) {
                        (Some(intent), None) => p.label_for(intent),
                        (_, cue) => p.label(t_label, pview, cue),
                    };
                    info.labels += 1;
                    let ev = Event::Labels {
                        pair,
                        t_window_end_secs: Some(t_label),
                    };
                    if let Err(e) = engine.handle(t_secs, ev, out) {
                        info.rejected += 1;
                        self.last_error = Some(e);
                    }
                    self.next_label_t += self.config.label_period_secs;
                }
            }
            Participant::Signal(_) | Participant::Eeg(_) => {
                // Taken out for the call (a move of the box, no allocation) and put back.
                let mut p = std::mem::replace(&mut self.participant, Participant::None);
                let calibrating = view.task_cue.is_some() || engine.protocol_running();
                let shown = view.task_cue.is_some();
                let mut step = EegStep {
                    engine,
                    t_secs,
                    out,
                    eeg_out,
                    info: &mut info,
                    calibrating,
                    shown,
                };
                match &mut p {
                    Participant::Signal(q) => {
                        q.observe(t_secs, pview, cue);
                        if let (Some(intent), None) = (self.intent_override, cue) {
                            q.set_intent(intent);
                        }
                        self.stream_eeg(q.as_mut(), &mut step);
                    }
                    Participant::Eeg(q) => {
                        q.observe(t_secs, pview, cue);
                        if let (Some(intent), None) = (self.intent_override, cue) {
                            q.set_intent(intent);
                        }
                        self.stream_eeg(q.as_mut(), &mut step);
                    }
                    Participant::None | Participant::Label(_) => {}
                }
                self.participant = p;
            }
        }
        // 3. The measurement at t.
        if let Some(meas) = self.measure(engine)
            && let Err(e) = engine.handle(t_secs, meas, out)
        {
            info.rejected += 1;
            self.last_error = Some(e);
        }
        Ok(info)
    }

    /// What the Engine measures now. Without motion capture: the exact configuration, mapped
    /// into the controller's model (the strain is physical: `q_ctrl = q_plant + ξ_eq,plant −
    /// ξ_eq,ctrl`, zero shift without a rest-strain mismatch). With it: the newest delivered
    /// pose with its velocity by the paper's causal Savitzky–Golay derivative over the delivered
    /// frames, as the live NatNet input sends it (the Engine inverts the kinematics); nothing
    /// when no new frame has arrived (the Engine's pose-loss policy then applies).
    fn measure(&mut self, engine: &Engine) -> Option<Event<'static>> {
        match &mut self.sensing {
            Sensing::Exact { xi_shift } => {
                let shift = *xi_shift.get_or_insert_with(|| {
                    self.plant.plant().model().xi_eq() - engine.model().xi_eq()
                });
                let st = self.plant.plant().state();
                let q = if shift == Vec3::zeros() {
                    st.q
                } else {
                    st.q + shift
                };
                Some(Event::Configuration {
                    q: vec3(&q),
                    q_dot: vec3(&st.q_dot),
                })
            }
            Sensing::Mocap {
                savgol,
                last_capture_secs,
                velocity,
            } => {
                let frame = self.plant.measured()?;
                if frame.t_capture_secs <= *last_capture_secs {
                    return None;
                }
                *last_capture_secs = frame.t_capture_secs;
                let p = frame.pose.to_vector();
                if let Ok(Some(v)) = savgol.push(frame.t_capture_secs, &p) {
                    *velocity = v;
                }
                Some(Event::Pose {
                    pose: frame.pose,
                    velocity: Some(vec3(velocity)),
                })
            }
        }
    }

    /// Streams the EEG samples due by `st.t_secs` from `p` into the Engine.
    fn stream_eeg<S: EegSource>(&mut self, p: &mut S, st: &mut EegStep<'_>) {
        let period = 1.0 / EEG_RATE_HZ;
        self.eeg.clear();
        let t_first = self.next_sample_t;
        let reaction = self.config.cue_reaction_secs;
        while self.next_sample_t <= st.t_secs + 1e-12 {
            // In calibration the participant follows the cue screen sample by sample
            // (cue onset + reaction time), independent of how often the world is stepped.
            if st.calibrating {
                let ts = self.next_sample_t;
                match st.engine.calibration_task_at(ts) {
                    Some((class, onset)) if ts - onset >= reaction => {
                        p.set_intent(Intent::for_cue(class));
                    }
                    Some(_) => p.set_intent(Intent::Rest),
                    None if st.shown => p.set_intent(Intent::Rest),
                    None => {}
                }
            }
            let mut f = p.sample();
            if let Some((pmin, pmax)) = self.config.eeg_edf_physical_uv {
                for v in &mut f {
                    *v = quantize_edf_uv(*v, pmin, pmax);
                }
            }
            if let Some(buf) = st.eeg_out.as_deref_mut() {
                buf.push((self.next_sample_t, f));
            }
            self.eeg.push(f);
            self.next_sample_t = t_first + self.eeg.len() as f64 * period;
        }
        if !self.eeg.is_empty() {
            st.info.eeg_samples = self.eeg.len();
            let ev = Event::Eeg {
                t_first_sample_secs: t_first,
                samples: &self.eeg,
            };
            if let Err(e) = st.engine.handle(st.t_secs, ev, st.out) {
                st.info.rejected += 1;
                self.last_error = Some(e);
            }
        }
    }

    /// The task cue the participant acts on, after their reaction time (relaxed until then).
    fn cue_now(&mut self, t: f64, view: &ParticipantView) -> Option<CueClass> {
        let Some(cue) = view.task_cue else {
            self.cue_seen = None;
            return None;
        };
        let since = match self.cue_seen {
            Some((seen, since)) if seen == cue => since,
            _ => {
                self.cue_seen = Some((cue, t));
                t
            }
        };
        Some(if t - since >= self.config.cue_reaction_secs {
            cue
        } else {
            CueClass::Rest
        })
    }
}
