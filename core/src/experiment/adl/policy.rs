//! The simulated participant's use of the impedance presets in the ADL task.

/// What the simulated participant does with the impedance presets in the ADL task
/// (`softbci experiment adl --stiffness participant`): start with `start`, hold a sustained jaw
/// clench for `press` at the nozzle — once the button sprays (`ask_when`), and another
/// for `release` once the button has sprayed for `release_after_spray_secs`. Each clench is held
/// until the projection shows the new preset (or `give_up_secs`): it goes through the label
/// stream and the Engine's sustained-clench rule like any other clench, and the attractor does
/// not move while the participant clenches.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PresetPolicy {
    /// Preset at the start of the task.
    pub start: String,
    /// Preset asked for near the nozzle.
    pub press: String,
    /// Preset asked for after spraying.
    pub release: String,
    /// When the participant asks for `press`.
    pub ask_when: AskForPress,
    /// Spraying this long (continuously) before asking for `release`, s.
    pub release_after_spray_secs: f64,
    /// Longest the participant clenches for one preset, s.
    pub give_up_secs: f64,
}

impl Default for PresetPolicy {
    fn default() -> Self {
        Self {
            start: "free".into(),
            press: "press".into(),
            release: "free".into(),
            ask_when: AskForPress::Spraying,
            release_after_spray_secs: 10.0,
            give_up_secs: 10.0,
        }
    }
}

/// When the simulated participant asks for the `press` preset. A clench stops the attractor for
/// its 5.6 s: asked on the way, it costs that time before the first spray; asked once the button
/// sprays, it costs none (the end effector is already where it has to be).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum AskForPress {
    /// Within this distance of the cap centre, m.
    Near(f64),
    /// On touching the cap.
    Touching,
    /// Once the button sprays.
    Spraying,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum PolicyPhase {
    Approach,
    ClenchForPress { since_secs: f64 },
    Pressing { spraying_since_secs: Option<f64> },
    ClenchForRelease { since_secs: f64 },
    Done,
}

/// The state of a [`PresetPolicy`] during one run.
#[derive(Debug, Clone)]
pub struct PresetPolicyRun {
    policy: PresetPolicy,
    phase: PolicyPhase,
}

impl PresetPolicyRun {
    /// A run in its approach phase.
    pub fn new(policy: PresetPolicy) -> Self {
        Self {
            policy,
            phase: PolicyPhase::Approach,
        }
    }

    /// The policy.
    pub fn policy(&self) -> &PresetPolicy {
        &self.policy
    }

    /// One control period at `t_secs`: the end effector's distance to the cap centre, whether it
    /// touches the cap, whether the button sprays and the preset the projection shows. Returns
    /// whether the participant clenches now (a preset request in progress).
    pub fn clenching(
        &mut self,
        t_secs: f64,
        ee_to_cap_m: f64,
        touching: bool,
        spraying: bool,
        shown: Option<&str>,
    ) -> bool {
        let p = &self.policy;
        let shown = |name: &str| shown == Some(name);
        self.phase = match self.phase {
            PolicyPhase::Approach
                if match p.ask_when {
                    AskForPress::Near(d) => ee_to_cap_m <= d,
                    AskForPress::Touching => touching,
                    AskForPress::Spraying => spraying,
                } =>
            {
                PolicyPhase::ClenchForPress { since_secs: t_secs }
            }
            PolicyPhase::ClenchForPress { since_secs }
                if shown(&p.press) || t_secs - since_secs >= p.give_up_secs =>
            {
                PolicyPhase::Pressing {
                    spraying_since_secs: None,
                }
            }
            PolicyPhase::Pressing {
                spraying_since_secs,
            } => match (spraying, spraying_since_secs) {
                (true, Some(s)) if t_secs - s >= p.release_after_spray_secs => {
                    PolicyPhase::ClenchForRelease { since_secs: t_secs }
                }
                (true, Some(s)) => PolicyPhase::Pressing {
                    spraying_since_secs: Some(s),
                },
                (true, None) => PolicyPhase::Pressing {
                    spraying_since_secs: Some(t_secs),
                },
                (false, _) => PolicyPhase::Pressing {
                    spraying_since_secs: None,
                },
            },
            PolicyPhase::ClenchForRelease { since_secs }
                if shown(&p.release) || t_secs - since_secs >= p.give_up_secs =>
            {
                PolicyPhase::Done
            }
            other => other,
        };
        matches!(
            self.phase,
            PolicyPhase::ClenchForPress { .. } | PolicyPhase::ClenchForRelease { .. }
        )
    }
}
