//! `softbci experiment track`: the simulated robot follows a real run's trajectory, so the plant
//! can be compared with the real robot sample by sample.
//!
//! * `--attractor FILE` (long format `curve,t_s,value_mm`, e.g. `data/robot/privileged_*.csv`):
//!   the impedance controller follows the file's `attractor_x/y` (or `setpoint_x/y`) at 50 Hz;
//!   the RMS is taken against the file's `endeffector_x/y` vertices.
//! * `--actuation FILE` (tidy format, `data/robot/iser-2023/*_tidy.csv`): the plant is driven open
//!   loop by `phi_goal_{1,2}_rad`, each held until the next row; the RMS is taken against
//!   `ee_{x,y}_mm` at the rows where both were measured.
//!
//! `--plant nominal` is the controller's own model; `--plant FILE.toml` adds the effects of
//! [`PlantEffects`] (unknown keys and unphysical values are refused, naming the key). The robot
//! starts at rest (q = q̇ = 0, φ = 0), or with `--start measured` (attractor mode) at rest where
//! the file's first measured end-effector point is, for a run logged mid-session. `--nozzle adl`
//! puts the ADL experiment's push button in the way. An attractor run's `--gains`, `--start` and
//! `--nozzle`, where not given, are its experiment's ([`RunConditions`]). `--rest-pose measured`
//! zeroes the plant at the file's first pose (`auto`, the default, does so for an open-loop
//! replay when the plant file's `[calibration]` asks, as the fitted plant's does);
//! `--rms-window` restricts the RMS to part of the run. `--end-effector none` is the robot
//! without the 25 mm attachment, whose end effector is the platform's top surface (the iser-2023
//! runs).
//!
//! Writes `trace.csv`, `report.json` (no wall-clock data: the same arguments give the same
//! file), and the figures `fig_track` (simulated vs measured x and y), `fig_xy`, `fig_q`,
//! `fig_phi` as SVG and PNG.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;
use softbci_core::control::{ControllerConfig, ImpedanceController, ImpedanceGains};
use softbci_core::experiment::adl::{ButtonConfig, PushButton};
use softbci_core::model::{HsaParams, Vec2};
use softbci_core::sim::effects::{
    EffectPlant, Optional, PlantEffects, RestPose, TrackSample, replay_actuation, settle_at,
    track_attractor_in, twist_for_position,
};
use softbci_core::sim::plant::PlantConfig;

use super::robot_data::{LongCurves, TidyRun, interpolate};
use super::{ExperimentArgs, GainsArg};

mod outputs;
mod steps;
pub use outputs::write_outputs;
pub use steps::{
    FINAL_BEFORE_END_SECS, SETTLE_WITHIN_M, StepComparison, StepsReport, compare_steps, steps_table,
};

/// Which robot: with the BMI runs' 25 mm end-effector attachment, or without (platform top).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndEffectorArg {
    /// What the file's format says: `none` for an `--actuation` replay (the iser-2023 tidy
    /// format, whose pose is the platform's top surface), `attachment` for an `--attractor` run
    /// (the BMI study's long format).
    Auto,
    /// The 3D-printed attachment (18 g, 25 mm): the BMI runs of `data/robot/`.
    Attachment,
    /// No attachment: the end effector is the platform's top surface (`iser-2023/`).
    None,
}

impl EndEffectorArg {
    /// This choice for a run in `--actuation` mode (`actuation`) or `--attractor` mode: `auto`
    /// resolved, the others as given.
    #[must_use]
    pub fn resolve(self, actuation: bool) -> Self {
        match self {
            Self::Auto if actuation => Self::None,
            Self::Auto => Self::Attachment,
            e => e,
        }
    }

    /// The robot's parameters (`auto` unresolved: the attachment's).
    fn params(self) -> HsaParams {
        match self {
            Self::Auto | Self::Attachment => HsaParams::fpu_with_end_effector(),
            Self::None => HsaParams::fpu_without_end_effector(),
        }
    }
}

/// The farthest a zero (`--rest-pose measured`, or `auto` on a plant that asks for it) may move
/// the untwisted robot's rest, m: the rest length differs by about ±1 % from run to run (under
/// 1 mm at the end effector), so a first pose farther off is not a rest-length difference but
/// the wrong robot, most often the wrong `--end-effector` (the attachment is 25 mm long).
pub const ZERO_MAX_M: f64 = 0.005;

/// The rate `track` runs the impedance controller at in attractor mode, Hz: the original node's
/// requested `control_frequency` (it achieved about 41 Hz, which changes no figure; docs/plant.md).
pub const CONTROL_RATE_HZ: f64 = 50.0;

/// `params` with `kg` more at the end effector's frame origin (the attachment's tip, or the
/// platform's top without it): one payload of the summed mass at the mass-weighted centre.
pub fn with_payload(mut params: HsaParams, kg: f64) -> HsaParams {
    if kg > 0.0 {
        let m = params.mpl_kg + kg;
        params.cog_pl_m = params.cog_pl_m.map(|c| c * params.mpl_kg / m);
        params.mpl_kg = m;
    }
    params
}

/// Where a tracking run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StartArg {
    /// At rest: q = q̇ = 0, φ = 0 (a run that began with the robot untwisted).
    Rest,
    /// At rest at the file's first measured end-effector point: the plant is brought there by
    /// the twist whose equilibrium is nearest it, held 5 s through its servo and play, and the
    /// controller's last command is that twist (a run logged mid-session, as the ADL run).
    Measured,
}

/// The robot's rest pose in a tracking run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RestPoseArg {
    /// What the plant file's `[calibration] rest_pose` asks, for an open-loop replay
    /// (`--actuation`, whose runs begin at rest) with a pose measured within 0.1 s of its start;
    /// the plant's own otherwise (a long-format file does not say whether its run began at rest).
    Auto,
    /// The plant's own (its parameters and rest-strain offsets).
    Plant,
    /// The file's first measured pose, taken as the run's zero: the plant's rest shear and axial
    /// strain offsets are moved so the untwisted robot rests there (a run that began at rest;
    /// the rest length differs by about ±1 % from run to run).
    Measured,
}

impl RestPoseArg {
    /// `effects` zeroed as this option asks, for the robot `params`, in an open-loop replay or
    /// not, given the file's first measured pose; returns the effects and the rest pose used
    /// (`Plant` or `Measured`). An open-loop replay's effects are first
    /// [`PlantEffects::for_open_loop_replay`]'s (its own dead time, if the calibration gives one).
    ///
    /// # Errors
    /// `measured` without a first measured pose, a first pose more than [`ZERO_MAX_M`] from
    /// where the untwisted plant rests (naming `--end-effector`), or a zero the plant cannot
    /// reach (naming the pose and how to skip it).
    pub fn apply(
        self,
        effects: &PlantEffects,
        params: &HsaParams,
        open_loop: bool,
        first: Option<[f64; 2]>,
    ) -> anyhow::Result<(PlantEffects, Self)> {
        let effects = &if open_loop {
            effects.for_open_loop_replay()
        } else {
            *effects
        };
        let zero = match self {
            Self::Plant => None,
            Self::Auto if !(open_loop && effects.rest_pose() == RestPose::Measured) => None,
            Self::Auto => first,
            Self::Measured => Some(
                first
                    .context("--rest-pose measured: the file has no measured pose at its start")?,
            ),
        };
        let Some(p) = zero else {
            return Ok((*effects, Self::Plant));
        };
        let what = format!(
            "zeroing the plant at the file's first measured pose ({:.2}, {:.2}) mm \
             (--rest-pose {}; `plant` keeps the plant's own)",
            p[0] * 1e3,
            p[1] * 1e3,
            match self {
                Self::Auto => "auto, as the plant file's [calibration] asks",
                Self::Plant | Self::Measured => "measured",
            }
        );
        let own = effects.rest_position_m(params).context(what.clone())?;
        let off = (Vec2::from(p) - own).norm();
        if off > ZERO_MAX_M {
            bail!(
                "{what}: that pose is {:.1} mm from where the untwisted plant rests ({:.1}, {:.1}) \
                 mm, more than the {:.0} mm a zero may move it (the rest length differs by about \
                 1 % from run to run): is the end effector right? (`--end-effector none` for a \
                 run without the 25 mm attachment, as the iser-2023 runs)",
                off * 1e3,
                own.x * 1e3,
                own.y * 1e3,
                ZERO_MAX_M * 1e3
            );
        }
        let (zeroed, _) = effects
            .zeroed_at_rest(params, Vec2::from(p))
            .context(what)?;
        Ok((zeroed, Self::Measured))
    }
}

/// A nozzle for the end effector to press in a tracking run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NozzleArg {
    /// Nothing to touch.
    None,
    /// The push button of `softbci experiment adl` (cap at (5, 150) mm pressed along 1.31 rad,
    /// 300 N/m over 3 mm of travel, a hard stop, friction 0.5), its cap where the plant file's
    /// `[calibration] nozzle_centre_m` says the run's nozzle was if it says so
    /// (`--plant fitted` does), or at `--nozzle-centre-mm`.
    Adl,
}

/// What `follow_attractor` does besides following: where it starts, where it takes the RMS,
/// what the end effector can touch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowOptions {
    /// Where the robot starts.
    pub start: StartArg,
    /// The RMS over this window of the file's time only, s.
    pub window: Option<[f64; 2]>,
    /// A nozzle to press.
    pub nozzle: Option<ButtonConfig>,
}

impl FollowOptions {
    /// From rest, the whole run, nothing to touch.
    pub const PLAIN: Self = Self {
        start: StartArg::Rest,
        window: None,
        nozzle: None,
    };
}

/// How far a followed run's first measured end-effector point may be from the untwisted
/// robot's end effector (the controller's model, as `--end-effector` and `--payload-kg` give
/// it) for the run to count as begun at rest, m. A run that began at rest is within the rest
/// length's ±1 % and the plots' digitisation (about 2 mm); the ADL run, logged 379 s into its
/// session, starts 55 mm away.
pub const AT_REST_WITHIN_M: f64 = 0.010;

