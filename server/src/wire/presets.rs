//! Impedance presets and contact settings.

use super::*;

/// One impedance preset: `R(θ⊥) diag(k⊥, k∥) R(θ⊥)ᵀ` N/m with isotropic damping.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PresetMsg {
    /// Name (`[a-z0-9_-]`, 1–32 characters).
    #[schema(pattern = "^[a-z0-9_-]{1,32}$")]
    pub name: String,
    /// Stiffness along θ⊥, N/m, in [5, 1500].
    #[schema(minimum = 5.0, maximum = 1500.0)]
    pub k_perp_n_per_m: f64,
    /// Stiffness across θ⊥, N/m, in [5, 1500].
    #[schema(minimum = 5.0, maximum = 1500.0)]
    pub k_par_n_per_m: f64,
    /// Direction of θ⊥ from the base x axis, rad, in [−2π, 2π].
    #[schema(minimum = -6.283185307179586, maximum = 6.283185307179586)]
    pub theta_perp_rad: f64,
    /// Damping, N·s/m, in (0, 20].
    #[schema(exclusive_minimum = 0.0, maximum = 20.0)]
    pub kd_ns_per_m: f64,
}

impl From<&softbci_core::control::StiffnessPreset> for PresetMsg {
    fn from(p: &softbci_core::control::StiffnessPreset) -> Self {
        Self {
            name: p.name.clone(),
            k_perp_n_per_m: p.k_perp_n_per_m,
            k_par_n_per_m: p.k_par_n_per_m,
            theta_perp_rad: p.theta_perp_rad,
            kd_ns_per_m: p.kd_ns_per_m,
        }
    }
}

impl From<&PresetMsg> for softbci_core::control::StiffnessPreset {
    fn from(p: &PresetMsg) -> Self {
        Self::oriented(
            &p.name,
            p.k_perp_n_per_m,
            p.k_par_n_per_m,
            p.theta_perp_rad,
            p.kd_ns_per_m,
        )
    }
}

/// Contact-estimation settings.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ContactSettingsMsg {
    /// Estimate contact.
    pub enabled: bool,
    /// Turn θ⊥ of the active anisotropic preset along the estimated pressing direction.
    pub orient_stiffness: bool,
    /// Filtered force above which a still end effector is in contact, N (release at half), at
    /// least 0.001.
    #[schema(minimum = 0.001)]
    pub min_force_n: f64,
}

/// The impedance presets (`GET /api/presets`).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct PresetsMsg {
    /// Every preset.
    pub presets: Vec<PresetMsg>,
    /// The presets a sustained clench cycles through, in order.
    pub cycle: Vec<String>,
    /// The active preset.
    pub active: Option<String>,
    /// Locked by the experimenter.
    pub locked: bool,
    /// Rate limit of a switch, N/m per s.
    pub rate_n_per_m_per_s: f64,
    /// Contact estimation.
    pub contact: ContactSettingsMsg,
}

/// New presets (`PUT /api/presets`): the whole bank, validated whole.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PresetsRequest {
    /// Every preset (1–16, names unique).
    #[schema(min_items = 1, max_items = 16)]
    pub presets: Vec<PresetMsg>,
    /// The clench cycle (names of presets above).
    #[schema(min_items = 1)]
    pub cycle: Vec<String>,
}

/// Select a preset (`POST /api/presets/select`).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SelectPresetRequest {
    /// Preset name.
    pub name: String,
}

/// Lock or unlock the presets (`PUT /api/presets/lock`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PresetLockRequest {
    /// Locked: no switch (participant or operator) until unlocked.
    pub locked: bool,
}

/// The presets in the state frame.
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
pub struct PresetStateMsg {
    /// The active preset.
    pub active: Option<String>,
    /// Locked.
    pub locked: bool,
    /// Progress of the stiffness toward the active preset (0 … 1) while moving.
    pub transition: Option<f64>,
    /// Fraction of clench labels in the sustained-clench window.
    pub sustained_clench_fraction: f64,
}

/// The contact estimate in the state frame.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct ContactMsg {
    /// In contact.
    pub in_contact: bool,
    /// Filtered force the end effector exerts, base frame, N.
    pub force_n: [f64; 2],
    /// Its magnitude, N.
    pub force_magnitude_n: f64,
    /// Estimated pressing direction, rad (in contact).
    pub normal_rad: Option<f64>,
}
