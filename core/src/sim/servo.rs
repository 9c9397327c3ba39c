//! What stands between the twist command and the rods' twist on the real robot: the servos'
//! position loop ([`Servo`]), the mechanical play between servo horn and rod ([`Backlash`]) and
//! the rods' delayed strain under a twist change ([`Creep`]).
//!
//! All act per virtual rod on φ (rad). Off by default: a plant without them applies the
//! command to the rods at once, as the controller's model assumes.
//!
//! Invariants: no allocation after construction (the dead-time line holds at most one command
//! per control tick within the dead time, reserved up front for 1 kHz commands), and a
//! non-finite command is refused before it reaches any state.

use std::collections::VecDeque;

use crate::model::Vec2;

/// Position resolution of the Dynamixel servos of the robot: 4096 ticks per revolution.
pub const DYNAMIXEL_TICKS_PER_REV: u32 = 4096;

/// Mechanical play between servo horn and rod twist (a play operator per rod).
///
/// The rod's twist `y` follows the servo angle `x` only once `|x − y|` exceeds half the play:
/// `y ← clamp(y, x − w/2, x + w/2)`. A reversal of `x` by less than `w` leaves `y` unchanged;
/// after a larger reversal `y` trails `x` by `w/2` in the direction of motion.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct BacklashConfig {
    /// Total play `w` of each rod, rad (0 = none).
    pub play_rad: [f64; 2],
}

/// Backlash state: the play operator of [`BacklashConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backlash {
    half_play_rad: Vec2,
    out_rad: Vec2,
}

impl Backlash {
    /// A play operator whose output starts at `initial_rad` (the play centred on it).
    pub fn new(config: &BacklashConfig, initial_rad: Vec2) -> Self {
        Self {
            half_play_rad: Vec2::from(config.play_rad) * 0.5,
            out_rad: initial_rad,
        }
    }

    /// Moves the input to `input_rad` and returns the rods' twist.
    pub fn update(&mut self, input_rad: &Vec2) -> Vec2 {
        for j in 0..2 {
            let r = self.half_play_rad[j];
            self.out_rad[j] = self.out_rad[j].clamp(input_rad[j] - r, input_rad[j] + r);
        }
        self.out_rad
    }

    /// The rods' twist now, rad.
    pub fn output(&self) -> Vec2 {
        self.out_rad
    }
}

/// Delayed strain of the rods under a change of twist (creep and recovery of the printed
/// polyurethane lattice, as a standard linear solid per rod): of a twist change, the part
/// `1 − fraction` reaches the rods' strain at once and the part `fraction` only as a first-order
/// lag of `time_constant_secs`.
///
/// The twist the rod model is given is `x − fraction · (x − s)`, where `x` is the twist after the
/// play and `s ← x + (s − x) e^(−h/τ)` follows it (exact for `x` held over the update). Held
/// long enough, the rod sees `x` itself: creep changes no rest pose, only how fast it is reached.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct CreepConfig {
    /// The delayed part of a twist change, per rod, in [0, 1) (0 = none).
    pub fraction: [f64; 2],
    /// Its time constant, s.
    pub time_constant_secs: f64,
}

/// Creep state: the slowly following twist of [`CreepConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Creep {
    fraction: Vec2,
    time_constant_secs: f64,
    slow_rad: Vec2,
}

impl Creep {
    /// Creep settled at the twist `initial_rad` (held there for long).
    pub fn new(config: &CreepConfig, initial_rad: Vec2) -> Self {
        Self {
            fraction: Vec2::from(config.fraction),
            time_constant_secs: config.time_constant_secs,
            slow_rad: initial_rad,
        }
    }

    /// The slowly following twist `s` now, rad.
    pub fn slow_rad(&self) -> Vec2 {
        self.slow_rad
    }

    /// Sets the slow twist to `rad`: the rods held at that twist for long.
    pub fn hold_at(&mut self, rad: Vec2) {
        self.slow_rad = rad;
    }