/// The conditions an `--attractor` run is followed under: each as given on the command line,
/// else as the file's run had them.
///
/// The BMI study's files say which experiment they are in their name (`data/robot/README.md`:
/// `privileged_…`, `adl_…`; the paper's plot scripts call the ADL run `hairspray`), and its
/// experiments differ in the controller and the rig:
/// - gains: `run` (the launch file's R(75°) diag(500, 200) N/m) for an ADL run, the 300·I N/m
///   of the setpoint experiments (`isotropic`: the privileged baseline and the BCI runs,
///   `spec/bmi-pipeline.md`) otherwise. For the ADL run the data README names the paper's
///   R(1.31) diag(500, 50) instead; `docs/plant.md` ("The ADL run's approach in the fit") shows
///   the two BMI runs agree with each other only under the launch file's, so that is the
///   default and `--gains paper` the alternative;
/// - nozzle: the ADL task's push button for an ADL run (its cap where the plant file's
///   calibration places it), none otherwise;
/// - start: at rest, unless the file's first measured point is more than
///   [`AT_REST_WITHIN_M`] from where the untwisted robot's end effector is (a run logged
///   mid-session), then there ([`StartArg::Measured`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunConditions {
    /// The controller's gains.
    pub gains: GainsArg,
    /// Where the robot starts.
    pub start: StartArg,
    /// What the end effector can press.
    pub nozzle: NozzleArg,
    /// Whether the file's name marks it as an ADL run (`adl…`, or `…hairspray…` as the paper's
    /// plot scripts name it).
    pub adl_run: bool,
    /// The file's first measured end-effector point's distance from the untwisted robot's end
    /// effector, mm (None without a measured end effector).
    pub first_point_from_rest_mm: Option<f64>,
    /// Which of `gains`, `start`, `nozzle` the file decided (not given on the command line).
    pub from_file: Vec<&'static str>,
}

impl RunConditions {
    /// The conditions of following `path` (read as `curves`) for a robot of `params`, with
    /// `gains`, `start` and `nozzle` where given and the file's run's where not.
    ///
    /// # Errors
    /// A rest pose the nominal model cannot compute.
    pub fn given(
        path: &Path,
        curves: &LongCurves,
        params: &HsaParams,
        gains: Option<GainsArg>,
        start: Option<StartArg>,
        nozzle: Option<NozzleArg>,
    ) -> anyhow::Result<Self> {
        let adl_run = path.file_name().is_some_and(|n| {
            let n = n.to_string_lossy().to_ascii_lowercase();
            n.starts_with("adl") || n.contains("hairspray")
        });
        let first_point_from_rest_mm = match curves.first_end_effector() {
            Some(p) => {
                let rest = PlantEffects::default()
                    .rest_position_m(params)
                    .context("the untwisted robot's end effector")?;
                Some((Vec2::from(p) - rest).norm() * 1e3)
            }
            None => None,
        };
        let (run_gains, run_nozzle) = if adl_run {
            (GainsArg::Run, NozzleArg::Adl)
        } else {
            (GainsArg::Isotropic, NozzleArg::None)
        };
        let run_start = match first_point_from_rest_mm {
            Some(d) if d > AT_REST_WITHIN_M * 1e3 => StartArg::Measured,
            _ => StartArg::Rest,
        };
        // Each option as given, else the run's, noting which the file decided.
        fn or_run<T>(given: Option<T>, run: T, name: &'static str, from: &mut Vec<&str>) -> T {
            given.unwrap_or_else(|| {
                from.push(name);
                run
            })
        }
        let mut from_file = Vec::new();
        let gains = or_run(gains, run_gains, "gains", &mut from_file);
        let start = or_run(start, run_start, "start", &mut from_file);
        let nozzle = or_run(nozzle, run_nozzle, "nozzle", &mut from_file);
        Ok(Self {
            gains,
            start,
            nozzle,
            adl_run,
            first_point_from_rest_mm,
            from_file,
        })
    }

    /// One line on what the file decided, for the console (None if the command line gave all).
    #[must_use]
    pub fn describe(&self) -> Option<String> {
        if self.from_file.is_empty() {
            return None;
        }
        let run = if self.adl_run {
            "an ADL run (the file's name starts with `adl` or has `hairspray`)"
        } else {
            "a setpoint run (the file's name neither starts with `adl` nor has `hairspray`)"
        };
        let mut parts = Vec::new();
        if self.from_file.contains(&"gains") {
            parts.push(format!("--gains {}", crate::wire::name_of(&self.gains)));
        }
        if self.from_file.contains(&"nozzle") {
            parts.push(format!("--nozzle {}", crate::wire::name_of(&self.nozzle)));
        }
        if self.from_file.contains(&"start") {
            let at = self
                .first_point_from_rest_mm
                .map_or(String::from("the file has no measured end effector"), |d| {
                    format!(
                        "its first measured point is {d:.1} mm from the untwisted robot's end effector"
                    )
                });
            parts.push(format!(
                "--start {} ({at})",
                crate::wire::name_of(&self.start)
            ));
        }
        Some(format!(
            "run conditions from the file, {run}: {} (give the option to choose otherwise)",
            parts.join(", ")
        ))
    }
}

/// How long [`StartArg::Measured`] holds the start twist before the run, s.
pub const SETTLE_SECS: f64 = 5.0;

/// Options of `softbci experiment track`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrackArgs {
    /// track: follow this attractor trajectory (long `curve,t_s,value_mm`: `attractor_x/y`, or
    /// `setpoint_x/y`); the gains are `--gains`.
    #[arg(long, value_name = "FILE", conflicts_with = "actuation")]
    pub attractor: Option<PathBuf>,
    /// track: drive the plant open loop by this twist trajectory (iser-2023 tidy CSV).
    #[arg(long, value_name = "FILE")]
    pub actuation: Option<PathBuf>,
    /// The simulated plant of every experiment: `nominal` (the controller's model), `fitted`
    /// (`config/plant-fitted.toml`) or a plant-effects TOML file (`docs/plant.md`).
    #[arg(long, value_name = "nominal|fitted|FILE", default_value = "nominal")]
    pub plant: String,
    /// track: the same run, with the same options, on a second plant (`nominal`, `fitted` or a
    /// plant file): its RMS and how many times closer `--plant` is to the measured end effector
    /// (`report.json` `comparison`), its trace in `trace-compare.csv` and its path in
    /// `fig_track`; e.g. `--plant fitted --compare nominal` on a run the fit did not see.
    #[arg(long, value_name = "nominal|fitted|FILE")]
    pub compare: Option<String>,
    /// track: end effector of the robot (`auto`: none for an `--actuation` replay, the
    /// attachment for an `--attractor` run).
    #[arg(long, value_enum, default_value = "auto")]
    pub end_effector: EndEffectorArg,
    /// track: a payload at the end effector, kg (added to the attachment's 18 g; the plant and
    /// the controller's model both carry it).
    #[arg(long, value_name = "KG", default_value_t = 0.0)]
    pub payload_kg: f64,
    /// track --attractor: where the robot starts (default: where the run started, see
    /// `RunConditions`: at rest, or where the file's first measured point is if that is more
    /// than 10 mm from the untwisted robot's end effector).
    #[arg(long, value_enum)]
    pub start: Option<StartArg>,
    /// track --attractor: a nozzle the end effector can press (default: the ADL task's for an
    /// ADL run, a file named `adl…` or `…hairspray…`, whose run pressed one; else none).
    #[arg(long, value_enum)]
    pub nozzle: Option<NozzleArg>,
    /// track --attractor --nozzle adl: the centre of the nozzle's cap at rest, mm (default: the
    /// plant file's `[calibration] nozzle_centre_m`, else (5, 150)).
    #[arg(long, value_name = "X,Y", value_delimiter = ',')]
    pub nozzle_centre_mm: Option<Vec<f64>>,
    /// track: take the RMS over `START,END` seconds of the file's time only (e.g. `0,74` for
    /// the ADL run before its nozzle contact, which `track` does not simulate).
    #[arg(long, value_name = "START,END", value_delimiter = ',')]
    pub rms_window: Option<Vec<f64>>,
    /// track: the robot's rest pose: the plant's own, or the file's first measured pose (the
    /// run's zero; for a run that began at rest); `auto` does what the plant file's
    /// `[calibration]` asks for an open-loop replay.
    #[arg(long, value_enum, default_value = "auto")]
    pub rest_pose: RestPoseArg,
    /// fit-plant: the folder of the iser-2023 tidy runs.
    #[arg(
        long,
        value_name = "DIR",
        default_value = "../shared/data/robot/iser-2023"
    )]
    pub iser_dir: PathBuf,
    /// fit-plant: the run held out of the fit (checked, not fitted).
    #[arg(long, value_name = "ID", default_value = "20230925_113825")]
    pub holdout: String,
    /// fit-plant: coordinate-search passes over the parameters.
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub fit_sweeps: usize,
    /// fit-plant: passes after those over a narrow bracket around each value (±5 % of its
    /// bounds' span), to resolve it finer than the coarse passes do.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub fit_polish: usize,
    /// fit-plant: a BMI-study run (long format, with the end-effector attachment) whose
    /// attractor the fitted plant also follows in closed loop, counted as one more run of the
    /// objective; `none` fits the iser-2023 replays alone.
    #[arg(
        long,
        value_name = "FILE|none",
        default_value = "../shared/data/robot/privileged_20231030_181558.csv"
    )]
    pub fit_closed_loop: String,
    /// fit-plant: a BMI-study run that pressed a nozzle (long format, with the attachment),
    /// followed from its first measured point with `--nozzle adl`: after the plant's fit, with
    /// the plant fixed, its contact fixes where the nozzle was (`[calibration]
    /// nozzle_centre_m`, which `track --nozzle adl` uses); `none` leaves the nozzle out.
    #[arg(
        long,
        value_name = "FILE|none",
        default_value = "../shared/data/robot/adl_20231031_203004.csv"
    )]
    pub fit_contact: String,
    /// fit-plant: the part of the `--fit-contact` run fitted, s (the ADL run's contact).
    #[arg(long, value_name = "START,END", value_delimiter = ',', default_values_t = [74.0, 104.0])]
    pub fit_contact_window: Vec<f64>,
    /// fit-plant: the part of the `--fit-contact` run before its contact, `START,END` s, whose
    /// RMS counts as one more run of the plant's objective (the run followed from its first
    /// measured point with the ADL task's nozzle, under `--fit-contact-gains`); it must end by
    /// the start of `--fit-contact-window`. `none` leaves it out: the run then only places the
    /// nozzle.
    #[arg(long, value_name = "START,END|none", default_value = "0,74")]
    pub fit_contact_approach: String,
    /// fit-plant: the gains the `--fit-contact` run is followed with.
    #[arg(long, value_enum, default_value = "run")]
    pub fit_contact_gains: GainsArg,
    /// fit-plant: how many runs the closed loop counts as in the objective's mean (1: as one
    /// replay; more weighs the closed-loop behaviour against the open-loop replays).
    #[arg(long, value_name = "W", default_value_t = 1.0)]
    pub fit_closed_loop_weight: f64,
    /// fit-plant: when a replay is zeroed at its run's first measured pose: `none`, `after` the
    /// fit (the written file asks for it), or `during` the fit as well.
    #[arg(long, value_enum, default_value = "after")]
    pub fit_zero: super::fit_plant::FitZero,
    /// fit-plant: the parameters fitted, comma-separated plant-file keys (`[0]`/`[1]` for one
    /// rod, no index for both alike); see docs/plant.md for the list and bounds.
    #[arg(
        long,
        value_name = "KEY,...",
        value_delimiter = ',',
        default_values_t = super::fit_plant::DEFAULT_FIT_PARAMS.map(String::from)
    )]
    pub fit_params: Vec<String>,
}

