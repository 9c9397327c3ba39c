//! Contact estimation from the tracking error and the model: the end effector held off the
//! attractor against the commanded stiffness.
//!
//! The impedance law compensates gravity and the elastic torques with the model
//! (`τ = J_pᵀ f + G + K`), so with the end effector at rest the only generalized force left to
//! balance the commanded Cartesian force `f = Kp e − Kd ṗ + …` is the environment's: the robot
//! pushes on an obstacle with `f`, and the obstacle pushes back with `−f`. The estimator
//! low-passes `f` (first order, `smoothing_secs`), declares contact when the end effector is
//! slow (`max_speed_m_per_s`: tracking an attractor that moves at the BCI's top speed of
//! 3.6 mm/s lags by ~1 mm, 0.13 N per mm/s with the paper's gains, so 1 mm/s keeps the lag below
//! the threshold) and the filtered force exceeds `min_force_n`, with hysteresis down to
//! `release_force_n`. The pressing direction
//! `atan2(f)` is the estimated contact normal: the direction the stiff axis θ⊥ of an anisotropic
//! preset should take ("visual inspection" made automatic). Friction tilts it by at most
//! `atan(μ)` when the contact is dragged sideways; the filter averages the rest.
//!
//! Model error (a real robot's hysteresis, drift) also holds the end effector off the attractor;
//! `min_force_n` must exceed what it produces in free motion. No allocation.

use crate::model::Vec2;

/// Settings of the contact estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ContactConfig {
    /// Estimate contact at all (off by default).
    pub enabled: bool,
    /// Turn the active anisotropic preset's stiff axis θ⊥ along the estimated normal while in
    /// contact (rate-limited like a preset switch).
    pub orient_stiffness: bool,
    /// Filtered force above which a slow end effector is in contact, N.
    pub min_force_n: f64,
    /// Filtered force below which contact ends, N.
    pub release_force_n: f64,
    /// End-effector speed above which no contact is declared, m/s.
    pub max_speed_m_per_s: f64,
    /// Time constant of the force filter, s.
    pub smoothing_secs: f64,
}

impl Default for ContactConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            orient_stiffness: false,
            min_force_n: 0.4,
            release_force_n: 0.2,
            max_speed_m_per_s: 0.001,
            smoothing_secs: 0.2,
        }
    }
}

impl ContactConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// A message naming the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "contact {name} must be positive and finite, got {v}"
                ))
            }
        };
        pos("min_force_n", self.min_force_n)?;
        pos("release_force_n", self.release_force_n)?;
        pos("max_speed_m_per_s", self.max_speed_m_per_s)?;
        pos("smoothing_secs", self.smoothing_secs)?;
        if self.release_force_n > self.min_force_n {
            return Err(format!(
                "contact release_force_n ({}) must not exceed min_force_n ({})",
                self.release_force_n, self.min_force_n
            ));
        }
        Ok(())
    }
}

/// The present contact estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ContactEstimate {
    /// The end effector is estimated to be pressing on something.
    pub in_contact: bool,
    /// Filtered force the end effector exerts on the environment, base frame, N.
    pub force_n: [f64; 2],
    /// Its magnitude, N.
    pub force_magnitude_n: f64,
    /// Estimated contact normal (pressing direction) from the base x axis, rad, while in contact.
    pub normal_rad: Option<f64>,
}

/// The estimator's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEstimator {
    config: ContactConfig,
    f: Vec2,
    primed: bool,
    estimate: ContactEstimate,
}

impl ContactEstimator {
    /// An estimator with no contact.
    pub fn new(config: ContactConfig) -> Self {
        Self {
            config,
            f: Vec2::zeros(),
            primed: false,
            estimate: ContactEstimate::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &ContactConfig {
        &self.config
    }

    /// The latest estimate.
    pub fn estimate(&self) -> ContactEstimate {
        self.estimate
    }

    /// Forgets the state (after a stop or e-stop).
    pub fn reset(&mut self) {
        *self = Self::new(self.config);
    }

    /// One control tick: `dt_secs` since the last, the controller's Cartesian force `f_n` and
    /// the end-effector velocity.
    pub fn update(
        &mut self,
        dt_secs: f64,
        f_n: &Vec2,
        ee_velocity_m_per_s: &Vec2,
    ) -> ContactEstimate {
        if !(f_n.iter().all(|v| v.is_finite()) && ee_velocity_m_per_s.iter().all(|v| v.is_finite()))
        {
            return self.estimate;
        }
        if self.primed {
            let a = (dt_secs.max(0.0) / self.config.smoothing_secs).min(1.0);
            self.f += (f_n - self.f) * a;
        } else {
            self.f = *f_n;
            self.primed = true;
        }
        let mag = self.f.norm();
        let slow = ee_velocity_m_per_s.norm() <= self.config.max_speed_m_per_s;
        let in_contact = if self.estimate.in_contact {
            mag >= self.config.release_force_n
        } else {
            slow && mag >= self.config.min_force_n
        };
        self.estimate = ContactEstimate {
            in_contact,
            force_n: [self.f[0], self.f[1]],
            force_magnitude_n: mag,
            normal_rad: in_contact.then(|| self.f[1].atan2(self.f[0])),
        };
        self.estimate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_push_is_contact_along_its_direction_with_hysteresis() {
        let mut c = ContactEstimator::new(ContactConfig {
            enabled: true,
            ..ContactConfig::default()
        });
        let dir = 1.31f64;
        let push = |n: f64| Vec2::new(dir.cos(), dir.sin()) * n;
        let still = Vec2::zeros();
        // Free motion: a large force while moving fast is not contact.
        c.update(0.02, &push(2.0), &Vec2::new(0.02, 0.0));
        assert!(!c.estimate().in_contact);
        for _ in 0..100 {
            c.update(0.02, &push(2.0), &still);
        }
        let e = c.estimate();
        assert!(e.in_contact);
        assert!((e.force_magnitude_n - 2.0).abs() < 1e-6);
        assert!((e.normal_rad.unwrap() - dir).abs() < 1e-9);
        // 0.3 N: below the onset threshold, above the release threshold: still in contact.
        for _ in 0..100 {
            c.update(0.02, &push(0.3), &still);
        }
        assert!(c.estimate().in_contact);
        for _ in 0..100 {
            c.update(0.02, &push(0.1), &still);
        }
        assert!(!c.estimate().in_contact);
        assert_eq!(c.estimate().normal_rad, None);
    }
}