    /// Advances by `h_secs` with the input twist `input_rad` (held over the interval) and
    /// returns the twist the rods' strain follows.
    pub fn update(&mut self, input_rad: &Vec2, h_secs: f64) -> Vec2 {
        let keep = (-h_secs / self.time_constant_secs).exp();
        let mut out = *input_rad;
        for j in 0..2 {
            self.slow_rad[j] = input_rad[j] + (self.slow_rad[j] - input_rad[j]) * keep;
            out[j] -= self.fraction[j] * (input_rad[j] - self.slow_rad[j]);
        }
        out
    }
}

/// 2 ms, the fast plant's internal step: the plant takes one Rosenbrock step per servo update.
/// Against 1 ms the iser-2023 replays on the fitted plant differ by < 0.01 mm RMS and the
/// privileged baseline's final errors by < 0.1 mm, at half the cost (`docs/plant.md`).
fn default_servo_step_secs() -> f64 {
    2e-3
}

/// The servos' position loop, as seen from the twist command.
///
/// Per rod, with the goal `g` (the command delayed by `dead_time_secs`, rounded to the nearest
/// of `ticks_per_rev` positions per 2π when set) and the servo angle `x`: no motion while
/// `|g − x| ≤ dead_band_rad`; otherwise `x` moves towards `g` as a first-order lag of time
/// constant `time_constant_secs` (0 = at once), at most `max_speed_rad_per_s` fast (the speed limit
/// of a torque-limited servo under load). Updated every `step_secs`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ServoConfig {
    /// Time constant of the first-order position loop, s (0 = the servo reaches the goal in one
    /// update; the closed-loop bandwidth is `1 / (2π τ)` Hz).
    #[cfg_attr(feature = "serde", serde(default))]
    pub time_constant_secs: f64,
    /// Delay from command to the servo acting on it (bus, firmware), s.
    #[cfg_attr(feature = "serde", serde(default))]
    pub dead_time_secs: f64,
    /// Largest angular speed, rad/s (None = unlimited). Plant files written before the name
    /// said `_per_s` (`max_speed_rad_s`) still read.
    #[cfg_attr(feature = "serde", serde(default, alias = "max_speed_rad_s"))]
    pub max_speed_rad_per_s: Option<f64>,
    /// Torque limit: the twist at which the rod's torsional load equals the servo's stall
    /// torque, rad (None = no torque limit beyond the speed limit). The load is taken as a
    /// torsional spring about the untwisted rod and the servo as a motor on its torque–speed
    /// line, so while twisting further the speed limit falls linearly with the twist,
    /// `max_speed_rad_per_s · (1 − |x| / stall_twist_rad)`, to a stall at this twist; untwisting,
    /// which the load helps, keeps `max_speed_rad_per_s`. Needs `max_speed_rad_per_s`.
    #[cfg_attr(feature = "serde", serde(default))]
    pub stall_twist_rad: Option<f64>,
    /// Goal positions per revolution (None = continuous; the robot's servos: 4096).
    #[cfg_attr(feature = "serde", serde(default))]
    pub ticks_per_rev: Option<u32>,
    /// The servo does not move while within this distance of its goal, rad.
    #[cfg_attr(feature = "serde", serde(default))]
    pub dead_band_rad: f64,
    /// Update period of the servo model (and of the plant's zero-order hold), s.
    #[cfg_attr(feature = "serde", serde(default = "default_servo_step_secs"))]
    pub step_secs: f64,
}

impl Default for ServoConfig {
    /// An ideal servo (every term off) updated every 2 ms.
    fn default() -> Self {
        Self {
            time_constant_secs: 0.0,
            dead_time_secs: 0.0,
            max_speed_rad_per_s: None,
            stall_twist_rad: None,
            ticks_per_rev: None,
            dead_band_rad: 0.0,
            step_secs: default_servo_step_secs(),
        }
    }
}

impl ServoConfig {
    /// The goal position step, rad (`2π / ticks_per_rev`), if quantised.
    pub fn quantum_rad(&self) -> Option<f64> {
        self.ticks_per_rev
            .map(|n| std::f64::consts::TAU / f64::from(n))
    }

