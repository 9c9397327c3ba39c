//! The static scene sent once on `/ws`: workspace, robot geometry, view settings.

use super::*;

/// Static scene: workspace, robot geometry, view settings.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Scene {
    /// Always `"m"`: every coordinate is metres in the robot base frame (x lateral, y from the
    /// base down the hanging robot).
    pub units: String,
    /// Operational workspace polygon (steady-state actuation sweeps), m.
    pub workspace_m: Vec<[f64; 2]>,
    /// The original display's polynomial workspace, m.
    pub workspace_polynomial_m: Vec<[f64; 2]>,
    /// Robot geometry.
    pub robot: RobotGeometry,
    /// Projection view settings.
    pub view: ViewSettings,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// Snapshot rate, Hz.
    pub snapshot_rate_hz: f64,
    /// Server version.
    pub version: String,
}

/// Robot dimensions for drawing.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RobotGeometry {
    /// Proximal cap length, m.
    pub lpc_m: f64,
    /// Deformable length, m.
    pub l_m: f64,
    /// Distal cap length, m.
    pub ldc_m: f64,
    /// Rod outer radius, m.
    pub rod_radius_m: f64,
    /// Platform width × height, m.
    pub platform_size_m: [f64; 2],
    /// Maximum twist, rad.
    pub phi_max_rad: f64,
}

/// How the projection is drawn.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ViewSettings {
    /// Mirror x (the original: robot base x grows to the left on screen).
    pub mirror_x: bool,
    /// Base at the top of the screen (the robot hangs); false draws it at the bottom.
    pub base_at_top: bool,
    /// Half-width of the drawn area around the robot, m (the original: 0.098).
    pub half_extent_m: f64,
    /// Draw the workspace as the polynomial (original) instead of the sweep polygon.
    pub polynomial_workspace: bool,
}

impl Default for ViewSettings {
    fn default() -> Self {
        Self {
            mirror_x: true,
            base_at_top: true,
            half_extent_m: 0.098,
            polynomial_workspace: false,
        }
    }
}

/// The robot's shape as drawn.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RobotFrame {
    /// Both rod centrelines including the caps, m.
    pub rods_m: [Vec<[f64; 2]>; 2],
    /// Platform centre, m.
    pub platform_center_m: [f64; 2],
    /// Platform orientation, rad.
    pub platform_theta_rad: f64,
    /// End-effector position, m.
    pub ee_m: [f64; 2],
    /// End-effector orientation, rad.
    pub ee_theta_rad: f64,
}

impl From<&RobotShape> for RobotFrame {
    fn from(s: &RobotShape) -> Self {
        Self {
            rods_m: s.rods.clone(),
            platform_center_m: s.platform.center_m,
            platform_theta_rad: s.platform.theta_rad,
            ee_m: [s.end_effector.x_m, s.end_effector.y_m],
            ee_theta_rad: s.end_effector.theta_rad,
        }
    }
}
