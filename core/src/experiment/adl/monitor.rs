//! The ADL task's metrics and the button task both drivers step.

use super::*;

/// Metrics of one ADL run.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AdlReport {
    /// Time from the task start to the first spray, s (None: it never sprayed).
    pub time_to_first_spray_secs: Option<f64>,
    /// Total time spraying, s.
    pub spray_duration_secs: f64,
    /// Separate spray bursts (valve openings).
    pub sprays: u32,
    /// Time from the task start to the first touch of the cap, s.
    pub time_to_contact_secs: Option<f64>,
    /// Total time in contact, s.
    pub contact_duration_secs: f64,
    /// Largest normal force, N (sampled at the monitor's rate).
    pub peak_force_n: f64,
    /// Deepest nozzle depression, m.
    pub max_depth_m: f64,
    /// Largest |offset| of the end effector from the nozzle axis while spraying, m.
    pub max_ee_offset_spraying_m: f64,
    /// Largest |offset| of the attractor from the nozzle axis while spraying, m: the tangential
    /// misalignment of the command that the compliant direction tolerated.
    pub max_attractor_offset_spraying_m: f64,
    /// Time covered by samples, s.
    pub duration_secs: f64,
    /// Times the end effector slid off the cap (ended up beside the nozzle).
    #[cfg_attr(feature = "serde", serde(default))]
    pub slips: u32,
}

/// Streams contact samples into an [`AdlReport`] (zero-order hold between samples).
#[derive(Debug, Clone, Copy)]
pub struct AdlMonitor {
    config: ButtonConfig,
    t0_secs: f64,
    last: Option<(f64, bool, bool)>,
    report: AdlReport,
}

impl AdlMonitor {
    /// A monitor for a task started at `t0_secs`.
    pub fn new(config: ButtonConfig, t0_secs: f64) -> Self {
        Self {
            config,
            t0_secs,
            last: None,
            report: AdlReport {
                time_to_first_spray_secs: None,
                spray_duration_secs: 0.0,
                sprays: 0,
                time_to_contact_secs: None,
                contact_duration_secs: 0.0,
                peak_force_n: 0.0,
                max_depth_m: 0.0,
                max_ee_offset_spraying_m: 0.0,
                max_attractor_offset_spraying_m: 0.0,
                duration_secs: 0.0,
                slips: 0,
            },
        }
    }

    /// Records the contact at `t_secs` with the attractor at `attractor_m`. Returns whether the
    /// button sprays now.
    pub fn record(&mut self, t_secs: f64, contact: &Contact, attractor_m: &Vec2) -> bool {
        let spraying = contact.normal_n >= self.config.spray_force_n;
        let touching = contact.touching();
        let r = &mut self.report;
        let rel = t_secs - self.t0_secs;
        if let Some((t_last, was_spraying, was_touching)) = self.last {
            let dt = (t_secs - t_last).max(0.0);
            r.duration_secs += dt;
            if was_spraying {
                r.spray_duration_secs += dt;
            }
            if was_touching {
                r.contact_duration_secs += dt;
            }
            if spraying && !was_spraying {
                r.sprays += 1;
            }
        } else if spraying {
            r.sprays += 1;
        }
        if spraying && r.time_to_first_spray_secs.is_none() {
            r.time_to_first_spray_secs = Some(rel);
        }
        if touching && r.time_to_contact_secs.is_none() {
            r.time_to_contact_secs = Some(rel);
        }
        r.peak_force_n = r.peak_force_n.max(contact.normal_n);
        if touching {
            r.max_depth_m = r.max_depth_m.max(contact.depth_m);
        }
        if spraying {
            let (_, att_offset) = self.config.local(attractor_m);
            r.max_ee_offset_spraying_m = r.max_ee_offset_spraying_m.max(contact.offset_m.abs());
            r.max_attractor_offset_spraying_m =
                r.max_attractor_offset_spraying_m.max(att_offset.abs());
        }
        self.last = Some((t_secs, spraying, touching));
        spraying
    }

    /// Metrics so far.
    pub fn report(&self) -> AdlReport {
        self.report
    }
}

/// A push button in a simulated run and the task's metrics: what `softbci experiment adl` and
/// the live console's ADL session both step. The button is the plant's external force during
/// the step; [`ButtonTask::after_step`] then advances its contact state and the monitor.
#[derive(Debug, Clone, Copy)]
pub struct ButtonTask {
    /// The button (pass it to the plant step as the external force).
    pub button: PushButton,
    /// The task's metrics.
    pub monitor: AdlMonitor,
    /// Contact after the last step.
    pub contact: Contact,
    /// The button sprayed after the last step.
    pub spraying: bool,
}

impl ButtonTask {
    /// A button at rest, its task started at `t0_secs`.
    ///
    /// # Errors
    /// [`AdlError`] if the configuration is invalid.
    pub fn new(config: ButtonConfig, t0_secs: f64) -> Result<Self, AdlError> {
        Ok(Self {
            button: PushButton::new(config)?,
            monitor: AdlMonitor::new(config, t0_secs),
            contact: Contact::default(),
            spraying: false,
        })
    }

    /// After the plant stepped to `t_secs` with the end effector at `pose` moving at
    /// `velocity`, the attractor at `attractor_m`: advances the contact and the metrics and
    /// returns whether the button sprays.
    pub fn after_step(
        &mut self,
        t_secs: f64,
        pose: &Pose,
        velocity: &Vec3,
        attractor_m: &Vec2,
    ) -> bool {
        let (p, v) = planar(pose, velocity);
        let was_beside = self.button.beside();
        self.button.after_step(&p, &v);
        if self.button.beside() && !was_beside {
            self.monitor.report.slips += 1;
        }
        self.contact = self.button.contact(&p, &v);
        self.spraying = self.monitor.record(t_secs, &self.contact, attractor_m);
        self.spraying
    }
}

/// The end-effector position and velocity of a pose and velocity (helper for callers that hold
/// [`Pose`]s).
pub fn planar(pose: &Pose, velocity: &Vec3) -> (Vec2, Vec2) {
    (
        Vec2::new(pose.x_m, pose.y_m),
        Vec2::new(velocity[0], velocity[1]),
    )
}