    /// `phi_rad` rounded to the nearest goal position the servo can take.
    pub fn quantize(&self, phi_rad: f64) -> f64 {
        match self.quantum_rad() {
            Some(q) => (phi_rad / q).round() * q,
            None => phi_rad,
        }
    }
}

/// Servo state: angle, goal and the dead-time line of commands.
#[derive(Debug, Clone)]
pub struct Servo {
    config: ServoConfig,
    angle_rad: Vec2,
    goal_rad: Vec2,
    /// Commands not yet acted on: (time the servo acts on it, goal).
    line: VecDeque<(f64, Vec2)>,
    t_secs: f64,
}

impl Servo {
    /// A servo at `initial_rad` with that goal, at time 0.
    pub fn new(config: ServoConfig, initial_rad: Vec2) -> Self {
        // One command per millisecond over the dead time at most (controllers tick at ≤ 1 kHz).
        let cap = (config.dead_time_secs * 1e3).ceil() as usize + 4;
        Self {
            config,
            angle_rad: initial_rad,
            goal_rad: Vec2::new(
                config.quantize(initial_rad[0]),
                config.quantize(initial_rad[1]),
            ),
            line: VecDeque::with_capacity(cap),
            t_secs: 0.0,
        }
    }

    /// Settings.
    pub fn config(&self) -> &ServoConfig {
        &self.config
    }

    /// The servo angle now, rad.
    pub fn angle_rad(&self) -> Vec2 {
        self.angle_rad
    }

    /// The goal in force now (delayed and quantised), rad.
    pub fn goal_rad(&self) -> Vec2 {
        self.goal_rad
    }

    /// The servo's clock, s.
    pub fn time_secs(&self) -> f64 {
        self.t_secs
    }

    /// A new goal position sent now; it takes effect after the dead time.
    pub fn command(&mut self, phi_rad: &Vec2) {
        let q = Vec2::new(
            self.config.quantize(phi_rad[0]),
            self.config.quantize(phi_rad[1]),
        );
        if self.config.dead_time_secs > 0.0 {
            self.line
                .push_back((self.t_secs + self.config.dead_time_secs, q));
        } else {
            self.goal_rad = q;
        }
    }