/// Parses a plant-effects TOML text (the keys of [`PlantEffects`]) and validates it.
///
/// # Errors
/// A TOML error (with its line, naming an unknown key) or the unphysical key.
pub fn parse_plant(text: &str) -> anyhow::Result<PlantEffects> {
    let effects: PlantEffects = toml::from_str(text).map_err(|e| anyhow::anyhow!("{e}"))?;
    effects.validate()?;
    Ok(effects)
}

/// `config/plant-fitted.toml`, the fit `softbci experiment fit-plant` wrote (compiled in, so
/// `fitted` works wherever the binary runs).
pub const FITTED_PLANT_TOML: &str = include_str!("../../../config/plant-fitted.toml");

/// The plant named by `--plant` or `[sim] plant`: `nominal`, `fitted` or a plant file.
///
/// # Errors
/// If the file cannot be read or is refused by [`parse_plant`].
pub fn load_plant(arg: &str) -> anyhow::Result<PlantEffects> {
    match arg {
        "nominal" => return Ok(PlantEffects::default()),
        "fitted" => {
            return parse_plant(FITTED_PLANT_TOML).context("config/plant-fitted.toml");
        }
        _ => {}
    }
    let path = Path::new(arg);
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_plant(&text).with_context(|| format!("plant file {}", path.display()))
}

/// RMS distance between the simulated and the measured end effector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RmsError {
    /// RMS of x_sim − x_measured, mm.
    pub x_mm: f64,
    /// RMS of y_sim − y_measured, mm.
    pub y_mm: f64,
    /// RMS distance `sqrt(rms_x² + rms_y²)`, mm.
    pub distance_mm: f64,
    /// Measured samples compared (x and y together).
    pub samples: usize,
}

