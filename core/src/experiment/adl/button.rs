//! The push button as a contact model on the plant.

use super::*;

/// The state of the contact at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Contact {
    /// Penetration along the pressing direction (nozzle depression), m; ≤ 0 when not touching.
    pub depth_m: f64,
    /// Offset of the end effector along the cap from the nozzle axis, m.
    pub offset_m: f64,
    /// Normal force the button exerts, N (≥ 0).
    pub normal_n: f64,
    /// Tangential (friction) force on the end effector along `t`, N.
    pub friction_n: f64,
    /// Whether the end effector sticks (friction below its Coulomb limit).
    pub sticking: bool,
    /// Force of the nozzle's side wall along `t` while the end effector is beside the nozzle, N.
    pub wall_n: f64,
}

impl Contact {
    /// Whether the end effector touches the cap.
    pub fn touching(&self) -> bool {
        self.normal_n > 0.0
    }
}

/// The push button as an external force on the plant (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushButton {
    config: ButtonConfig,
    /// Tangential position of the sticking point while in contact, m.
    pub(super) anchor_m: Option<f64>,
    /// The end effector is beside the nozzle, below its top, on this side of the axis (±1).
    beside: Option<f64>,
}

/// Velocity scale of the friction direction before the contact has an anchor, m/s.
const FRICTION_V_SCALE: f64 = 1e-3;
/// Penetration over which the contact damping fades in, m.
const DAMPING_FADE_M: f64 = 1e-4;

impl PushButton {
    /// A button at rest with no contact.
    ///
    /// # Errors
    /// [`AdlError`] if the configuration is invalid.
    pub fn new(config: ButtonConfig) -> Result<Self, AdlError> {
        config.validate()?;
        Ok(Self {
            config,
            anchor_m: None,
            beside: None,
        })
    }

    /// The settings.
    pub fn config(&self) -> &ButtonConfig {
        &self.config
    }

    /// Contact at end-effector position `p_m` moving at `v_m_per_s` (base frame).
    pub fn contact(&self, p_m: &Vec2, v_m_per_s: &Vec2) -> Contact {
        let c = &self.config;
        let (depth, offset) = c.local(p_m);
        if let Some(side) = self.beside {
            // Beside the nozzle column (radius = cap + edge): only its side wall can touch.
            let into_wall = c.cap_half_width_m + c.edge_m - side * offset;
            let wall = if depth > 0.0 && into_wall > 0.0 {
                side * c.stop_n_per_m * into_wall
            } else {
                0.0
            };
            return Contact {
                depth_m: depth,
                offset_m: offset,
                wall_n: wall,
                ..Contact::default()
            };
        }
        let w = c.cap_weight(offset);
        if depth <= 0.0 || w <= 0.0 {
            return Contact {
                depth_m: depth,
                offset_m: offset,
                ..Contact::default()
            };
        }
        let v_n = v_m_per_s.dot(&c.normal());
        let v_t = v_m_per_s.dot(&c.tangent());
        let fade = (depth / DAMPING_FADE_M).min(1.0);
        let normal = (w * (c.elastic_force_n(depth) + c.damping_ns_per_m * v_n * fade)).max(0.0);
        let limit = c.friction * normal;
        let (friction, sticking) = match self.anchor_m {
            Some(a) => {
                let trial = -c.stick_n_per_m * (offset - a);
                if trial.abs() <= limit {
                    (trial, true)
                } else {
                    (limit.copysign(trial), false)
                }
            }
            None => (-limit * (v_t / FRICTION_V_SCALE).tanh(), false),
        };
        Contact {
            depth_m: depth,
            offset_m: offset,
            normal_n: normal,
            friction_n: friction,
            sticking,
            wall_n: 0.0,
        }
    }

    /// Force the button exerts on the end effector, base frame, N.
    pub fn force_n(&self, p_m: &Vec2, v_m_per_s: &Vec2) -> Vec2 {
        let k = self.contact(p_m, v_m_per_s);
        self.config.tangent() * (k.friction_n + k.wall_n) - self.config.normal() * k.normal_n
    }

    /// Moves the friction anchor after a plant step (slip past the Coulomb limit, release when
    /// contact is lost). Call once per plant step with the end-effector state at its end.
    pub fn after_step(&mut self, p_m: &Vec2, v_m_per_s: &Vec2) {
        let (depth, offset) = self.config.local(p_m);
        if depth <= 0.0 {
            self.beside = None;
            self.anchor_m = None;
            return;
        }
        if self.beside.is_some() {
            return;
        }
        if self.config.cap_weight(offset) <= 0.0 {
            // Slid off the cap (or came down beside it): the nozzle springs back up.
            self.beside = Some(if offset >= 0.0 { 1.0 } else { -1.0 });
            self.anchor_m = None;
            return;
        }
        let k = self.contact(p_m, v_m_per_s);
        if !k.touching() {
            self.anchor_m = None;
            return;
        }
        let limit = self.config.friction * k.normal_n;
        let anchor = self.anchor_m.get_or_insert(k.offset_m);
        let stretch = k.offset_m - *anchor;
        let max_stretch = limit / self.config.stick_n_per_m;
        if stretch.abs() > max_stretch {
            *anchor = k.offset_m - max_stretch.copysign(stretch);
        }
    }

    /// Whether the end effector is beside the nozzle, below its top.
    pub fn beside(&self) -> bool {
        self.beside.is_some()
    }

    /// Forgets the contact state (a new run).
    pub fn reset(&mut self) {
        self.anchor_m = None;
        self.beside = None;
    }
}

impl crate::sim::effects::Environment for PushButton {
    fn after_step(&mut self, plant: &crate::sim::plant::Plant) {
        let (p, v) = planar(&plant.ee_pose(), &plant.ee_velocity());
        PushButton::after_step(self, &p, &v);
    }
}

impl ExternalForce for PushButton {
    fn generalized_force(&self, model: &HsaModel, q: &Vec3, q_dot: &Vec3) -> Vec3 {
        let j = model.jacobian(q);
        let pose = model.fk_ee(q);
        let v = j * q_dot;
        let f = self.force_n(&Vec2::new(pose.x_m, pose.y_m), &Vec2::new(v[0], v[1]));
        j.fixed_rows::<2>(0).transpose() * f
    }
}