    /// Advances the servo by `h_secs` (one update; `h_secs` at most [`ServoConfig::step_secs`]
    /// for the stated dynamics) and returns its angle.
    pub fn advance(&mut self, h_secs: f64) -> Vec2 {
        let t_end = self.t_secs + h_secs;
        while let Some(&(t_due, g)) = self.line.front() {
            if t_due > t_end + 1e-12 {
                break;
            }
            self.goal_rad = g;
            self.line.pop_front();
        }
        let c = &self.config;
        let gain = if c.time_constant_secs > 0.0 {
            -(-h_secs / c.time_constant_secs).exp_m1()
        } else {
            1.0
        };
        for j in 0..2 {
            let err = self.goal_rad[j] - self.angle_rad[j];
            if err.abs() <= c.dead_band_rad {
                continue;
            }
            let mut d = err * gain;
            if let Some(v) = c.max_speed_rad_per_s {
                let x = self.angle_rad[j];
                let v = match c.stall_twist_rad {
                    // Twisting further, against the rod's torsional load (from x = 0 the
                    // factor is 1 either way).
                    Some(stall) if d * x > 0.0 => v * (1.0 - x.abs() / stall).max(0.0),
                    _ => v,
                };
                d = d.clamp(-v * h_secs, v * h_secs);
            }
            self.angle_rad[j] += d;
        }
        self.t_secs = t_end;
        self.angle_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backlash_ignores_reversals_smaller_than_the_play_and_then_trails_by_half_of_it() {
        let play = 0.2;
        let mut b = Backlash::new(
            &BacklashConfig {
                play_rad: [play, play],
            },
            Vec2::zeros(),
        );
        // Up to 1 rad: the output trails by w/2 once the play is taken up.
        for k in 0..=100 {
            b.update(&Vec2::repeat(f64::from(k) * 0.01));
        }
        assert!((b.output()[0] - (1.0 - play / 2.0)).abs() < 1e-12);
        let held = b.output();
        // A reversal by less than the play changes nothing.
        for x in [0.95, 0.85, 0.81, 0.9, 1.0] {
            assert_eq!(b.update(&Vec2::repeat(x)), held, "input {x}");
        }
        // Reversing further than the play: the output follows, leading by w/2 on the way down.
        let y = b.update(&Vec2::repeat(0.5));
        assert!((y[0] - (0.5 + play / 2.0)).abs() < 1e-12, "{y}");
        assert!((y[1] - (0.5 + play / 2.0)).abs() < 1e-12, "{y}");
    }

    #[test]
    fn creep_passes_the_undelayed_part_of_a_twist_step_at_once_and_the_rest_with_its_time_constant()
    {
        let mut c = Creep::new(
            &CreepConfig {
                fraction: [0.25, 0.0],
                time_constant_secs: 2.0,
            },
            Vec2::zeros(),
        );
        let step = Vec2::new(2.0, 2.0);
        // Right after the step: 1 − f of it (exactly, up to the first millisecond's creep).
        let first = c.update(&step, 1e-3);
        assert!((first[0] - 2.0 * (0.75 + 0.25 * (1.0 - (-5e-4f64).exp()))).abs() < 1e-12);
        // A rod without creep follows at once.
        assert_eq!(first[1], 2.0);
        // After one time constant: 1 − f e^−1 of the step (the updates are exact, any size).
        let mut out = first;
        for _ in 0..1999 {
            out = c.update(&step, 1e-3);
        }
        let expect = 2.0 * (1.0 - 0.25 * (-1.0f64).exp());
        assert!((out[0] - expect).abs() < 1e-9, "{} vs {expect}", out[0]);
        // Held for long, the rod has the input twist: no static offset.
        let held = c.update(&step, 60.0);
        assert!((held[0] - 2.0).abs() < 1e-12 && (c.slow_rad()[0] - 2.0).abs() < 1e-12);
        // Recovery after a long hold is as slow as the creep: a step back leaves f of it.
        let back = c.update(&Vec2::zeros(), 1e-9);
        assert!((back[0] - 0.5).abs() < 1e-8, "{back}");
    }

    #[test]
    fn quantisation_step_is_two_pi_over_4096() {
        let c = ServoConfig {
            ticks_per_rev: Some(DYNAMIXEL_TICKS_PER_REV),
            ..ServoConfig::default()
        };
        let q = c.quantum_rad().unwrap();
        assert!((q - std::f64::consts::TAU / 4096.0).abs() < 1e-18);
        // Values within half a step round to the same position; the next step is q further.
        let base = 1000.0 * q;
        assert_eq!(c.quantize(base + 0.49 * q), c.quantize(base - 0.49 * q));
        assert!((c.quantize(base + 0.51 * q) - c.quantize(base) - q).abs() < 1e-12);
        let mut s = Servo::new(c, Vec2::zeros());
        s.command(&Vec2::new(1.0, 2.0));
        let a = s.advance(1e-3);
        for j in 0..2 {
            let ticks = a[j] / q;
            assert!((ticks - ticks.round()).abs() < 1e-9, "{ticks}");
            assert!((a[j] - [1.0, 2.0][j]).abs() <= q / 2.0 + 1e-12);
        }
    }

    #[test]
    fn step_response_has_the_stated_time_constant() {
        let tau = 0.05;
        let c = ServoConfig {
            time_constant_secs: tau,
            ..ServoConfig::default()
        };
        let mut s = Servo::new(c, Vec2::zeros());
        s.command(&Vec2::new(1.0, -2.0));
        let h = c.step_secs;
        let mut t = 0.0;
        let mut t63 = None;
        while t < 0.5 {
            let a = s.advance(h);
            t += h;
            if t63.is_none() && a[0] >= 1.0 - (-1.0f64).exp() {
                t63 = Some(t);
            }
        }
        let t63 = t63.unwrap();
        // The 63 % rise time equals τ to within one update.
        assert!((t63 - tau).abs() <= h + 1e-12, "t63 = {t63}");
        assert!((s.angle_rad()[1] + 2.0).abs() < 1e-3);
    }

    #[test]
    fn dead_time_delays_and_speed_limit_caps_the_rise() {
        let c = ServoConfig {
            dead_time_secs: 0.15,
            max_speed_rad_per_s: Some(5.7),
            ..ServoConfig::default()
        };
        let mut s = Servo::new(c, Vec2::zeros());
        s.command(&Vec2::new(3.0, 0.0));
        let mut t = 0.0;
        while t < 0.149 {
            s.advance(1e-3);
            t += 1e-3;
        }
        assert_eq!(s.angle_rad()[0], 0.0, "moved before the dead time");
        while t < 0.35 - 1e-9 {
            s.advance(1e-3);
            t += 1e-3;
        }
        // 0.2 s at 5.7 rad/s after the dead time (±1 update).
        assert!((s.angle_rad()[0] - 0.2 * 5.7).abs() <= 5.7e-3 + 1e-9);
    }

    #[test]
    fn a_torque_limit_slows_twisting_towards_the_stall_twist_but_not_untwisting() {
        let (v, stall, h) = (5.0, 4.0, 1e-3);
        let c = ServoConfig {
            max_speed_rad_per_s: Some(v),
            stall_twist_rad: Some(stall),
            ..ServoConfig::default()
        };
        let mut s = Servo::new(c, Vec2::zeros());
        // Rod 1 towards 3 rad, rod 2 towards 5 rad, beyond its stall twist.
        s.command(&Vec2::new(3.0, 5.0));
        for _ in 0..500 {
            s.advance(h);
        }
        // Speed v (1 − x / stall) per update: stall − x shrinks by (1 − v h / stall) each.
        let exact = stall * (1.0 - (1.0 - v * h / stall).powi(500));
        assert!(
            (s.angle_rad()[0] - exact).abs() < 1e-12,
            "{}",
            s.angle_rad()
        );
        // The motor on its torque–speed line: x = stall (1 − e^(−v t / stall)), within 1e-3 rad.
        let t = 0.5;
        assert!((exact - stall * (1.0 - (-v * t / stall).exp())).abs() < 1e-3);
        // Without the torque limit it would be at v t = 2.5 rad; here 1.86.
        assert!(exact < 0.75 * v * t);
        // It reaches 3 rad after stall / v · ln(stall / (stall − 3)) = 1.109 s, not 0.6 s.
        let mut steps = 500;
        while s.angle_rad()[0] < 3.0 - 1e-12 {
            s.advance(h);
            steps += 1;
        }
        let reached = f64::from(steps) * h;
        assert!((reached - stall / v * 4f64.ln()).abs() < 2e-3, "{reached}");
        // The other rod never passes its stall twist (after 11 s it is e^(−13.9) · 4 rad short).
        for _ in 0..10_000 {
            s.advance(h);
        }
        assert!(s.angle_rad()[1] < stall && s.angle_rad()[1] > stall - 1e-5);
        // Untwisting, which the load helps, runs at the full speed: 1 rad in 0.2 s.
        s.command(&Vec2::new(0.0, 0.0));
        for _ in 0..200 {
            s.advance(h);
        }
        assert!((s.angle_rad()[0] - 2.0).abs() < 1e-9, "{}", s.angle_rad());
    }

    #[test]
    fn dead_band_holds_small_goal_changes() {
        let c = ServoConfig {
            dead_band_rad: 0.01,
            ..ServoConfig::default()
        };
        let mut s = Servo::new(c, Vec2::zeros());
        s.command(&Vec2::new(0.009, -0.01));
        s.advance(1e-3);
        assert_eq!(s.angle_rad(), Vec2::zeros());
        s.command(&Vec2::new(0.011, 0.0));
        s.advance(1e-3);
        assert!((s.angle_rad()[0] - 0.011).abs() < 1e-15);
    }
}