impl RmsError {
    fn of(dx: &[f64], dy: &[f64]) -> Option<Self> {
        if dx.is_empty() || dy.is_empty() {
            return None;
        }
        let rms = |d: &[f64]| (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        let (x, y) = (rms(dx) * 1e3, rms(dy) * 1e3);
        Some(Self {
            x_mm: x,
            y_mm: y,
            distance_mm: x.hypot(y),
            samples: dx.len().max(dy.len()),
        })
    }
}

/// `report.json` of a track run.
#[derive(Debug, Clone, Serialize)]
pub struct TrackReport {
    /// Format tag.
    pub schema: &'static str,
    /// `attractor` or `actuation`.
    pub mode: &'static str,
    /// The input file.
    pub input: String,
    /// `attractor` or `setpoint` (attractor mode).
    pub followed: Option<&'static str>,
    /// `nominal` or the plant file.
    pub plant: String,
    /// The effects in force.
    pub effects: PlantEffects,
    /// End effector (`auto` resolved).
    pub end_effector: EndEffectorArg,
    /// Payload at the end effector beyond the attachment, kg.
    pub payload_kg: f64,
    /// Gains preset (attractor mode).
    pub gains: Option<GainsArg>,
    /// Where the robot started (attractor mode; an actuation replay starts at rest).
    pub start: StartArg,
    /// The conditions of an attractor run, and which of them the file decided.
    pub conditions: Option<RunConditions>,
    /// The rest pose used: `plant` (its own) or `measured` (the file's first measured pose;
    /// `effects` then holds the moved rest-strain offsets).
    pub rest_pose: RestPoseArg,
    /// The `--rest-pose` asked for (`auto`: the plant file's calibration decided).
    pub rest_pose_option: RestPoseArg,
    /// Control rate (attractor mode) or mean row rate (actuation), Hz.
    pub rate_hz: f64,
    /// First sample time, s.
    pub t_start_secs: f64,
    /// Last sample time, s.
    pub t_end_secs: f64,
    /// Samples in the trace.
    pub samples: usize,
    /// RMS distance to the file's measured end effector (None if it has none), over
    /// `rms_window_secs` if set.
    pub rms: Option<RmsError>,
    /// The time window of the RMS, s (None: the whole run).
    pub rms_window_secs: Option<[f64; 2]>,
    /// The nozzle the end effector could press (attractor mode).
    pub nozzle: Option<ButtonConfig>,
    /// Mean distance of the simulated end effector from the attractor over the last 10 % of
    /// the run, mm (attractor mode).
    pub final_attractor_error_mm: Option<f64>,
    /// Rows of the file left out before the first and after the last twist command (actuation
    /// mode; see [`TidyRun::parse`]).
    pub rows_without_command: Option<[usize; 2]>,
    /// Per setpoint step, simulated against real (a run that followed `setpoint_x/y`).
    pub steps: Option<StepsReport>,
    /// The same run on the `--compare` plant (None without one).
    pub comparison: Option<TrackComparison>,
}

/// The same run on the `--compare` plant, with the same options.
#[derive(Debug, Clone, Serialize)]
pub struct TrackComparison {
    /// `nominal`, `fitted` or the plant file.
    pub plant: String,
    /// Its effects in force (after its own rest-pose calibration).
    pub effects: PlantEffects,
    /// The rest pose it used.
    pub rest_pose: RestPoseArg,
    /// Its RMS distance to the file's measured end effector, over the same window.
    pub rms: Option<RmsError>,
    /// Its RMS distance over `--plant`'s: above 1, `--plant` is that many times closer to the
    /// measured end effector (None without an RMS, or if `--plant`'s is zero).
    pub closer_by: Option<f64>,
    /// Its mean distance from the attractor over the last 10 % of the run, mm (attractor mode).
    pub final_attractor_error_mm: Option<f64>,
    /// Its setpoint steps (a run that followed `setpoint_x/y`).
    pub steps: Option<StepsReport>,
}

impl TrackComparison {
    fn of(this: &TrackReport, other: &TrackReport) -> Self {
        let closer_by = match (this.rms, other.rms) {
            (Some(a), Some(b)) if a.distance_mm > 0.0 => Some(b.distance_mm / a.distance_mm),
            _ => None,
        };
        Self {
            plant: other.plant.clone(),
            effects: other.effects,
            rest_pose: other.rest_pose,
            rms: other.rms,
            closer_by,
            final_attractor_error_mm: other.final_attractor_error_mm,
            steps: other.steps.clone(),
        }
    }
}

/// A finished track run.
#[derive(Debug, Clone)]
pub struct TrackRun {
    /// The report.
    pub report: TrackReport,
    /// The trace, one sample per control tick or file row.
    pub samples: Vec<TrackSample>,
    /// The measured end effector at each sample (where the file has it), m.
    pub measured_m: Vec<Option<[f64; 2]>>,
    /// The same run on the `--compare` plant.
    pub compared: Option<Box<TrackRun>>,
}

/// Runs `track` without writing anything: on `--plant`, and on `--compare` if given.
///
/// # Errors
/// Bad options or input files, or a failed simulation.
pub fn simulate(args: &ExperimentArgs) -> anyhow::Result<TrackRun> {
    // The conditions and the nozzle are the run's, so a `--compare` plant has the same ones.
    let plant = load_plant(&args.track.plant)?;
    let conditions = run_conditions(args)?;
    let nozzle_arg = conditions
        .as_ref()
        .map_or(args.track.nozzle.unwrap_or(NozzleArg::None), |c| c.nozzle);
    let nozzle = nozzle_of(&args.track, nozzle_arg, &plant)?;
    let mut run = simulate_on(args, &args.track.plant, &plant, conditions.as_ref(), nozzle)?;
    if let Some(other) = &args.track.compare {
        let compared = load_plant(other)
            .and_then(|plant| simulate_on(args, other, &plant, conditions.as_ref(), nozzle))
            .with_context(|| format!("--compare {other}"))?;
        run.report.comparison = Some(TrackComparison::of(&run.report, &compared.report));
        run.compared = Some(Box::new(compared));
    }
    Ok(run)
}

/// The conditions of an `--attractor` run ([`RunConditions::given`] the command line's
/// options; None for an `--actuation` replay).
///
/// # Errors
/// An unreadable file, a payload out of range, or a rest pose the model cannot compute.
pub fn run_conditions(args: &ExperimentArgs) -> anyhow::Result<Option<RunConditions>> {
    let t = &args.track;
    let Some(path) = t.attractor.as_deref() else {
        return Ok(None);
    };
    let curves = LongCurves::read(path)?;
    let params = with_payload(t.end_effector.resolve(false).params(), payload_kg(t)?);
    RunConditions::given(path, &curves, &params, args.gains, t.start, t.nozzle).map(Some)
}

/// `--payload-kg`, checked.
fn payload_kg(t: &TrackArgs) -> anyhow::Result<f64> {
    if !(t.payload_kg.is_finite() && (0.0..=1.0).contains(&t.payload_kg)) {
        bail!("--payload-kg {}: must be in [0, 1] kg", t.payload_kg);
    }
    Ok(t.payload_kg)
}

/// The nozzle `nozzle` (None for none): the ADL task's push button, its cap centred at
/// `--nozzle-centre-mm` if given, else where `plant`'s `[calibration]` says the run's nozzle
/// was (`nozzle_centre_m`, fitted by `fit-plant`), else at the task's (5, 150) mm.
///
/// # Errors
/// A centre without `--nozzle adl`, a malformed or unusable centre, or a nozzle on an
/// `--actuation` replay.
pub fn nozzle_of(
    t: &TrackArgs,
    nozzle: NozzleArg,
    plant: &PlantEffects,
) -> anyhow::Result<Option<ButtonConfig>> {
    let nozzle = match (nozzle, t.nozzle_centre_mm.as_deref()) {
        (NozzleArg::None, None) => None,
        (NozzleArg::None, Some(_)) => bail!("--nozzle-centre-mm needs --nozzle adl"),
        (NozzleArg::Adl, c) => {
            let mut b = ButtonConfig::default();
            match c {
                None => {
                    if let Some(c) = plant.calibration.and_then(|c| c.nozzle_centre_m) {
                        b.centre_m = c;
                    }
                }
                Some(&[x, y]) if x.is_finite() && y.is_finite() => {
                    b.centre_m = [x * 1e-3, y * 1e-3];
                }
                Some(c) => bail!("--nozzle-centre-mm {c:?}: give X,Y in mm"),
            }
            PushButton::new(b).context("--nozzle")?;
            Some(b)
        }
    };
    if nozzle.is_some() && t.actuation.is_some() {
        bail!("--nozzle is for --attractor runs (an --actuation replay has no contact)");
    }
    Ok(nozzle)
}

/// Runs `track` on `plant_effects`, the plant `plant_arg` names (as `--plant` does), with the
/// nozzle `nozzle`.
fn simulate_on(
    args: &ExperimentArgs,
    plant_arg: &str,
    plant_effects: &PlantEffects,
    conditions: Option<&RunConditions>,
    nozzle: Option<ButtonConfig>,
) -> anyhow::Result<TrackRun> {
    let t = &args.track;
    let window = match t.rms_window.as_deref() {
        None => None,
        Some(&[a, b]) if a.is_finite() && b.is_finite() && a < b => Some([a, b]),
        Some(w) => bail!("--rms-window {w:?}: give START,END seconds with START < END"),
    };
    let end_effector = t.end_effector.resolve(t.actuation.is_some());
    let params = with_payload(end_effector.params(), payload_kg(t)?);
    let plant_name = plant_arg.to_string();
    match (&t.attractor, &t.actuation, conditions) {
        (Some(path), None, Some(c)) => {
            let curves = LongCurves::read(path)?;
            if t.rest_pose == RestPoseArg::Measured && c.start == StartArg::Measured {
                let why = if c.from_file.contains(&"start") {
                    format!(
                        " (the run's start, its first measured point being more than {:.0} mm \
                         from rest; --start rest to start it at rest)",
                        AT_REST_WITHIN_M * 1e3
                    )
                } else {
                    String::new()
                };
                bail!(
                    "--rest-pose measured is for a run that began at rest, not --start measured{why}"
                );
            }
            let (effects, rest_pose) =
                t.rest_pose
                    .apply(plant_effects, &params, false, curves.first_end_effector())?;
            let mut plant = EffectPlant::new(&params, PlantConfig::FAST, &effects)?;
            let (stem, _, _) = curves.target()?;
            let rate = CONTROL_RATE_HZ;
            let (samples, rms) = follow_attractor(
                &curves,
                &mut plant,
                params,
                c.gains.gains()?,
                rate,
                &FollowOptions {
                    start: c.start,
                    window,
                    nozzle,
                },
            )
            .with_context(|| path.display().to_string())?;
            let measured_m = samples
                .iter()
                .map(|s| curves.end_effector_at(s.t_secs))
                .collect();
            let steps = compare_steps(&curves, &samples);
            let tail = &samples[samples.len() * 9 / 10..];
            let final_err = tail
                .iter()
                .filter_map(|s| s.attractor_m.map(|a| (a - s.ee.position()).norm()))
                .sum::<f64>()
                / tail.len().max(1) as f64;
            Ok(TrackRun {
                report: TrackReport {
                    schema: "softbci.track.v8",
                    mode: "attractor",
                    input: path.display().to_string(),
                    followed: Some(stem),
                    plant: plant_name,
                    effects,
                    end_effector,
                    payload_kg: t.payload_kg,
                    gains: Some(c.gains),
                    start: c.start,
                    conditions: Some(c.clone()),
                    rest_pose,
                    rest_pose_option: t.rest_pose,
                    rate_hz: rate,
                    t_start_secs: samples.first().map_or(0.0, |s| s.t_secs),
                    t_end_secs: samples.last().map_or(0.0, |s| s.t_secs),
                    samples: samples.len(),
                    rms,
                    rms_window_secs: window,
                    nozzle,
                    final_attractor_error_mm: Some(final_err * 1e3),
                    rows_without_command: None,
                    steps,
                    comparison: None,
                },
                samples,
                measured_m,
                compared: None,
            })
        }
        (None, Some(path), _) => {
            if t.start == Some(StartArg::Measured) {
                bail!(
                    "--start measured is for --attractor runs; an --actuation replay starts at rest"
                );
            }
            if let Some(g) = args.gains {
                bail!(
                    "--gains {} is for --attractor runs; an --actuation replay has no controller",
                    crate::wire::name_of(&g)
                );
            }
            let run = TidyRun::read(path)?;
            let (effects, rest_pose) =
                t.rest_pose
                    .apply(plant_effects, &params, true, run.rest_pose_m())?;
            let mut plant = EffectPlant::new(&params, PlantConfig::FAST, &effects)?;
            let (samples, rms) = replay_tidy(&run, &mut plant, window)?;
            let t0 = run.t_secs[0];
            let t1 = run.t_secs[run.t_secs.len() - 1];
            Ok(TrackRun {
                report: TrackReport {
                    schema: "softbci.track.v8",
                    mode: "actuation",
                    input: path.display().to_string(),
                    followed: None,
                    plant: plant_name,
                    effects,
                    end_effector,
                    payload_kg: t.payload_kg,
                    gains: None,
                    start: StartArg::Rest,
                    conditions: None,
                    rest_pose,
                    rest_pose_option: t.rest_pose,
                    rate_hz: (run.t_secs.len() - 1) as f64 / (t1 - t0),
                    t_start_secs: t0,
                    t_end_secs: t1,
                    samples: samples.len(),
                    rms,
                    rms_window_secs: window,
                    nozzle: None,
                    final_attractor_error_mm: None,
                    rows_without_command: Some(run.rows_without_command),
                    steps: None,
                    comparison: None,
                },
                samples,
                measured_m: run.ee_m,
                compared: None,
            })
        }
        (None, None, _) => bail!("track needs --attractor FILE or --actuation FILE"),
        (Some(_), Some(_), _) => bail!("give one of --attractor and --actuation"),
        (Some(_), None, None) => bail!("an --attractor run needs its conditions"),
    }
}

/// Drives `plant` open loop from rest by the run's twist commands (each held over its row);
/// returns the trace and the RMS distance to the run's measured pose at the rows inside
/// `window` if given (None without one).
///
/// # Errors
/// A failed simulation.
pub fn replay_tidy(
    run: &TidyRun,
    plant: &mut EffectPlant,
    window: Option<[f64; 2]>,
) -> anyhow::Result<(Vec<TrackSample>, Option<RmsError>)> {
    let samples = replay_actuation(plant, &run.rows())?;
    let (mut dx, mut dy) = (Vec::new(), Vec::new());
    for (s, m) in samples.iter().zip(&run.ee_m) {
        let inside = window.is_none_or(|[a, b]| (a..=b).contains(&s.t_secs));
        if let (Some(m), true) = (m, inside) {
            dx.push(s.ee.x_m - m[0]);
            dy.push(s.ee.y_m - m[1]);
        }
    }
    let rms = RmsError::of(&dx, &dy);
    Ok((samples, rms))
}

/// Follows the file's attractor (or setpoint) curves from `start` with the impedance controller
/// on `plant` at `rate_hz`; returns the trace (t = 0 at the file's t = 0) and the RMS distance
/// to the file's measured end effector at its vertices inside the run and inside `window` if
/// given (None without `endeffector_x/y`).
///
/// # Errors
/// Curves that end at or before t = 0, `--start measured` without a measured end effector, bad
/// gains or a failed simulation.
pub fn follow_attractor(
    curves: &LongCurves,
    plant: &mut EffectPlant,
    params: HsaParams,
    gains: ImpedanceGains,
    rate_hz: f64,
    options: &FollowOptions,
) -> anyhow::Result<(Vec<TrackSample>, Option<RmsError>)> {
    let FollowOptions {
        start,
        window,
        nozzle,
    } = *options;
    let (stem, cx, cy) = curves.target()?;
    let t_end = cx
        .last()
        .map_or(0.0, |v| v.0)
        .max(cy.last().map_or(0.0, |v| v.0));
    if t_end <= 0.0 {
        bail!("the {stem} curves end at or before t = 0");
    }
    let controller = ImpedanceController::new(params, gains, ControllerConfig::REFERENCE)?;
    let phi0 = match start {
        StartArg::Rest => Vec2::zeros(),
        StartArg::Measured => {
            let Some(first) = curves.first_end_effector() else {
                bail!("--start measured: the file has no endeffector_x/y curve");
            };
            let (phi, _) = twist_for_position(plant, Vec2::from(first))?;
            settle_at(plant, &phi, SETTLE_SECS)?;
            phi
        }
    };
    let t0 = plant.time_secs();
    let target = |s: f64| Vec2::new(interpolate(cx, s), interpolate(cy, s));
    let mut nozzle = Optional(nozzle.map(PushButton::new).transpose()?);
    let mut samples = track_attractor_in(
        plant,
        &controller,
        &target,
        t_end,
        rate_hz,
        phi0,
        &mut nozzle,
    )?;
    for s in &mut samples {
        s.t_secs -= t0;
    }
    // RMS at the measured vertices within the run, the trace interpolated there.
    let sim_x: Vec<(f64, f64)> = samples.iter().map(|s| (s.t_secs, s.ee.x_m)).collect();
    let sim_y: Vec<(f64, f64)> = samples.iter().map(|s| (s.t_secs, s.ee.y_m)).collect();
    let diffs = |name: &str, sim: &[(f64, f64)]| -> Vec<f64> {
        curves
            .curve(name)
            .unwrap_or(&[])
            .iter()
            .filter(|(tm, _)| (0.0..=t_end).contains(tm))
            .filter(|(tm, _)| window.is_none_or(|[a, b]| (a..=b).contains(tm)))
            .map(|&(tm, v)| interpolate(sim, tm) - v)
            .collect()
    };
    let rms = RmsError::of(
        &diffs("endeffector_x", &sim_x),
        &diffs("endeffector_y", &sim_y),
    );
    Ok((samples, rms))
}

/// Runs `softbci experiment track`.
///
/// # Errors
/// Bad options or inputs, a failed simulation or an I/O error.
pub fn run(args: &ExperimentArgs) -> anyhow::Result<()> {
    let wall = std::time::Instant::now();
    let run = simulate(args)?;
    let files = write_outputs(&args.out, &run, !args.no_figures)?;
    let r = &run.report;
    match r.rms {
        Some(e) => println!(
            "track {}: {} samples over {:.1} s, {} plant; RMS distance to the measured end effector {:.2} mm (x {:.2}, y {:.2}; {} samples)",
            r.mode,
            r.samples,
            r.t_end_secs - r.t_start_secs,
            r.plant,
            e.distance_mm,
            e.x_mm,
            e.y_mm,
            e.samples
        ),
        None => println!(
            "track {}: {} samples over {:.1} s, {} plant; the file has no measured end effector",
            r.mode,
            r.samples,
            r.t_end_secs - r.t_start_secs,
            r.plant
        ),
    }
    if let Some(line) = r.conditions.as_ref().and_then(RunConditions::describe) {
        println!("{line}");
    }
    if let Some([before, after]) = r.rows_without_command
        && before + after > 0
    {
        println!(
            "replayed the commanded span: {before} rows before the first and {after} after the \
             last twist command left out"
        );
    }
    if let Some(n) = &r.nozzle {
        println!(
            "nozzle: cap centred at ({:.1}, {:.1}) mm, pressed along {:.2} rad",
            n.centre_m[0] * 1e3,
            n.centre_m[1] * 1e3,
            n.push_dir_rad
        );
    }
    if let Some(steps) = &r.steps {
        print!("{}", steps_table(steps));
    }
    if let Some(c) = &r.comparison {
        print!("{}", comparison_lines(&r.plant, c));
    }
    println!(
        "simulated in {:.1} s wall; wrote {} files to {}",
        wall.elapsed().as_secs_f64(),
        files.len(),
        args.out.display()
    );
    Ok(())
}

/// What `run` prints about the `--compare` plant.
fn comparison_lines(plant: &str, c: &TrackComparison) -> String {
    let mut out = match (c.rms, c.closer_by) {
        (Some(e), Some(k)) => format!(
            "on the {} plant: RMS {:.2} mm (x {:.2}, y {:.2}); the {plant} plant is {k:.2}× as close\n",
            c.plant, e.distance_mm, e.x_mm, e.y_mm
        ),
        (Some(e), None) => format!(
            "on the {} plant: RMS {:.2} mm (x {:.2}, y {:.2})\n",
            c.plant, e.distance_mm, e.x_mm, e.y_mm
        ),
        (None, _) => format!(
            "on the {} plant: no RMS (the file has no measured end effector)\n",
            c.plant
        ),
    };
    if let Some(s) = &c.steps {
        let mean = s.mean_abs_final_difference_mm.map_or(String::new(), |m| {
            format!("; mean |final sim − real| {m:.1} mm")
        });
        out.push_str(&format!(
            "on the {} plant, within {} mm: reached {}, at the end {} of {}{mean}\n",
            c.plant,
            s.tolerance_mm,
            s.sim_reached,
            s.sim_final_within,
            s.steps.len()
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_kit::{parse_args, shared_dir};

    fn args(line: &str) -> ExperimentArgs {
        parse_args(line.split_whitespace())
    }

    fn robot_data() -> PathBuf {
        shared_dir().join("data/robot")
    }

    /// The error of a `track` command line that must be refused, with its causes.
    fn refused(line: &str) -> String {
        format!("{:#}", simulate(&args(line)).unwrap_err())
    }

    #[test]
    fn plant_files_with_unknown_keys_or_unphysical_values_are_refused_naming_the_key() {
        let e = format!("{:#}", parse_plant("[servo]\nbandwidth = 3\n").unwrap_err());
        assert!(e.contains("bandwidth") && e.contains("line 2"), "{e}");
        let e = format!(
            "{:#}",
            parse_plant("[gearbox]\nplay_rad = 1\n").unwrap_err()
        );
        assert!(e.contains("gearbox"), "{e}");
        let e = format!(
            "{:#}",
            parse_plant("[mismatch]\nstiffness_scale = [1.0, -1.0]\n").unwrap_err()
        );
        assert!(e.contains("mismatch.stiffness_scale"), "{e}");
        let e = format!(
            "{:#}",
            parse_plant("[mismatch]\nshear_stiffness_scale = [1.0, 0.0]\n").unwrap_err()
        );
        assert!(e.contains("mismatch.shear_stiffness_scale"), "{e}");
        // A shear factor reads, and a written file leaves it out only where it is neutral.
        let sheared = parse_plant("[mismatch]\nshear_stiffness_scale = [2.0, 1.5]\n").unwrap();
        assert_eq!(sheared.mismatch.unwrap().shear_stiffness_scale, [2.0, 1.5]);
        let written = toml::to_string(&sheared).unwrap();
        assert!(
            written.contains("shear_stiffness_scale = [2.0, 1.5]"),
            "{written}"
        );
        assert_eq!(parse_plant(&written).unwrap(), sheared);
        let plain = parse_plant("[mismatch]\nstiffness_scale = [0.9, 0.9]\n").unwrap();
        let written = toml::to_string(&plain).unwrap();
        assert!(!written.contains("shear"), "{written}");
        assert_eq!(parse_plant(&written).unwrap(), plain);
        let e = format!(
            "{:#}",
            parse_plant("[mocap]\ndropout_probability = 1.5\n").unwrap_err()
        );
        assert!(e.contains("mocap.dropout_probability"), "{e}");
        for (text, problem) in [
            (
                "[servo]\nstall_twist_rad = 5.0\n",
                "needs servo.max_speed_rad_per_s",
            ),
            (
                "[servo]\nmax_speed_rad_per_s = 6.0\nstall_twist_rad = -1.0\n",
                "(0, 100] rad",
            ),
        ] {
            let e = format!("{:#}", parse_plant(text).unwrap_err());
            assert!(
                e.contains("servo.stall_twist_rad") && e.contains(problem),
                "{e}"
            );
        }
        let e = format!(
            "{:#}",
            parse_plant("[creep]\nfraction = [0.1, 1.0]\ntime_constant_secs = 2.0\n").unwrap_err()
        );
        assert!(e.contains("creep.fraction") && e.contains("[0, 1)"), "{e}");
        let e = format!(
            "{:#}",
            parse_plant("[creep]\nfraction = [0.1, 0.1]\n").unwrap_err()
        );
        assert!(e.contains("time_constant_secs"), "{e}");
        let creep = parse_plant("[creep]\nfraction = [0.1, 0.2]\ntime_constant_secs = 2.0\n")
            .unwrap()
            .creep
            .unwrap();
        assert_eq!(
            (creep.fraction, creep.time_constant_secs),
            ([0.1, 0.2], 2.0)
        );
        let ok = parse_plant(
            "[servo]\ndead_time_secs = 0.15\nmax_speed_rad_per_s = 5.7\nticks_per_rev = 4096\n\
             [backlash]\nplay_rad = [0.05, 0.05]\n[mocap]\nnoise_sd_m = 1e-4\n",
        )
        .unwrap();
        assert_eq!(ok.servo.unwrap().ticks_per_rev, Some(4096));
        assert_eq!(ok.mocap.unwrap().rate_hz, 200.0);
        assert!(parse_plant("").unwrap().is_nominal());
        // The speed limit's name before it said `_per_s` still reads, to the same value.
        let old = parse_plant("[servo]\nmax_speed_rad_s = 5.7\n").unwrap();
        assert_eq!(old.servo.unwrap().max_speed_rad_per_s, Some(5.7));
        // Where a run's nozzle was: read, written back, refused out of reach naming the key.
        let placed = parse_plant("[calibration]\nnozzle_centre_m = [0.004, 0.146]\n").unwrap();
        assert_eq!(
            placed.calibration.unwrap().nozzle_centre_m,
            Some([0.004, 0.146])
        );
        assert!(placed.is_nominal());
        assert_eq!(
            parse_plant(&toml::to_string(&placed).unwrap()).unwrap(),
            placed
        );
        let e = format!(
            "{:#}",
            parse_plant("[calibration]\nnozzle_centre_m = [0.004, 0.9]\n").unwrap_err()
        );
        assert!(e.contains("calibration.nozzle_centre_m"), "{e}");
    }

    #[test]
    fn the_nozzle_is_where_given_else_where_the_plant_file_places_it_else_at_the_task_centre() {
        let file = robot_data().join("adl_20231031_203004.csv");
        let base = format!("x track --attractor {} --start measured", file.display());
        let placed = parse_plant("[calibration]\nnozzle_centre_m = [0.004, 0.146]\n").unwrap();
        let nozzle = |extra: &str, plant: &PlantEffects| {
            let a = args(&format!("{base} {extra}"));
            let c = run_conditions(&a).unwrap().unwrap();
            nozzle_of(&a.track, c.nozzle, plant).unwrap()
        };
        let centre = |extra: &str, plant: &PlantEffects| nozzle(extra, plant).map(|b| b.centre_m);
        let nominal = PlantEffects::default();
        assert_eq!(centre("--nozzle none", &placed), None);
        // The ADL run pressed a nozzle, so its file has one unless told otherwise.
        assert_eq!(centre("", &placed), Some([0.004, 0.146]));
        assert_eq!(centre("--nozzle adl", &nominal), Some([0.005, 0.150]));
        assert_eq!(centre("--nozzle adl", &placed), Some([0.004, 0.146]));
        let given = centre("--nozzle adl --nozzle-centre-mm 6,147", &placed).unwrap();
        assert!((given[0] - 0.006).abs() < 1e-15 && (given[1] - 0.147).abs() < 1e-15);
        // The rest of the button is the task's.
        let b = nozzle("--nozzle adl", &placed).unwrap();
        assert_eq!(
            b,
            ButtonConfig {
                centre_m: [0.004, 0.146],
                ..ButtonConfig::default()
            }
        );
        // The fitted plant file places it, and a `--compare` plant presses the same nozzle.
        let fitted = load_plant("fitted").unwrap();
        let at = fitted.calibration.unwrap().nozzle_centre_m.unwrap();
        let run = simulate(&args(&format!(
            "{base} --gains run --nozzle adl --plant fitted --compare nominal"
        )))
        .unwrap();
        assert_eq!(run.report.nozzle.unwrap().centre_m, at);
        assert_eq!(run.compared.unwrap().report.nozzle.unwrap().centre_m, at);
    }

    #[test]
    fn the_example_plant_file_parses_and_validates() {
        let e = parse_plant(include_str!("../../../config/plant-example.toml")).unwrap();
        let servo = e.servo.unwrap();
        assert_eq!(servo.dead_time_secs, 0.15);
        assert!(e.mocap.is_none() && !e.is_nominal());
    }

    #[test]
    fn the_fitted_plant_file_loads_as_plant_fitted() {
        let e = load_plant("fitted").unwrap();
        assert!(e.servo.is_some() && e.backlash.is_some() && e.mismatch.is_some());
        assert!(e.mocap.is_none());
        // Stop 24's fit, kept for the figures made with it, still reads (it predates
        // `twist_stiffness_scale`, which then stays neutral).
        let old = parse_plant(include_str!("../../../config/plant-fitted-stop24.toml")).unwrap();
        assert_eq!(old.mismatch.unwrap().twist_stiffness_scale, [1.0; 2]);
        assert_ne!(old, e);
        // Stop 31's fit, whose figures docs/plant.md keeps (stops 26–31), reads too, and is not
        // the committed one: it fitted the rods' twist stiffening without the ADL run's approach.
        let s31 = parse_plant(include_str!("../../../config/plant-fitted-stop31.toml")).unwrap();
        assert_ne!(s31, e);
        let (m31, m) = (s31.mismatch.unwrap(), e.mismatch.unwrap());
        assert!(m31.twist_stiffness_scale[0] < m.twist_stiffness_scale[0]);
    }

    #[test]
    fn replaying_an_iser_run_on_the_nominal_plant_gives_a_finite_trace_of_the_same_duration() {
        let file = robot_data().join("iser-2023/20230925_113825_tidy.csv");
        let a = args(&format!(
            "x track --actuation {} --end-effector none",
            file.display()
        ));
        let run = simulate(&a).unwrap();
        let tidy = TidyRun::read(&file).unwrap();
        assert_eq!(run.samples.len(), tidy.t_secs.len());
        assert_eq!(run.report.t_end_secs, *tidy.t_secs.last().unwrap());
        assert!((run.samples.last().unwrap().t_secs - run.report.t_end_secs).abs() < 1e-9);
        assert!(
            run.samples
                .iter()
                .all(|s| s.ee.x_m.is_finite() && s.ee.y_m.is_finite())
        );
        let rms = run.report.rms.unwrap();
        // The data README's first look: 2.2–4.3 mm per run for the nominal model; allow a
        // wider band for our integrator and start at rest, but not a broken replay.
        assert!(rms.distance_mm > 0.5 && rms.distance_mm < 10.0, "{rms:?}");
        assert!(rms.samples > 2000);
        let dir = std::env::temp_dir().join(format!("softbci-track-test-{}", std::process::id()));
        let files = write_outputs(&dir, &run, true).unwrap();
        let csv = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
        assert!(csv.starts_with("t_secs,ee_x_m,ee_y_m,"));
        assert_eq!(csv.lines().count(), tidy.t_secs.len() + 1);
        assert!(files.iter().any(|f| f.ends_with("fig_track.png")));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap())
                .unwrap();
        assert!(report["rms"]["distance_mm"].as_f64().unwrap() > 0.0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_second_plant_replays_the_same_run_and_the_report_says_how_many_times_closer_the_first_is()
    {
        // 113825 is the run the committed fit held out.
        let file = robot_data().join("iser-2023/20230925_113825_tidy.csv");
        let line = |plant: &str| {
            format!(
                "x track --actuation {} --end-effector none {plant}",
                file.display()
            )
        };
        let both = simulate(&args(&line("--plant fitted --compare nominal"))).unwrap();
        let fitted = simulate(&args(&line("--plant fitted"))).unwrap();
        let nominal = simulate(&args(&line("--plant nominal"))).unwrap();
        assert!(fitted.report.comparison.is_none() && fitted.compared.is_none());
        // Each path is the one its plant gives alone, to the bit (same code, same options).
        assert_eq!(both.report.rms, fitted.report.rms);
        let c = both.report.comparison.as_ref().unwrap();
        assert_eq!(c.plant, "nominal");
        assert_eq!(c.rms, nominal.report.rms);
        assert_eq!(c.rest_pose, RestPoseArg::Plant);
        assert_eq!(both.report.rest_pose, RestPoseArg::Measured);
        let (f, n) = (
            fitted.report.rms.unwrap().distance_mm,
            nominal.report.rms.unwrap().distance_mm,
        );
        assert!((c.closer_by.unwrap() - n / f).abs() < 1e-12);
        // The target for a run the fit did not see: at least twice as close.
        assert!(c.closer_by.unwrap() > 2.0, "{c:?}");
        let other = both.compared.as_ref().unwrap();
        assert_eq!(other.samples.len(), both.samples.len());
        let printed = comparison_lines("fitted", c);
        assert!(
            printed.starts_with(&format!("on the nominal plant: RMS {n:.2} mm"))
                && printed.contains(&format!("the fitted plant is {:.2}× as close", n / f)),
            "{printed}"
        );
        // trace-compare.csv is the nominal run's trace.csv, byte for byte.
        let dir =
            std::env::temp_dir().join(format!("softbci-track-compare-{}", std::process::id()));
        let files = write_outputs(&dir, &both, false).unwrap();
        assert!(files.iter().any(|f| f.ends_with("trace-compare.csv")));
        let alone = dir.join("alone");
        write_outputs(&alone, &nominal, false).unwrap();
        let read = |p: PathBuf| std::fs::read_to_string(p).unwrap();
        assert_eq!(
            read(dir.join("trace-compare.csv")),
            read(alone.join("trace.csv"))
        );
        let report: serde_json::Value =
            serde_json::from_str(&read(dir.join("report.json"))).unwrap();
        assert_eq!(report["schema"], "softbci.track.v8");
        assert_eq!(report["comparison"]["plant"], "nominal");
        assert!((report["comparison"]["closer_by"].as_f64().unwrap() - n / f).abs() < 1e-9);
        let _ = std::fs::remove_dir_all(&dir);
        // A comparison plant that cannot be read is refused, naming the option and the file.
        let e = refused(&line("--plant fitted --compare /nonexistent/plant.toml"));
        assert!(
            e.contains("--compare /nonexistent/plant.toml") && e.contains("reading"),
            "{e}"
        );
    }

    #[test]
    fn the_privileged_run_followed_on_the_nominal_plant_converges_reports_its_steps_and_compares_a_second_plant()
     {
        let file = robot_data().join("privileged_20231030_181558.csv");
        let a = args(&format!(
            "x track --attractor {} --gains isotropic",
            file.display()
        ));
        let run = simulate(&a).unwrap();
        assert_eq!(run.report.followed, Some("setpoint"));
        // Nine setpoints of about 60 s (the file ends at 542.3 s).
        assert!(
            run.report.t_end_secs > 539.0 && run.report.t_end_secs < 545.0,
            "{}",
            run.report.t_end_secs
        );
        // The nominal plant is the controller's model: it settles on the last setpoint.
        assert!(run.report.final_attractor_error_mm.unwrap() < 0.5);
        let rms = run.report.rms.unwrap();
        assert!(rms.distance_mm.is_finite() && rms.distance_mm > 0.0);
        // Per step: the nine setpoints of spec/setpoints_seed0.csv, the nominal plant on each
        // (within 0.2 mm at the end), and the real robot's final errors as docs/results.md §8
        // gives them (read off the digitised run 0.5 s before each step ends, ±0.15 mm); the
        // real robot came within 2 mm on steps 1 and 4, the paper's "2 of 9".
        let steps = run.report.steps.as_ref().unwrap();
        assert_eq!(steps.steps.len(), 9);
        let spec = std::fs::read_to_string(shared_dir().join("spec/setpoints_seed0.csv")).unwrap();
        for (s, line) in steps.steps.iter().zip(spec.lines().skip(1)) {
            let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
            let d = (s.setpoint_mm[0] - f[3]).hypot(s.setpoint_mm[1] - f[4]);
            assert!(
                d < 0.3,
                "step {}: {:?} against {line}",
                s.step,
                s.setpoint_mm
            );
            assert!(s.sim_final_mm < 0.2, "{s:?}");
        }
        let real = [3.0, 3.4, 10.1, 0.8, 8.6, 9.1, 6.4, 9.6, 8.9];
        for (s, r) in steps.steps.iter().zip(real) {
            assert!(
                (s.real_final_mm.unwrap() - r).abs() < 0.15,
                "{s:?} against {r}"
            );
        }
        assert_eq!(steps.real_reached, Some(2));
        assert_eq!(steps.real_final_within, Some(1));
        assert_eq!((steps.sim_reached, steps.sim_final_within), (9, 9));
        assert!(steps.steps[0].real_closest_mm.unwrap() < 2.0);
        assert!(steps.steps[3].real_closest_mm.unwrap() < 2.0);
        // On a second plant the same steps are reported for it, and printed.
        let both = simulate(&args(&format!(
            "x track --attractor {} --gains isotropic --compare fitted",
            file.display()
        )))
        .unwrap();
        assert_eq!(both.report.steps.as_ref(), Some(steps));
        let c = both.report.comparison.as_ref().unwrap();
        let other = c.steps.as_ref().unwrap();
        assert_eq!(other.steps.len(), 9);
        assert_eq!(other.real_reached, Some(2));
        assert!(
            other.sim_reached < 9,
            "the fitted plant is not the model: {other:?}"
        );
        let k = c.rms.unwrap().distance_mm / rms.distance_mm;
        assert!((c.closer_by.unwrap() - k).abs() < 1e-12);
        let printed = comparison_lines("nominal", c);
        assert!(
            printed.contains(&format!(
                "on the fitted plant, within 2 mm: reached {}, at the end {} of 9",
                other.sim_reached, other.sim_final_within
            )),
            "{printed}"
        );
    }

    #[test]
    fn a_followed_run_gets_the_conditions_of_its_experiment_unless_the_command_line_says() {
        let data = robot_data();
        let conditions = |file: &Path, extra: &str| {
            run_conditions(&args(&format!(
                "x track --attractor {} {extra}",
                file.display()
            )))
            .unwrap()
            .unwrap()
        };
        // The ADL run: the launch file's gains, its nozzle, and (logged 379 s into its session,
        // the end effector 55 mm from rest) the measured start.
        let adl_file = data.join("adl_20231031_203004.csv");
        let adl = conditions(&adl_file, "");
        assert_eq!(
            (adl.gains, adl.start, adl.nozzle, adl.adl_run),
            (GainsArg::Run, StartArg::Measured, NozzleArg::Adl, true)
        );
        assert_eq!(adl.from_file, ["gains", "start", "nozzle"]);
        let from_rest = adl.first_point_from_rest_mm.unwrap();
        assert!((40.0..70.0).contains(&from_rest), "{from_rest}");
        let line = adl.describe().unwrap();
        for part in ["ADL run", "--gains run", "--nozzle adl", "--start measured"] {
            assert!(line.contains(part), "{part}: {line}");
        }
        // The privileged baseline: the setpoint runs' 300·I N/m, from rest, nothing to press.
        let privileged = conditions(&data.join("privileged_20231030_181558.csv"), "");
        assert_eq!(
            (privileged.gains, privileged.start, privileged.nozzle),
            (GainsArg::Isotropic, StartArg::Rest, NozzleArg::None)
        );
        let at = privileged.first_point_from_rest_mm.unwrap();
        assert!(at < AT_REST_WITHIN_M * 1e3, "{at}");
        // What the command line gives stays as given, and the rest is still the file's.
        let told = conditions(&adl_file, "--gains paper --start rest");
        assert_eq!(
            (told.gains, told.start, told.nozzle),
            (GainsArg::Paper, StartArg::Rest, NozzleArg::Adl)
        );
        assert_eq!(told.from_file, ["nozzle"]);
        let all = conditions(&adl_file, "--gains run --start measured --nozzle adl");
        assert!(all.from_file.is_empty() && all.describe().is_none());
        // The name says the experiment, the first point says the start: the ADL file under
        // another name is a setpoint run that still starts where it was measured, and the
        // privileged file named `adl…` an ADL run from rest.
        let dir = std::env::temp_dir().join(format!("softbci-conditions-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let renamed = dir.join("bci_20231031_203004.csv");
        std::fs::copy(&adl_file, &renamed).unwrap();
        let bci = conditions(&renamed, "");
        assert_eq!(
            (bci.gains, bci.start, bci.nozzle, bci.adl_run),
            (
                GainsArg::Isotropic,
                StartArg::Measured,
                NozzleArg::None,
                false
            )
        );
        for name in ["ADL_privileged.csv", "run_hairspray_2.csv"] {
            let named_adl = dir.join(name);
            std::fs::copy(data.join("privileged_20231030_181558.csv"), &named_adl).unwrap();
            let p = conditions(&named_adl, "");
            assert_eq!(
                (p.gains, p.start, p.nozzle),
                (GainsArg::Run, StartArg::Rest, NozzleArg::Adl),
                "{name}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
        // The default run is the explicit one, sample for sample, on both plants.
        let base = format!(
            "x track --attractor {} --plant fitted --compare nominal",
            adl_file.display()
        );
        let default = simulate(&args(&base)).unwrap();
        let explicit = simulate(&args(&format!(
            "{base} --gains run --start measured --nozzle adl"
        )))
        .unwrap();
        assert_eq!(default.samples, explicit.samples);
        let (d, e) = (default.compared.unwrap(), explicit.compared.unwrap());
        assert_eq!(d.samples, e.samples);
        assert_eq!(default.report.conditions.unwrap().from_file.len(), 3);
        // A zero at the first pose is for a run that began at rest; this one did not.
        let e = refused(&format!("{} --rest-pose measured", base));
        assert!(e.contains("--start rest") && e.contains("10 mm"), "{e}");
    }

    #[test]
    fn a_run_logged_mid_session_can_start_where_its_end_effector_was() {
        // The ADL file starts 379 s into the session, the end effector at (−55, 139) mm.
        let file = robot_data().join("adl_20231031_203004.csv");
        let line = |start: &str| {
            format!(
                "x track --attractor {} --gains run --start {start}",
                file.display()
            )
        };
        let measured = simulate(&args(&line("measured"))).unwrap();
        let rest = simulate(&args(&line("rest"))).unwrap();
        let curves = LongCurves::read(&file).unwrap();
        let m0 = [
            curves.curve("endeffector_x").unwrap()[0].1,
            curves.curve("endeffector_y").unwrap()[0].1,
        ];
        let first = measured.samples[0];
        assert!(
            first.t_secs.abs() < 1e-9,
            "the trace starts at the file's t = 0"
        );
        let d = (first.ee.x_m - m0[0]).hypot(first.ee.y_m - m0[1]);
        // The twist holds the nominal robot within 0.5 mm of a reachable point.
        assert!(d < 5e-4, "{d} m from the first measured point");
        assert!(
            rest.samples[0].ee.x_m.abs() < 1e-9,
            "from rest it starts straight"
        );
        assert_eq!(measured.samples.len(), rest.samples.len());
        // Same duration, to the round-off of subtracting the 5 s settling time.
        assert!((measured.report.t_end_secs - rest.report.t_end_secs).abs() < 1e-9);
        let e = refused(&format!(
            "x track --actuation {} --start measured",
            robot_data()
                .join("iser-2023/20230925_113825_tidy.csv")
                .display()
        ));
        assert!(e.contains("--start measured"), "{e}");
        let e = refused(&format!(
            "x track --actuation {} --gains run",
            robot_data()
                .join("iser-2023/20230925_113825_tidy.csv")
                .display()
        ));
        assert!(
            e.contains("--gains run") && e.contains("no controller"),
            "{e}"
        );
    }

    #[test]
    fn the_end_effector_follows_the_file_s_format_and_a_zero_too_far_off_names_the_end_effector() {
        let iser = robot_data().join("iser-2023/20230925_113825_tidy.csv");
        let replay = |extra: &str| args(&format!("x track --actuation {} {extra}", iser.display()));
        // An iser-2023 replay is the platform's top unless told otherwise: the same run, to the
        // bit, as with `--end-effector none`.
        let auto = simulate(&replay("--plant fitted")).unwrap();
        let none = simulate(&replay("--plant fitted --end-effector none")).unwrap();
        assert_eq!(auto.report.end_effector, EndEffectorArg::None);
        assert_eq!(auto.samples, none.samples);
        assert_eq!(auto.report.rms, none.report.rms);
        // With the attachment the first pose is 25 mm from the plant's rest: the zero is refused,
        // naming the option, and nothing is simulated.
        let e = format!(
            "{:#}",
            simulate(&replay("--plant fitted --end-effector attachment")).unwrap_err()
        );
        assert!(e.contains("--end-effector none"), "{e}");
        assert!(e.contains("from where the untwisted plant rests"), "{e}");
        let off: f64 = e
            .split("that pose is ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap();
        assert!((off - 25.0).abs() < 3.0, "{e}");
        // Without a zero it runs (the experimenter said which robot), far from the run.
        let unzeroed = simulate(&replay(
            "--plant fitted --end-effector attachment --rest-pose plant",
        ))
        .unwrap();
        assert_eq!(unzeroed.report.end_effector, EndEffectorArg::Attachment);
        assert!(unzeroed.report.rms.unwrap().distance_mm > 15.0);
        // The run's own zero moves the rest by about 1 mm, well inside the bound.
        let own = load_plant("fitted")
            .unwrap()
            .for_open_loop_replay()
            .rest_position_m(&HsaParams::fpu_without_end_effector())
            .unwrap();
        let first = TidyRun::read(&iser).unwrap().rest_pose_m().unwrap();
        let moved = (Vec2::from(first) - own).norm();
        assert!(moved < ZERO_MAX_M / 2.0, "{moved} m");
        // A BMI-study run in the long format has the attachment.
        let privileged = robot_data().join("privileged_20231030_181558.csv");
        let a = args(&format!(
            "x track --attractor {} --gains isotropic",
            privileged.display()
        ));
        assert_eq!(a.track.end_effector, EndEffectorArg::Auto);
        assert_eq!(
            a.track.end_effector.resolve(a.track.actuation.is_some()),
            EndEffectorArg::Attachment
        );
        assert_eq!(EndEffectorArg::None.resolve(false), EndEffectorArg::None);
        assert_eq!(
            EndEffectorArg::Attachment.resolve(true),
            EndEffectorArg::Attachment
        );
    }

    #[test]
    fn a_replay_covers_the_commanded_span_of_a_file_whose_pose_is_plotted_longer() {
        // 113825 as a plot whose pose curve starts 4 rows before and ends 3 rows after its
        // command curve: the replay is that of the commanded rows alone, sample for sample.
        let text = std::fs::read_to_string(robot_data().join("iser-2023/20230925_113825_tidy.csv"))
            .unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let header = lines.remove(0);
        let cols: Vec<&str> = header.split(',').collect();
        let (i1, i2) = (
            cols.iter().position(|c| *c == "phi_goal_1_rad").unwrap(),
            cols.iter().position(|c| *c == "phi_goal_2_rad").unwrap(),
        );
        let blank = |row: &str| {
            let mut f: Vec<&str> = row.split(',').collect();
            f[i1] = "";
            f[i2] = "";
            f.join(",")
        };
        let dt = 0.025;
        let last_t: f64 = lines
            .last()
            .unwrap()
            .split(',')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let mut plotted: Vec<String> = lines[..4].iter().map(|r| blank(r)).collect();
        plotted.extend(lines[4..].iter().cloned());
        for k in 1..=3 {
            let mut f: Vec<String> = blank(lines.last().unwrap())
                .split(',')
                .map(String::from)
                .collect();
            f[0] = format!("{}", last_t + dt * f64::from(k));
            plotted.push(f.join(","));
        }
        let commanded: Vec<String> = lines[4..].to_vec();
        let dir = std::env::temp_dir().join(format!("softbci-track-span-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, rows: &[String]| {
            let path = dir.join(name);
            std::fs::write(&path, format!("{header}\n{}\n", rows.join("\n"))).unwrap();
            path
        };
        let (a, b) = (
            write("plotted.csv", &plotted),
            write("commanded.csv", &commanded),
        );
        let replay = |p: &Path| {
            simulate(&args(&format!(
                "x track --actuation {} --plant fitted",
                p.display()
            )))
            .unwrap()
        };
        let (long, short) = (replay(&a), replay(&b));
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(long.report.rows_without_command, Some([4, 3]));
        assert_eq!(short.report.rows_without_command, Some([0, 0]));
        assert_eq!(long.samples.len(), commanded.len());
        assert_eq!(long.samples, short.samples);
        assert_eq!(long.report.rms, short.report.rms);
        // The zero is the first commanded row's pose, as in the trimmed file.
        assert_eq!(long.report.effects, short.report.effects);
        assert_eq!(long.report.rest_pose, RestPoseArg::Measured);
    }

    #[test]
    fn a_replay_zeroed_at_its_first_measured_pose_moves_only_the_rest_strains() {
        let file = robot_data().join("iser-2023/20230925_113825_tidy.csv");
        let line = format!(
            "x track --actuation {} --end-effector none --rest-pose measured",
            file.display()
        );
        let run = simulate(&args(&line)).unwrap();
        assert_eq!(run.report.rest_pose, RestPoseArg::Measured);
        let m = run.report.effects.mismatch.unwrap();
        // The run rests 1 mm lower than the nominal robot (y ≈ 111.2 against 110.2 mm).
        assert!(
            m.sigma_a_eq_offset[0] > 0.01 && m.sigma_a_eq_offset[0] < 0.03,
            "{m:?}"
        );
        assert!(run.report.effects.servo.is_none() && m.stiffness_scale == [1.0; 2]);
        assert!(run.report.rms.unwrap().distance_mm.is_finite());
        let adl = robot_data().join("adl_20231031_203004.csv");
        let e = refused(&format!(
            "x track --attractor {} --start measured --rest-pose measured",
            adl.display()
        ));
        assert!(e.contains("--rest-pose measured"), "{e}");
    }

    #[test]
    fn the_fitted_plant_zeroes_an_open_loop_replay_at_its_first_pose_unless_told_not_to() {
        let file = robot_data().join("iser-2023/20230925_113825_tidy.csv");
        let line = |extra: &str| {
            format!(
                "x track --actuation {} --end-effector none {extra}",
                file.display()
            )
        };
        let fitted = load_plant("fitted").unwrap();
        assert_eq!(fitted.rest_pose(), RestPose::Measured);
        let auto = simulate(&args(&line("--plant fitted"))).unwrap();
        assert_eq!(auto.report.rest_pose, RestPoseArg::Measured);
        assert_eq!(auto.report.rest_pose_option, RestPoseArg::Auto);
        // Zeroed: before its first command acts the replayed robot is where the run's was.
        let m0 = auto.measured_m[0].unwrap();
        let s0 = auto.samples[3];
        assert!(s0.t_secs < 0.1);
        let d = (s0.ee.x_m - m0[0]).hypot(s0.ee.y_m - m0[1]);
        assert!(d < 5e-5, "{d} m from the first measured pose");
        let asked = simulate(&args(&line("--plant fitted --rest-pose measured"))).unwrap();
        assert_eq!(asked.samples, auto.samples);
        // `plant` keeps the file's own rest offsets, which put this run elsewhere.
        let own = simulate(&args(&line("--plant fitted --rest-pose plant"))).unwrap();
        assert_eq!(own.report.rest_pose, RestPoseArg::Plant);
        assert_eq!(own.report.effects, fitted);
        let d = (own.samples[3].ee.x_m - m0[0]).hypot(own.samples[3].ee.y_m - m0[1]);
        assert!(d > 2e-4, "{d} m");
        // The nominal plant asks for no zero; nor does a closed-loop file under `auto`.
        let nominal = simulate(&args(&line(""))).unwrap();
        assert_eq!(nominal.report.rest_pose, RestPoseArg::Plant);
        assert!(nominal.report.effects.is_nominal());
        let adl = robot_data().join("adl_20231031_203004.csv");
        let closed = simulate(&args(&format!(
            "x track --attractor {} --plant fitted --start measured",
            adl.display()
        )))
        .unwrap();
        assert_eq!(closed.report.rest_pose, RestPoseArg::Plant);
        assert_eq!(closed.report.effects, fitted);
        // A replay whose first pose is far from any rest pose (a run not begun at rest) is
        // refused under `auto`, saying why and how to skip the zero.
        let dir = std::env::temp_dir().join(format!("softbci-zero-far-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let far = dir.join("far_tidy.csv");
        std::fs::write(
            &far,
            "t_s,phi_goal_1_rad,phi_goal_2_rad,ee_x_mm,ee_y_mm\n0,0,0,-40,90\n0.025,0,0,-40,90\n",
        )
        .unwrap();
        let e = refused(&format!(
            "x track --actuation {} --end-effector none --plant fitted",
            far.display()
        ));
        assert!(
            e.contains("(-40.00, 90.00) mm") && e.contains("--rest-pose auto"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
        let e = format!(
            "{:#}",
            parse_plant("[calibration]\nrest_pose = \"first\"\n").unwrap_err()
        );
        assert!(e.contains("first") && e.contains("measured"), "{e}");
    }

    #[test]
    fn the_rms_can_be_restricted_to_a_time_window_of_the_file() {
        let file = robot_data().join("adl_20231031_203004.csv");
        let line = |extra: &str| format!("x track --attractor {} {extra}", file.display());
        let all = simulate(&args(&line(""))).unwrap();
        let before = simulate(&args(&line("--rms-window 0,74"))).unwrap();
        let (a, b) = (all.report.rms.unwrap(), before.report.rms.unwrap());
        assert_eq!(before.report.rms_window_secs, Some([0.0, 74.0]));
        assert!(all.report.rms_window_secs.is_none());
        // The same trace; the RMS over the vertices before 74 s only (the file has 439 x and
        // y vertices over 111 s, 263 of them before the contact).
        assert_eq!(all.samples, before.samples);
        assert!(b.samples < a.samples && b.samples > 100, "{b:?} vs {a:?}");
        assert!((a.distance_mm - b.distance_mm).abs() > 0.1);
        for bad in ["--rms-window 5", "--rms-window 74,0", "--rms-window 0,inf"] {
            let e = refused(&line(bad));
            assert!(e.contains("--rms-window"), "{bad}: {e}");
        }
    }

    #[test]
    fn a_nozzle_holds_the_end_effector_where_the_free_robot_would_rise_past_it() {
        let file = robot_data().join("adl_20231031_203004.csv");
        let line = |extra: &str| {
            format!(
                "x track --attractor {} --gains run --start measured {extra}",
                file.display()
            )
        };
        // Deepest point along y from 80 s to 100 s, while the attractor is far past the nozzle.
        let deepest = |run: &TrackRun| {
            run.samples
                .iter()
                .filter(|s| (80.0..100.0).contains(&s.t_secs))
                .map(|s| s.ee.y_m)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let free = simulate(&args(&line("--nozzle none"))).unwrap();
        let pressed = simulate(&args(&line("--nozzle adl"))).unwrap();
        let moved = simulate(&args(&line("--nozzle adl --nozzle-centre-mm 5.5,145.5"))).unwrap();
        assert!(deepest(&free) > 0.160, "{}", deepest(&free));
        // The cap at y = 150 mm, 3 mm of travel, then a 5000 N/m stop.
        let d = deepest(&pressed);
        assert!(d > 0.150 && d < 0.158, "{d}");
        assert!((deepest(&moved) - d - (145.5e-3 - 0.150)).abs() < 1.5e-3);
        assert_eq!(pressed.report.nozzle.unwrap().centre_m, [0.005, 0.150]);
        assert!(free.report.nozzle.is_none());
        // Before the contact the nozzle changes nothing.
        let before = |r: &TrackRun| r.samples.iter().take_while(|s| s.t_secs < 60.0).count();
        assert_eq!(
            free.samples[..before(&free)],
            pressed.samples[..before(&pressed)]
        );
        for bad in [
            "--nozzle none --nozzle-centre-mm 5,150",
            "--nozzle adl --nozzle-centre-mm 5",
        ] {
            let e = refused(&line(bad));
            assert!(e.contains("--nozzle"), "{bad}: {e}");
        }
        let tidy = robot_data().join("iser-2023/20230925_113825_tidy.csv");
        let e = refused(&format!(
            "x track --actuation {} --nozzle adl",
            tidy.display()
        ));
        assert!(e.contains("--nozzle"), "{e}");
    }

    #[test]
    fn a_payload_at_the_end_effector_stretches_the_untwisted_robot_by_its_weight() {
        let bare = HsaParams::fpu_without_end_effector();
        let loaded = with_payload(bare.clone(), 0.2);
        assert_eq!(loaded.mpl_kg, 0.2);
        assert_eq!(loaded.cog_pl_m, [0.0, 0.0]);
        let rest = |p: &HsaParams| {
            softbci_core::sim::plant::Plant::new(p.clone(), PlantConfig::FAST)
                .unwrap()
                .steady_state(&Vec2::zeros())
                .unwrap()
                .pose
                .y_m
        };
        // 0.2 kg × g acts on the axial strain through l = 59 mm, against the axial stiffness
        // 2·S_a = 22.66 N: Δy = m g l² / (2 S_a) = 0.30 mm, within 10 % (the bending–shear
        // coupling and the platform's geometry neglected).
        let predicted = 0.2 * 9.81 * 0.059 * 0.059 / 22.658_898_76;
        let dy = rest(&loaded) - rest(&bare);
        assert!((dy / predicted - 1.0).abs() < 0.1, "{dy} vs {predicted}");
        // With the attachment the masses add and the centre moves towards the tip.
        let att = with_payload(HsaParams::fpu_with_end_effector(), 0.018);
        assert!((att.mpl_kg - 0.036).abs() < 1e-15);
        assert!((att.cog_pl_m[1] + 0.02137 / 2.0).abs() < 1e-12);
        for bad in ["-0.1", "2", "NaN"] {
            let tidy = robot_data().join("iser-2023/20230925_113825_tidy.csv");
            let e = refused(&format!(
                "x track --actuation {} --payload-kg={bad}",
                tidy.display()
            ));
            assert!(e.contains("--payload-kg"), "{bad}: {e}");
        }
    }

    #[test]
    fn bad_track_inputs_are_refused_with_the_reason() {
        let dir = std::env::temp_dir().join(format!("softbci-track-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let long = dir.join("bad.csv");
        std::fs::write(
            &long,
            "curve,t_s,value_mm\nsetpoint_x,0,1\nsetpoint_z,1,2\n",
        )
        .unwrap();
        let e = refused(&format!("x track --attractor {}", long.display()));
        assert!(e.contains("line 3") && e.contains("setpoint_z"), "{e}");
        let plant = dir.join("plant.toml");
        std::fs::write(&plant, "[servo]\ndead_time_secs = -1\n").unwrap();
        let tidy = robot_data().join("iser-2023/20230925_113825_tidy.csv");
        let e = refused(&format!(
            "x track --actuation {} --plant {}",
            tidy.display(),
            plant.display()
        ));
        assert!(e.contains("servo.dead_time_secs"), "{e}");
        // A sys-id run has no twist command to replay.
        let sysid = robot_data().join("iser-2023/20230621_165020_tidy.csv");
        let e = refused(&format!("x track --actuation {}", sysid.display()));
        assert!(
            e.contains("no row has both twist commands") && e.contains("phi_goal_1_rad"),
            "{e}"
        );
        let e = format!("{:#}", simulate(&args("x track")).unwrap_err());
        assert!(e.contains("--attractor"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
