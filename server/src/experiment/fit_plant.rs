//! `softbci experiment fit-plant`: fits a few plant-effect parameters to open-loop replays of the
//! iser-2023 closed-loop runs, holding one run out, and writes the fitted plant file.
//!
//! The objective is the mean over the training runs of the RMS distance between the replayed
//! and the measured platform top ([`super::track`]'s replay on the robot without the end-effector
//! attachment). The search is coordinate-wise golden-section within fixed bounds, `--fit-sweeps`
//! passes over the parameters from the nominal start; deterministic (no random draws).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;
use softbci_core::control::ImpedanceGains;
use softbci_core::experiment::adl::ButtonConfig;
use softbci_core::model::HsaParams;
use softbci_core::sim::effects::{Calibration, EffectPlant, PlantEffects, RestPose, TrackSample};
use softbci_core::sim::mismatch::ParamMismatch;
use softbci_core::sim::plant::PlantConfig;
use softbci_core::sim::servo::{BacklashConfig, CreepConfig, DYNAMIXEL_TICKS_PER_REV, ServoConfig};

use super::ExperimentArgs;
use super::robot_data::{LongCurves, TidyRun};
use super::track::{RunConditions, StartArg};

/// A fittable parameter: its plant-file key (`[j]` for one rod, none for both alike), bounds and
/// start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bound {
    /// Plant-file key.
    pub key: &'static str,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Start (the neutral value).
    pub start: f64,
}

const fn bound(key: &'static str, lo: f64, hi: f64, start: f64) -> Bound {
    Bound { key, lo, hi, start }
}

/// Every parameter `fit-plant` can fit, with its bounds (`--fit-params` picks from these).
pub const FITTABLE: [Bound; 26] = [
    bound("servo.dead_time_secs", 0.0, 0.3, 0.0),
    bound("servo.time_constant_secs", 0.0, 0.5, 0.02),
    bound("servo.max_speed_rad_per_s", 2.0, 40.0, 40.0),
    bound("servo.stall_twist_rad", 3.5, 60.0, 60.0),
    bound("backlash.play_rad", 0.0, 0.4, 0.0),
    bound("mismatch.stiffness_scale", 0.8, 1.3, 1.0),
    bound("mismatch.stiffness_scale[0]", 0.8, 1.3, 1.0),
    bound("mismatch.stiffness_scale[1]", 0.8, 1.3, 1.0),
    bound("mismatch.twist_stiffness_scale", 0.1, 2.0, 1.0),
    bound("mismatch.twist_stiffness_scale[0]", 0.1, 2.0, 1.0),
    bound("mismatch.twist_stiffness_scale[1]", 0.1, 2.0, 1.0),
    bound("mismatch.shear_stiffness_scale", 0.25, 4.0, 1.0),
    bound("mismatch.shear_stiffness_scale[0]", 0.25, 4.0, 1.0),
    bound("mismatch.shear_stiffness_scale[1]", 0.25, 4.0, 1.0),
    bound("mismatch.sigma_a_eq_offset", -0.03, 0.03, 0.0),
    bound("mismatch.elongation_scale", 0.85, 1.15, 1.0),
    bound("mismatch.elongation_scale[0]", 0.85, 1.15, 1.0),
    bound("mismatch.elongation_scale[1]", 0.85, 1.15, 1.0),
    bound("mismatch.sigma_sh_eq_offset", -0.03, 0.03, 0.0),
    bound("mismatch.kappa_b_eq_offset_per_m", -1.0, 1.0, 0.0),
    bound("mismatch.mass_scale", 0.5, 2.0, 1.0),
    bound("creep.fraction", 0.0, 0.6, 0.0),
    bound("creep.fraction[0]", 0.0, 0.6, 0.0),
    bound("creep.fraction[1]", 0.0, 0.6, 0.0),
    bound("creep.time_constant_secs", 0.2, 30.0, CREEP_START_SECS),
    bound("calibration.replay_dead_time_secs", 0.0, 0.3, 0.0),
];

/// The creep time constant a fit starts from, s (and keeps if it fits only the fraction).
const CREEP_START_SECS: f64 = 5.0;

/// The parameters fitted by default (`--fit-params`' default), in search order.
pub const DEFAULT_FIT_PARAMS: [&str; 9] = [
    "servo.dead_time_secs",
    "servo.max_speed_rad_per_s",
    "servo.time_constant_secs",
    "backlash.play_rad",
    "mismatch.stiffness_scale",
    "mismatch.sigma_a_eq_offset",
    "mismatch.elongation_scale",
    "mismatch.sigma_sh_eq_offset",
    "mismatch.twist_stiffness_scale",
];

/// The bounds of the named parameters, in the given order.
///
/// # Errors
/// A name that is not in [`FITTABLE`], or a name given twice.
pub fn bounds_of(names: &[impl AsRef<str>]) -> anyhow::Result<Vec<Bound>> {
    let mut out: Vec<Bound> = Vec::new();
    for n in names {
        let n = n.as_ref().trim();
        let Some(b) = FITTABLE.iter().find(|b| b.key == n) else {
            bail!(
                "--fit-params: unknown parameter {n:?}; expected one of {}",
                FITTABLE.map(|b| b.key).join(", ")
            );
        };
        if out.iter().any(|o| o.key == n) {
            bail!("--fit-params: {n} is given twice");
        }
        out.push(*b);
    }
    if out.is_empty() {
        bail!("--fit-params: name at least one parameter");
    }
    let named = |key: &str| out.iter().any(|b| b.key == key);
    if named("servo.stall_twist_rad") && !named("servo.max_speed_rad_per_s") {
        bail!(
            "--fit-params: servo.stall_twist_rad needs servo.max_speed_rad_per_s (the no-load \
             speed its torque limit scales)"
        );
    }
    Ok(out)
}

/// The fit's base plant: a servo with 4096-tick goals, a 20 ms position loop and no dead time
/// or speed limit, no play, no mismatch; [`effects_of`] sets the fitted values on it.
fn base_effects() -> PlantEffects {
    PlantEffects {
        servo: Some(ServoConfig {
            time_constant_secs: 0.02,
            ticks_per_rev: Some(DYNAMIXEL_TICKS_PER_REV),
            ..ServoConfig::default()
        }),
        backlash: Some(BacklashConfig { play_rad: [0.0; 2] }),
        mismatch: Some(ParamMismatch::default()),
        creep: None,
        mocap: None,
        calibration: None,
    }
}

/// The plant of the values `x` of the parameters `bounds` (a key without `[j]` sets both rods).
pub fn effects_of(bounds: &[Bound], x: &[f64]) -> PlantEffects {
    let mut e = base_effects();
    for (b, &v) in bounds.iter().zip(x) {
        let (name, rods) = match b.key.strip_suffix(']').and_then(|k| k.split_once('[')) {
            Some((name, "0")) => (name, 0..1),
            Some((name, _)) => (name, 1..2),
            None => (b.key, 0..2),
        };
        if let Some(field) = name.strip_prefix("creep.") {
            // Only a fit that names a creep key gets a `[creep]` section.
            let c = e.creep.get_or_insert(CreepConfig {
                fraction: [0.0; 2],
                time_constant_secs: CREEP_START_SECS,
            });
            match field {
                "fraction" => rods.for_each(|j| c.fraction[j] = v),
                "time_constant_secs" => c.time_constant_secs = v,
                other => unreachable!("creep.{other} is not in FITTABLE"),
            }
            continue;
        }
        if name == "calibration.replay_dead_time_secs" {
            e.calibration
                .get_or_insert_with(Calibration::default)
                .replay_dead_time_secs = Some(v);
            continue;
        }
        let servo = e.servo.as_mut().expect("the base has a servo");
        let play = &mut e.backlash.as_mut().expect("the base has backlash").play_rad;
        let m = e.mismatch.as_mut().expect("the base has a mismatch");
        let per_rod: &mut [f64; 2] = match name {
            "servo.dead_time_secs" => {
                servo.dead_time_secs = v;
                continue;
            }
            "servo.max_speed_rad_per_s" => {
                servo.max_speed_rad_per_s = Some(v);
                continue;
            }
            "servo.time_constant_secs" => {
                servo.time_constant_secs = v;
                continue;
            }
            "servo.stall_twist_rad" => {
                servo.stall_twist_rad = Some(v);
                continue;
            }
            "mismatch.mass_scale" => {
                m.mass_scale = v;
                continue;
            }
            "backlash.play_rad" => play,
            "mismatch.stiffness_scale" => &mut m.stiffness_scale,
            "mismatch.twist_stiffness_scale" => &mut m.twist_stiffness_scale,
            "mismatch.shear_stiffness_scale" => &mut m.shear_stiffness_scale,
            "mismatch.sigma_a_eq_offset" => &mut m.sigma_a_eq_offset,
            "mismatch.elongation_scale" => &mut m.elongation_scale,
            "mismatch.sigma_sh_eq_offset" => &mut m.sigma_sh_eq_offset,
            "mismatch.kappa_b_eq_offset_per_m" => &mut m.kappa_b_eq_offset_per_m,
            other => unreachable!("{other} is not in FITTABLE"),
        };
        for j in rods {
            per_rod[j] = v;
        }
    }
    e
}

/// The plant a replay of `run` on `effects` uses, as `softbci experiment track --actuation`
/// with `--rest-pose auto`: zeroed at the run's first measured pose if `effects` ask for it.
///
/// # Errors
/// A zero the plant cannot reach.
pub fn replay_effects(run: &TidyRun, effects: &PlantEffects) -> anyhow::Result<PlantEffects> {
    let params = HsaParams::fpu_without_end_effector();
    let (zeroed, _) =
        super::track::RestPoseArg::Auto.apply(effects, &params, true, run.rest_pose_m())?;
    Ok(zeroed)
}

/// RMS distance (m) of the replay of `run` on the plant `effects` to its measured pose (zeroed
/// at its first pose if `effects` ask for it, [`replay_effects`]).
///
/// # Errors
/// A failed simulation, or a run without measured poses.
pub fn replay_rms_m(run: &TidyRun, effects: &PlantEffects) -> anyhow::Result<f64> {
    let params = HsaParams::fpu_without_end_effector();
    let effects = replay_effects(run, effects)?;
    let mut plant = EffectPlant::new(&params, PlantConfig::FAST, &effects)?;
    let (_, rms) = super::track::replay_tidy(run, &mut plant, None)?;
    let Some(rms) = rms else {
        bail!("the run has no measured pose");
    };
    Ok(rms.distance_mm * 1e-3)
}

/// `effects` with the rest shear and axial strain offsets of their zeros at the first measured
/// poses of `runs`, averaged (the robot's mean rest pose over those runs): the rest offsets of a
/// plant that zeroes every replay, for where no pose is measured (a closed loop, the console).
///
/// # Errors
/// A zero the plant cannot reach.
pub fn mean_zero(effects: &PlantEffects, runs: &[&TidyRun]) -> anyhow::Result<PlantEffects> {
    let (mut sh, mut ax, mut n) = (0.0, 0.0, 0usize);
    for r in runs {
        if let Some(m) = replay_effects(r, effects)?.mismatch {
            sh += m.sigma_sh_eq_offset[0];
            ax += m.sigma_a_eq_offset[0];
            n += 1;
        }
    }
    let mut out = *effects;
    if n > 0 {
        let m = out.mismatch.get_or_insert_with(ParamMismatch::default);
        m.sigma_sh_eq_offset = [sh / n as f64; 2];
        m.sigma_a_eq_offset = [ax / n as f64; 2];
    }
    Ok(out)
}

/// The plant `effects` (with the end-effector attachment) following the closed-loop run `c`
/// under its gains from its start, as `softbci experiment track --attractor …` does under the
/// run's conditions: the trace and the RMS distance (m) to the measured end effector.
///
/// # Errors
/// A failed simulation, or a file without a measured end effector.
pub fn closed_loop_track(
    c: &ClosedLoopTerm<'_>,
    effects: &PlantEffects,
) -> anyhow::Result<(Vec<TrackSample>, f64)> {
    let (samples, rms) = follow_bmi_run(
        c.curves,
        effects,
        c.gains,
        &super::track::FollowOptions {
            start: c.start,
            ..super::track::FollowOptions::PLAIN
        },
    )?;
    let Some(rms) = rms else {
        bail!("the run has no measured end effector");
    };
    Ok((samples, rms))
}

/// The plant `effects`, with the end-effector attachment, following the BMI-study run `curves`
/// under `gains` at `track`'s control rate with `options`: the trace and the RMS distance (m)
/// to the measured end effector (None without one).
fn follow_bmi_run(
    curves: &LongCurves,
    effects: &PlantEffects,
    gains: ImpedanceGains,
    options: &super::track::FollowOptions,
) -> anyhow::Result<(Vec<TrackSample>, Option<f64>)> {
    let params = HsaParams::fpu_with_end_effector();
    let mut plant = EffectPlant::new(&params, PlantConfig::FAST, effects)?;
    let (samples, rms) = super::track::follow_attractor(
        curves,
        &mut plant,
        params,
        gains,
        super::track::CONTROL_RATE_HZ,
        options,
    )?;
    Ok((samples, rms.map(|r| r.distance_mm * 1e-3)))
}

/// RMS distance (m) of [`closed_loop_track`].
///
/// # Errors
/// As [`closed_loop_track`].
pub fn closed_loop_rms_m(c: &ClosedLoopTerm<'_>, effects: &PlantEffects) -> anyhow::Result<f64> {
    Ok(closed_loop_track(c, effects)?.1)
}

/// The contact stage of the fit: a BMI-study run that pressed a nozzle, followed from its
/// first measured point (`track --start measured --nozzle adl`), whose RMS over `window` fixes
/// where the nozzle was ([`Calibration::nozzle_centre_m`]) with the plant fixed.
#[derive(Debug, Clone, Copy)]
pub struct ContactTerm<'a> {
    /// The run (long format, with a measured end effector).
    pub curves: &'a LongCurves,
    /// The gains the run is followed with.
    pub gains: ImpedanceGains,
    /// The contact: the part of the run's time the RMS is taken over, s.
    pub window: [f64; 2],
}

/// RMS distance (m) of `effects` following the run of `c` from its first measured point, with
/// the ADL task's nozzle, over `c.window`: the approach of a contact run, before the contact, as
/// the fit's objective counts it.
///
/// # Errors
/// As [`contact_track`].
pub fn approach_rms_m(c: &ContactTerm<'_>, effects: &PlantEffects) -> anyhow::Result<f64> {
    Ok(contact_track(c, effects, ButtonConfig::default().centre_m, Some(c.window))?.1)
}

/// The part of a contact run that the plant's fit counts (`--fit-contact-approach`): `none`, or
/// `START,END` s, finite, `0 <= START < END <= contact_start` (it ends before the contact, which
/// only places the nozzle after the plant's fit).
///
/// # Errors
/// Anything else, naming the option.
pub fn approach_window(arg: &str, contact_start: f64) -> anyhow::Result<Option<[f64; 2]>> {
    if arg.trim() == "none" {
        return Ok(None);
    }
    let v: Vec<f64> = arg
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| {
            anyhow::anyhow!("--fit-contact-approach {arg}: {e}; give START,END or none")
        })?;
    let [a, b] = match v.as_slice() {
        &[a, b] if a.is_finite() && b.is_finite() && 0.0 <= a && a < b => [a, b],
        _ => bail!(
            "--fit-contact-approach {arg}: give START,END seconds with 0 <= START < END, or none"
        ),
    };
    if b > contact_start {
        bail!(
            "--fit-contact-approach {arg}: must end by {contact_start} s, where \
             --fit-contact-window starts (the contact places the nozzle after the plant's fit)"
        );
    }
    Ok(Some([a, b]))
}

/// Bounds of the fitted nozzle's depth, mm: how far the cap's centre sits from the ADL task's
/// along its pressing direction (positive: farther in, away from the robot).
pub const NOZZLE_DEPTH_BOUNDS_MM: (f64, f64) = (-10.0, 6.0);

/// Golden-section evaluations of the nozzle's depth (its bracket to about 0.05 mm).
pub const NOZZLE_DEPTH_EVALS: usize = 14;

/// The nozzle centre (m) at `depth_m` from the ADL task's along its pressing direction.
#[must_use]
pub fn nozzle_at_depth(depth_m: f64) -> [f64; 2] {
    let b = ButtonConfig::default();
    let (s, c) = b.push_dir_rad.sin_cos();
    [b.centre_m[0] + depth_m * c, b.centre_m[1] + depth_m * s]
}

/// The plant `effects` following the contact run `c` with the nozzle's cap at `centre_m`: the
/// trace and the RMS distance (m) to the measured end effector over `window` (the whole run if
/// None).
///
/// # Errors
/// A failed simulation, an unusable centre, or a file without a measured end effector.
pub fn contact_track(
    c: &ContactTerm<'_>,
    effects: &PlantEffects,
    centre_m: [f64; 2],
    window: Option<[f64; 2]>,
) -> anyhow::Result<(Vec<TrackSample>, f64)> {
    let (samples, rms) = follow_bmi_run(
        c.curves,
        effects,
        c.gains,
        &super::track::FollowOptions {
            start: super::track::StartArg::Measured,
            window,
            nozzle: Some(ButtonConfig {
                centre_m,
                ..ButtonConfig::default()
            }),
        },
    )?;
    let Some(rms) = rms else {
        bail!("the contact run has no measured end effector in its window");
    };
    Ok((samples, rms))
}

/// The nozzle depth (m, [`nozzle_at_depth`]) that brings `effects` closest to the contact run
/// `c` over its window, by golden section within [`NOZZLE_DEPTH_BOUNDS_MM`] (`evals`
/// evaluations, the task's own place counted as seen); returns the centre it gives, the depth,
/// its RMS (m) and the number of simulations.
///
/// Only the depth is fitted: across the pressing direction the cap is flat, so the run tells
/// where it is only through its rounded edge, which the cap model does not claim to match.
///
/// # Errors
/// A bad window or a failed simulation.
pub fn fit_nozzle(
    c: &ContactTerm<'_>,
    effects: &PlantEffects,
    evals: usize,
) -> anyhow::Result<([f64; 2], f64, f64, usize)> {
    let [a, b] = c.window;
    if !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b) {
        bail!("--fit-contact-window {a},{b}: give START,END seconds with 0 <= START < END");
    }
    let mut count = 0usize;
    let mut objective = |depth_m: f64| -> anyhow::Result<f64> {
        count += 1;
        Ok(contact_track(c, effects, nozzle_at_depth(depth_m), Some(c.window))?.1)
    };
    let f0 = objective(0.0)?;
    let (lo, hi) = NOZZLE_DEPTH_BOUNDS_MM;
    let (depth, rms) = golden(&mut objective, lo * 1e-3, hi * 1e-3, evals, 0.0, f0)?;
    Ok((nozzle_at_depth(depth), depth, rms, count))
}

/// Minimises `f` over `[lo, hi]` by golden-section search with `evals` evaluations; returns the
/// best point seen and its value (the start `x0`, `f0` counts as seen).
fn golden(
    f: &mut dyn FnMut(f64) -> anyhow::Result<f64>,
    lo: f64,
    hi: f64,
    evals: usize,
    x0: f64,
    f0: f64,
) -> anyhow::Result<(f64, f64)> {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (lo, hi);
    let mut c = b - r * (b - a);
    let mut d = a + r * (b - a);
    let (mut fc, mut fd) = (f(c)?, f(d)?);
    let mut best = if f0 <= fc.min(fd) {
        (x0, f0)
    } else if fc <= fd {
        (c, fc)
    } else {
        (d, fd)
    };
    for _ in 2..evals {
        if fc <= fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(c)?;
            if fc < best.1 {
                best = (c, fc);
            }
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(d)?;
            if fd < best.1 {
                best = (d, fd);
            }
        }
    }
    Ok(best)
}

/// Result of a fit.
#[derive(Debug, Clone, Serialize)]
pub struct PlantFit {
    /// Fitted parameter values by key.
    pub parameters: Vec<(String, f64)>,
    /// The bounds searched.
    pub bounds: Vec<Bound>,
    /// Mean training RMS of the nominal plant, mm.
    pub nominal_train_rms_mm: f64,
    /// Mean training RMS of the fitted plant, mm.
    pub fitted_train_rms_mm: f64,
    /// Objective evaluations.
    pub evaluations: usize,
}

/// When `fit-plant` zeroes a replay at its run's first measured pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FitZero {
    /// Never: one rest pose for all runs, fitted; the file has no `[calibration]`.
    None,
    /// After the fit: fitted as `none` (one rest pose for all runs, its offsets fitted), and the
    /// file asks a replay to be zeroed at its own first pose (`[calibration] rest_pose =
    /// "measured"`; the fitted offsets serve where no pose is measured).
    After,
    /// During the fit too: every replay zeroed at its first pose, the rest offsets the mean of
    /// the training runs' zeros (not fitted), and the file asks for the zero.
    During,
}

impl FitZero {
    /// The rest pose of the replays inside the fit.
    pub fn in_fit(self) -> RestPose {
        match self {
            Self::None | Self::After => RestPose::Plant,
            Self::During => RestPose::Measured,
        }
    }

    /// The rest pose the written plant file asks of a replay.
    pub fn in_file(self) -> RestPose {
        match self {
            Self::None => RestPose::Plant,
            Self::After | Self::During => RestPose::Measured,
        }
    }

    /// What the plant file's header says of the zero.
    fn header_note(self) -> &'static str {
        match self {
            Self::None => "",
            Self::After => "; a replay is zeroed at its run's first pose",
            Self::During => {
                ", each replay zeroed at its first pose (the rest offsets: the mean of the zeros)"
            }
        }
    }
}

/// The rest-strain offsets, which a plant that zeroes every replay takes from the zeros
/// ([`mean_zero`]) instead of fitting them.
pub const ZERO_SET: [&str; 2] = ["mismatch.sigma_a_eq_offset", "mismatch.sigma_sh_eq_offset"];

/// The plant of the values `x` of `bounds` for a fit with rest pose `rest_pose`: with
/// [`RestPose::Measured`] it zeroes every replay at its first pose (`[calibration]`), and its
/// rest offsets are the mean of the zeros of `train`.
///
/// # Errors
/// A zero the plant cannot reach.
pub fn fitted_effects(
    bounds: &[Bound],
    x: &[f64],
    rest_pose: RestPose,
    train: &[&TidyRun],
) -> anyhow::Result<PlantEffects> {
    let mut e = effects_of(bounds, x);
    if rest_pose == RestPose::Measured {
        e.set_rest_pose(rest_pose);
        e = mean_zero(&e, train)?;
    }
    Ok(e)
}

/// How [`fit`] searches: coordinate-wise golden section over each parameter's bounds, then over
/// a narrow bracket around the value found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Search {
    /// Passes over the parameters, each coordinate over its whole bounds.
    pub sweeps: usize,
    /// Passes after those, each coordinate over ±[`POLISH_WIDTH`] of its bounds' span around
    /// its value (clipped to the bounds).
    pub polish: usize,
    /// Objective evaluations per coordinate and pass (8 narrow a bracket to 5.6 % of it).
    pub evals: usize,
}

/// The half-width of a polish bracket, as a fraction of the parameter's bounds' span: about
/// the resolution of an 8-evaluation golden section over the whole span (0.618⁶ ≈ 5.6 %).
pub const POLISH_WIDTH: f64 = 0.05;

/// Fits the parameters `bounds` to `train` as `search` says, each replay zeroed at its first
/// pose if `rest_pose` is [`RestPose::Measured`]; the objective is the mean RMS over the
/// replays, the `closed_loop` run (counted as its weight) and the `approach` of a contact run
/// ([`approach_rms_m`], counted as one run), where given. Returns the parameter values and the
/// report.
///
/// # Errors
/// A failed replay, or a fitted rest offset with `rest_pose` measured (the zeros set them).
pub fn fit(
    bounds: &[Bound],
    train: &[&TidyRun],
    closed_loop: Option<ClosedLoopTerm<'_>>,
    approach: Option<ContactTerm<'_>>,
    rest_pose: RestPose,
    search: Search,
) -> anyhow::Result<(Vec<f64>, PlantFit)> {
    if rest_pose == RestPose::Measured
        && let Some(b) = bounds.iter().find(|b| ZERO_SET.contains(&b.key))
    {
        bail!(
            "--fit-params: {} is set by the runs' zeros with --fit-zero during",
            b.key
        );
    }
    if let Some(c) = closed_loop
        && !(c.weight.is_finite() && c.weight > 0.0 && c.weight <= 100.0)
    {
        bail!("--fit-closed-loop-weight {}: must be in (0, 100]", c.weight);
    }
    let runs =
        train.len() as f64 + closed_loop.map_or(0.0, |c| c.weight) + approach.map_or(0.0, |_| 1.0);
    let mean_rms = |e: &PlantEffects| -> anyhow::Result<f64> {
        let mut s = 0.0;
        for r in train {
            s += replay_rms_m(r, e)?;
        }
        if let Some(c) = closed_loop {
            s += c.weight * closed_loop_rms_m(&c, e)?;
        }
        if let Some(c) = &approach {
            s += approach_rms_m(c, e)?;
        }
        Ok(s / runs.max(1.0))
    };
    let mut count = 0usize;
    let mut objective = |x: &[f64]| -> anyhow::Result<f64> {
        count += 1;
        mean_rms(&fitted_effects(bounds, x, rest_pose, train)?)
    };
    let nominal = mean_rms(&PlantEffects::default())?;
    let mut x: Vec<f64> = bounds.iter().map(|b| b.start).collect();
    let mut fx = objective(&x)?;
    for pass in 0..search.sweeps + search.polish {
        for (i, b) in bounds.iter().enumerate() {
            let (lo, hi) = if pass < search.sweeps {
                (b.lo, b.hi)
            } else {
                let w = POLISH_WIDTH * (b.hi - b.lo);
                ((x[i] - w).max(b.lo), (x[i] + w).min(b.hi))
            };
            let xs = x.clone();
            let mut f1 = |v: f64| {
                let mut y = xs.clone();
                y[i] = v;
                objective(&y)
            };
            let (v, fv) = golden(&mut f1, lo, hi, search.evals, x[i], fx)?;
            x[i] = v;
            fx = fv;
        }
    }
    let report = PlantFit {
        parameters: bounds
            .iter()
            .zip(&x)
            .map(|(b, v)| (b.key.to_string(), *v))
            .collect(),
        bounds: bounds.to_vec(),
        nominal_train_rms_mm: nominal * 1e3,
        fitted_train_rms_mm: fx * 1e3,
        evaluations: count,
    };
    Ok((x, report))
}

/// The closed loop in the fit's objective: a BMI-study run followed by the plant, counted as
/// `weight` runs (1: as one replay).
#[derive(Debug, Clone, Copy)]
pub struct ClosedLoopTerm<'a> {
    /// The run (long format, with a measured end effector).
    pub curves: &'a LongCurves,
    /// How many runs it counts as in the mean, in (0, 100].
    pub weight: f64,
    /// The controller's gains in the run.
    pub gains: ImpedanceGains,
    /// Where the run started.
    pub start: StartArg,
}

#[cfg(test)]
impl<'a> ClosedLoopTerm<'a> {
    /// A setpoint run of the BMI study that began at rest (the privileged baseline's
    /// conditions: 300·I N/m, from rest), counted as `weight` runs.
    #[must_use]
    pub fn setpoint_run_from_rest(curves: &'a LongCurves, weight: f64) -> Self {
        Self {
            curves,
            weight,
            gains: ImpedanceGains::paper_bci(),
            start: StartArg::Rest,
        }
    }
}

/// One run's RMS for the nominal and the fitted plant.
#[derive(Debug, Clone, Serialize)]
pub struct RunFit {
    /// Run ID.
    pub run: String,
    /// Held out of the fit.
    pub held_out: bool,
    /// Nominal plant, mm.
    pub nominal_rms_mm: f64,
    /// Fitted plant, mm.
    pub fitted_rms_mm: f64,
    /// The nominal plant given the same zero as the fitted one (None if the fitted plant does
    /// not zero the run), mm.
    pub nominal_zeroed_rms_mm: Option<f64>,
    /// Per setpoint step on the fitted plant, against the real robot (a closed-loop run that
    /// followed setpoints).
    pub steps: Option<super::track::StepsReport>,
}

/// `report.json` of `fit-plant`.
#[derive(Debug, Clone, Serialize)]
pub struct FitPlantReport {
    /// Format tag.
    pub schema: &'static str,
    /// The fit.
    pub fit: PlantFit,
    /// Per run.
    pub runs: Vec<RunFit>,
    /// The contact stage (None with `--fit-contact none`).
    pub contact: Option<ContactFit>,
}

/// The contact stage of `fit-plant`: where the nozzle was, fitted to a run's contact.
#[derive(Debug, Clone, Serialize)]
pub struct ContactFit {
    /// The run.
    pub run: String,
    /// The gains it was followed with.
    pub gains: super::GainsArg,
    /// The part of the run fitted, s.
    pub window_secs: [f64; 2],
    /// The fitted centre of the nozzle's cap, mm.
    pub nozzle_centre_mm: [f64; 2],
    /// The fitted depth: how far the centre is from the ADL task's along the pressing
    /// direction, mm (positive: farther in).
    pub depth_mm: f64,
    /// The ADL task's centre, mm.
    pub task_centre_mm: [f64; 2],
    /// The pressing direction, from the base x axis, rad.
    pub push_dir_rad: f64,
    /// The depth's bounds, mm.
    pub depth_bounds_mm: (f64, f64),
    /// Simulations of the run the search took.
    pub evaluations: usize,
    /// RMS by part of the run.
    pub parts: Vec<ContactPart>,
}

/// One part of the contact run: RMS distance to the measured end effector on both plants, each
/// with the ADL task's nozzle and with the fitted one, mm.
#[derive(Debug, Clone, Serialize)]
pub struct ContactPart {
    /// Which part: `whole run`, `before the contact` (`before (in the plant fit)` when
    /// `--fit-contact-approach` counts it), `the contact (fitted)`, `after the contact`.
    pub part: &'static str,
    /// Its time, s.
    pub window_secs: [f64; 2],
    /// The nominal plant, the task's nozzle.
    pub nominal_rms_mm: f64,
    /// The nominal plant, the fitted nozzle.
    pub nominal_fitted_nozzle_rms_mm: f64,
    /// The fitted plant, the task's nozzle.
    pub fitted_task_nozzle_rms_mm: f64,
    /// The fitted plant, the fitted nozzle (what `track --nozzle adl --plant` of the written file
    /// gives).
    pub fitted_rms_mm: f64,
}

/// Runs the contact stage on the fitted plant `effects` (the plant fixed) and reports it by part.
///
/// # Errors
/// A bad window or a failed simulation.
pub fn contact_stage(
    run: &str,
    gains: super::GainsArg,
    c: &ContactTerm<'_>,
    effects: &PlantEffects,
    approach_in_fit: bool,
) -> anyhow::Result<ContactFit> {
    let (centre, depth_m, _, evaluations) = fit_nozzle(c, effects, NOZZLE_DEPTH_EVALS)?;
    let task = ButtonConfig::default().centre_m;
    let (_, cx, cy) = c.curves.target()?;
    let end = cx
        .last()
        .map_or(0.0, |v| v.0)
        .max(cy.last().map_or(0.0, |v| v.0));
    let [a, b] = c.window;
    let mut windows = vec![("whole run", [0.0, end])];
    if a > 0.0 {
        let part = if approach_in_fit {
            "before (in the plant fit)"
        } else {
            "before the contact"
        };
        windows.push((part, [0.0, a]));
    }
    windows.push(("the contact (fitted)", [a, b.min(end)]));
    if b < end {
        windows.push(("after the contact", [b, end]));
    }
    let nominal = PlantEffects::default();
    let rms_mm = |e: &PlantEffects, centre_m: [f64; 2], w: [f64; 2]| -> anyhow::Result<f64> {
        Ok(contact_track(c, e, centre_m, Some(w))?.1 * 1e3)
    };
    let mut parts = Vec::new();
    for (part, w) in windows {
        parts.push(ContactPart {
            part,
            window_secs: w,
            nominal_rms_mm: rms_mm(&nominal, task, w)?,
            nominal_fitted_nozzle_rms_mm: rms_mm(&nominal, centre, w)?,
            fitted_task_nozzle_rms_mm: rms_mm(effects, task, w)?,
            fitted_rms_mm: rms_mm(effects, centre, w)?,
        });
    }
    let mm = |m: [f64; 2]| [m[0] * 1e3, m[1] * 1e3];
    Ok(ContactFit {
        run: run.to_string(),
        gains,
        window_secs: c.window,
        nozzle_centre_mm: mm(centre),
        depth_mm: depth_m * 1e3,
        task_centre_mm: mm(task),
        push_dir_rad: ButtonConfig::default().push_dir_rad,
        depth_bounds_mm: NOZZLE_DEPTH_BOUNDS_MM,
        evaluations,
        parts,
    })
}

/// What `fit-plant` prints of the contact stage: the fitted centre and a table by part, with how
/// many times closer the fitted plant is, against the nominal plant with the task's nozzle and
/// with the same (fitted) one.
fn contact_lines(c: &ContactFit) -> String {
    let mut out = format!(
        "contact of {} (gains {}), fitted over {}–{} s with the plant fixed: nozzle centre \
         ({:.1}, {:.1}) mm, {:+.2} mm along its pressing direction from the ADL task's ({:.1}, {:.1})\n\
         part                       window [s]   nominal  nominal, fitted nozzle  fitted, task's nozzle  fitted  closer by (same nozzle)\n",
        c.run,
        crate::wire::name_of(&c.gains),
        c.window_secs[0],
        c.window_secs[1],
        c.nozzle_centre_mm[0],
        c.nozzle_centre_mm[1],
        c.depth_mm,
        c.task_centre_mm[0],
        c.task_centre_mm[1],
    );
    for p in &c.parts {
        out += &format!(
            "{:<26} {:>5.0}–{:<5.0} {:>8.2} {:>23.2} {:>22.2} {:>7.2}  {:.2}× ({:.2}×)\n",
            p.part,
            p.window_secs[0],
            p.window_secs[1],
            p.nominal_rms_mm,
            p.nominal_fitted_nozzle_rms_mm,
            p.fitted_task_nozzle_rms_mm,
            p.fitted_rms_mm,
            p.nominal_rms_mm / p.fitted_rms_mm,
            p.nominal_fitted_nozzle_rms_mm / p.fitted_rms_mm,
        );
    }
    out
}

/// The printed line of one run: its RMS on both plants and how many times closer the fitted
/// plant is (nominal / fitted, the "at least twice as close"), also against the nominal
/// plant given the same zero where the fitted plant zeroes the run.
fn run_line(r: &RunFit) -> String {
    let closer = |nominal: f64| nominal / r.fitted_rms_mm;
    format!(
        "{}{}: nominal {:.2} mm, fitted {:.2} mm ({:.2}× as close){}",
        r.run,
        if r.held_out { " (held out)" } else { "" },
        r.nominal_rms_mm,
        r.fitted_rms_mm,
        closer(r.nominal_rms_mm),
        r.nominal_zeroed_rms_mm.map_or(String::new(), |z| format!(
            " (nominal with the same zero {z:.2} mm: {:.2}×)",
            closer(z)
        ))
    )
}

/// The tidy runs of a folder, split into those `fit-plant` replays and those it cannot.
#[derive(Debug, Clone, Default)]
pub struct RunFolder {
    /// The closed-loop runs (with twist commands), by ID in name order.
    pub runs: Vec<(String, TidyRun)>,
    /// The IDs of the runs without twist commands (system identification), left out.
    pub left_out: Vec<String>,
}

/// The closed-loop runs of a folder of tidy runs (`*_tidy.csv` with twist commands; the
/// system-identification runs, which have none, are left out).
///
/// # Errors
/// An unreadable folder or file, or a closed-loop file [`TidyRun::parse`] refuses.
pub fn closed_loop_runs(dir: &Path) -> anyhow::Result<RunFolder> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with("_tidy.csv"))
        })
        .collect();
    paths.sort();
    let (mut runs, mut left_out) = (Vec::new(), Vec::new());
    for p in &paths {
        let id = p
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .trim_end_matches("_tidy.csv")
            .to_string();
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        if TidyRun::has_twist_commands(&text) {
            let run = TidyRun::parse(&text).with_context(|| p.display().to_string())?;
            runs.push((id, run));
        } else {
            left_out.push(id);
        }
    }
    Ok(RunFolder { runs, left_out })
}

/// The `--fit-closed-loop` run (None for `none`): its path, its curves and the conditions it
/// is followed under, its run's as `track --attractor` takes them ([`RunConditions`]: for a
/// setpoint run the 300·I N/m of the BMI study's setpoint experiments, from rest unless its
/// first measured point is far from rest).
///
/// # Errors
/// An unreadable file, or an ADL run (it pressed a nozzle, which this term does not simulate:
/// `--fit-contact` takes it).
pub fn closed_loop_of(arg: &str) -> anyhow::Result<Option<(String, LongCurves, RunConditions)>> {
    if arg == "none" {
        return Ok(None);
    }
    let path = Path::new(arg);
    let context = || format!("--fit-closed-loop {arg}");
    let curves = LongCurves::read(path).with_context(context)?;
    let params = HsaParams::fpu_with_end_effector();
    let c = RunConditions::given(path, &curves, &params, None, None, None).with_context(context)?;
    if c.adl_run {
        bail!(
            "--fit-closed-loop {arg}: an ADL run (its file name says so) pressed a nozzle, \
             which the closed-loop term does not simulate; give it as --fit-contact"
        );
    }
    Ok(Some((arg.to_string(), curves, c)))
}

/// Runs `softbci experiment fit-plant`.
///
/// # Errors
/// Bad options, unreadable runs, a failed replay or an I/O error.
pub fn run(args: &ExperimentArgs) -> anyhow::Result<()> {
    let t = &args.track;
    let RunFolder { runs, left_out } = closed_loop_runs(&t.iser_dir)?;
    if !left_out.is_empty() {
        println!(
            "left out (no twist commands: system identification): {}",
            left_out.join(", ")
        );
    }
    if runs.len() < 2 {
        bail!(
            "{}: need at least two closed-loop runs",
            t.iser_dir.display()
        );
    }
    if !runs.iter().any(|(id, _)| *id == t.holdout) {
        bail!(
            "--holdout {}: no such run in {}",
            t.holdout,
            t.iser_dir.display()
        );
    }
    let train: Vec<&TidyRun> = runs
        .iter()
        .filter(|(id, _)| *id != t.holdout)
        .map(|(_, r)| r)
        .collect();
    let closed_loop = closed_loop_of(&t.fit_closed_loop)?;
    // The contact run: its approach counts in the plant's fit, its contact places the nozzle.
    let contact_run = match t.fit_contact.as_str() {
        "none" => None,
        path => {
            let curves = LongCurves::read(Path::new(path))
                .with_context(|| format!("--fit-contact {path}"))?;
            let window = match t.fit_contact_window.as_slice() {
                &[a, b] => [a, b],
                w => bail!("--fit-contact-window {w:?}: give START,END seconds"),
            };
            let approach = approach_window(&t.fit_contact_approach, window[0])?;
            Some((path.to_string(), curves, window, approach))
        }
    };
    let contact_gains = t.fit_contact_gains.gains()?;
    let approach_term = contact_run.as_ref().and_then(|(_, curves, _, approach)| {
        approach.map(|window| ContactTerm {
            curves,
            gains: contact_gains,
            window,
        })
    });
    let closed_term = match &closed_loop {
        Some((_, curves, c)) => Some(ClosedLoopTerm {
            curves,
            weight: t.fit_closed_loop_weight,
            gains: c.gains.gains()?,
            start: c.start,
        }),
        None => None,
    };
    let rest_pose = t.fit_zero.in_fit();
    let mut names = t.fit_params.clone();
    if rest_pose == RestPose::Measured && t.fit_params == DEFAULT_FIT_PARAMS.map(String::from) {
        names.retain(|n| !ZERO_SET.contains(&n.as_str()));
        println!("the rest offsets are the mean of the training runs' zeros (--fit-zero during)");
    }
    let bounds = bounds_of(&names)?;
    let (x, fit_report) = fit(
        &bounds,
        &train,
        closed_term,
        approach_term,
        rest_pose,
        Search {
            sweeps: t.fit_sweeps,
            polish: t.fit_polish,
            evals: 8,
        },
    )?;
    let zeroed = t.fit_zero.in_file();
    let mut effects = fitted_effects(&bounds, &x, rest_pose, &train)?;
    effects.set_rest_pose(zeroed);
    let mut nominal_zeroed = PlantEffects::default();
    nominal_zeroed.set_rest_pose(zeroed);
    let mut per_run = Vec::new();
    for (id, r) in &runs {
        per_run.push(RunFit {
            run: id.clone(),
            held_out: *id == t.holdout,
            nominal_rms_mm: replay_rms_m(r, &PlantEffects::default())? * 1e3,
            fitted_rms_mm: replay_rms_m(r, &effects)? * 1e3,
            nominal_zeroed_rms_mm: match zeroed {
                RestPose::Plant => None,
                RestPose::Measured => Some(replay_rms_m(r, &nominal_zeroed)? * 1e3),
            },
            steps: None,
        });
    }
    if let (Some((path, curves, conditions)), Some(c)) = (&closed_loop, &closed_term) {
        let (fitted_samples, fitted_rms) = closed_loop_track(c, &effects)?;
        per_run.push(RunFit {
            run: format!(
                "{path} (closed loop, attachment, gains {}, start {})",
                crate::wire::name_of(&conditions.gains),
                crate::wire::name_of(&conditions.start)
            ),
            held_out: false,
            nominal_rms_mm: closed_loop_rms_m(c, &PlantEffects::default())? * 1e3,
            fitted_rms_mm: fitted_rms * 1e3,
            nominal_zeroed_rms_mm: None,
            steps: super::track::compare_steps(curves, &fitted_samples),
        });
    }
    if let (Some(c), Some((path, ..))) = (&approach_term, &contact_run) {
        let [a, b] = c.window;
        per_run.push(RunFit {
            run: format!(
                "{path} {a}–{b} s (approach, from its first measured point, attachment, gains {})",
                crate::wire::name_of(&t.fit_contact_gains)
            ),
            held_out: false,
            nominal_rms_mm: approach_rms_m(c, &PlantEffects::default())? * 1e3,
            fitted_rms_mm: approach_rms_m(c, &effects)? * 1e3,
            nominal_zeroed_rms_mm: None,
            steps: None,
        });
    }
    let contact = match &contact_run {
        None => None,
        Some((path, curves, window, approach)) => {
            let term = ContactTerm {
                curves,
                gains: contact_gains,
                window: *window,
            };
            // The part before the contact is the fitted approach only if that is the window.
            let c = contact_stage(
                path,
                t.fit_contact_gains,
                &term,
                &effects,
                *approach == Some([0.0, window[0]]),
            )
            .with_context(|| format!("--fit-contact {path}"))?;
            effects
                .calibration
                .get_or_insert_with(Calibration::default)
                .nozzle_centre_m =
                Some([c.nozzle_centre_mm[0] * 1e-3, c.nozzle_centre_mm[1] * 1e-3]);
            Some(c)
        }
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let header = format!(
        "# Fitted by `softbci experiment fit-plant` to the iser-2023 closed-loop runs except {} \
         (held out){}{}{}{}; see docs/plant.md.\n",
        t.holdout,
        closed_loop.as_ref().map_or(String::new(), |(p, ..)| {
            let w = t.fit_closed_loop_weight;
            let weight = if w == 1.0 {
                String::new()
            } else {
                format!(" (counted as {w} runs, --fit-closed-loop-weight {w})")
            };
            format!(" and the closed loop of {p}{weight}")
        }),
        match (&approach_term, &contact_run) {
            (Some(c), Some((path, ..))) => format!(
                ", and {path} from its first measured point over {}–{} s, before its contact \
                 (gains {})",
                c.window[0],
                c.window[1],
                crate::wire::name_of(&t.fit_contact_gains)
            ),
            _ => String::new(),
        },
        contact.as_ref().map_or(String::new(), |c| format!(
            "; the nozzle's place (`[calibration] nozzle_centre_m`) to the contact of {} ({}–{} s, \
             gains {}, the plant fixed)",
            c.run,
            c.window_secs[0],
            c.window_secs[1],
            crate::wire::name_of(&c.gains)
        )),
        t.fit_zero.header_note()
    );
    let toml_text = header + &toml::to_string(&effects)?;
    let plant_path = args.out.join("plant-fitted.toml");
    std::fs::write(&plant_path, &toml_text)
        .with_context(|| format!("writing {}", plant_path.display()))?;
    let report = FitPlantReport {
        schema: "softbci.fit-plant.v6",
        fit: fit_report,
        runs: per_run,
        contact,
    };
    std::fs::write(
        args.out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    for r in &report.runs {
        println!("{}", run_line(r));
    }
    for steps in report.runs.iter().filter_map(|r| r.steps.as_ref()) {
        print!(
            "closed loop on the fitted plant, per step:\n{}",
            super::track::steps_table(steps)
        );
    }
    if let Some(c) = &report.contact {
        print!("{}", contact_lines(c));
    }
    for (k, v) in &report.fit.parameters {
        println!("{k} = {v:.4}");
    }
    println!("wrote {} and report.json", plant_path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use softbci_core::model::Vec2;
    use softbci_core::sim::effects::replay_actuation;

    use super::*;

    fn search(sweeps: usize, evals: usize) -> Search {
        Search {
            sweeps,
            polish: 0,
            evals,
        }
    }

    /// A synthetic run: a staircase of twist commands replayed on a known plant, from rest.
    fn synthetic(truth: &PlantEffects) -> TidyRun {
        let mut t_secs = Vec::new();
        let mut phi_rad = Vec::new();
        let levels = [[0.5, 0.5], [2.0, 1.0], [1.0, 2.5], [3.0, 3.0], [1.5, 0.5]];
        for k in 0..(5 * 40) {
            t_secs.push(f64::from(k) * 0.025);
            phi_rad.push(levels[(k / 40) as usize]);
        }
        let mut run = TidyRun {
            t_secs,
            phi_rad,
            ee_m: Vec::new(),
            rows_without_command: [0, 0],
        };
        let params = HsaParams::fpu_without_end_effector();
        let mut plant = EffectPlant::new(&params, PlantConfig::FAST, truth).unwrap();
        // A real run begins with the robot resting under gravity, not at q = 0.
        plant.step(&Vec2::zeros(), 2.0).unwrap();
        let rows = run.rows();
        run.ee_m = replay_actuation(&mut plant, &rows)
            .unwrap()
            .iter()
            .map(|s| Some([s.ee.x_m, s.ee.y_m]))
            .collect();
        run
    }

    #[test]
    fn a_replay_dead_time_and_the_servo_dead_time_are_told_apart_only_with_a_closed_loop() {
        let names = ["calibration.replay_dead_time_secs", "servo.dead_time_secs"];
        let bounds = bounds_of(&names).unwrap();
        let truth = effects_of(&bounds, &[0.17, 0.05]);
        let run = synthetic(&truth.for_open_loop_replay());
        // A closed loop of the same robot over two setpoints, its end effector logged at 10 Hz
        // (the replay delay does not act in it).
        let head = "curve,t_s,value_mm\n\
                    setpoint_x,0,15\nsetpoint_x,6,15\nsetpoint_x,6,-10\nsetpoint_x,12,-10\n\
                    setpoint_y,0,150\nsetpoint_y,6,150\nsetpoint_y,6,145\nsetpoint_y,12,145\n";
        let probe = unmeasured(head, [0.0, 135.0], 12.0);
        let (samples, _) =
            closed_loop_track(&ClosedLoopTerm::setpoint_run_from_rest(&probe, 1.0), &truth)
                .unwrap();
        let curves = measured_as(head, &samples);
        // The replay alone fixes its dead time and says nothing of the servo's own.
        let (x, _) = fit(&bounds, &[&run], None, None, RestPose::Plant, search(2, 10)).unwrap();
        assert!((x[0] - 0.17).abs() < 0.01, "{x:?}");
        // With the closed loop the servo's comes out too: only a delay in the loop slows it.
        let term = |weight| Some(ClosedLoopTerm::setpoint_run_from_rest(&curves, weight));
        let (x, _) = fit(
            &bounds,
            &[&run],
            term(1.0),
            None,
            RestPose::Plant,
            search(2, 10),
        )
        .unwrap();
        assert!(
            (x[0] - 0.17).abs() < 0.01 && (x[1] - 0.05).abs() < 0.01,
            "replay dead time {}, dead time {}",
            x[0],
            x[1]
        );
        // A weight counts the closed loop as that many runs in the mean (the nominal plant's
        // objective, which the fit reports beside its own).
        let nominal = PlantEffects::default();
        let (replay, closed) = (
            replay_rms_m(&run, &nominal).unwrap(),
            closed_loop_rms_m(
                &ClosedLoopTerm::setpoint_run_from_rest(&curves, 1.0),
                &nominal,
            )
            .unwrap(),
        );
        let (_, at_start) = fit(
            &bounds,
            &[&run],
            term(3.0),
            None,
            RestPose::Plant,
            search(0, 1),
        )
        .unwrap();
        let weighted = (replay + 3.0 * closed) / 4.0 * 1e3;
        assert!((at_start.nominal_train_rms_mm - weighted).abs() < 1e-9);
        assert!(
            (replay - closed).abs() > 1e-4,
            "the weight must make a difference"
        );
        for bad in [0.0, -1.0, f64::NAN, 1e3] {
            let e = fit(
                &bounds,
                &[&run],
                term(bad),
                None,
                RestPose::Plant,
                search(0, 1),
            )
            .unwrap_err();
            assert!(e.to_string().contains("--fit-closed-loop-weight"), "{e}");
        }
        // The fitted file keeps it beside a zero it asks for.
        let e = fitted_effects(&bounds, &x, RestPose::Measured, &[&run]).unwrap();
        let c = e.calibration.unwrap();
        assert_eq!(
            (c.replay_dead_time_secs, c.rest_pose),
            (Some(x[0]), RestPose::Measured)
        );
    }

    #[test]
    fn the_fit_recovers_a_known_rest_length_stiffness_coupling_and_shear_from_synthetic_replays() {
        let names = [
            "servo.dead_time_secs",
            "servo.max_speed_rad_per_s",
            "backlash.play_rad",
            "mismatch.stiffness_scale",
            "mismatch.sigma_a_eq_offset",
            "mismatch.elongation_scale",
            "mismatch.sigma_sh_eq_offset",
        ];
        let bounds = bounds_of(&names).unwrap();
        let truth_x = [0.0, 40.0, 0.0, 1.1, 0.01, 0.95, -0.015];
        let run = synthetic(&effects_of(&bounds, &truth_x));
        let (x, report) =
            fit(&bounds, &[&run], None, None, RestPose::Plant, search(5, 12)).unwrap();
        assert!(
            report.fitted_train_rms_mm < 0.2 * report.nominal_train_rms_mm,
            "{report:?}"
        );
        assert!((x[3] - 1.1).abs() < 0.03, "stiffness scale {}", x[3]);
        assert!((x[4] - 0.01).abs() < 0.003, "rest strain {}", x[4]);
        assert!((x[5] - 0.95).abs() < 0.02, "elongation coupling {}", x[5]);
        assert!((x[6] + 0.015).abs() < 0.003, "rest shear {}", x[6]);
    }

    #[test]
    fn a_fit_that_zeroes_each_replay_recovers_the_stiffness_of_runs_with_different_rest_lengths() {
        // Two runs of one robot whose rest length differs by 1.5 % (as from run to run in 2023):
        // one rest offset cannot serve both, the zero of each run can.
        let names = ["mismatch.stiffness_scale", "mismatch.elongation_scale"];
        let bounds = bounds_of(&names).unwrap();
        let all = bounds_of(&[names[0], names[1], "mismatch.sigma_a_eq_offset"]).unwrap();
        let runs: Vec<TidyRun> = [0.01, -0.005]
            .iter()
            .map(|&sa| synthetic(&effects_of(&all, &[1.1, 0.95, sa])))
            .collect();
        let train: Vec<&TidyRun> = runs.iter().collect();
        let (x, zeroed) = fit(
            &bounds,
            &train,
            None,
            None,
            RestPose::Measured,
            search(4, 12),
        )
        .unwrap();
        assert!((x[0] - 1.1).abs() < 0.03, "stiffness scale {}", x[0]);
        assert!((x[1] - 0.95).abs() < 0.02, "elongation coupling {}", x[1]);
        assert!(zeroed.fitted_train_rms_mm < 0.1, "{zeroed:?}");
        // The file's rest offset is the mean of the two zeros, and it asks for the zero.
        let e = fitted_effects(&bounds, &x, RestPose::Measured, &train).unwrap();
        let m = e.mismatch.unwrap();
        assert!((m.sigma_a_eq_offset[0] - 0.0025).abs() < 0.001, "{m:?}");
        assert_eq!(e.rest_pose(), RestPose::Measured);
        // Fitting one rest offset for both runs instead leaves each about 0.5 mm off.
        let (_, one) = fit(&all, &train, None, None, RestPose::Plant, search(4, 12)).unwrap();
        assert!(
            one.fitted_train_rms_mm > 3.0 * zeroed.fitted_train_rms_mm
                && one.fitted_train_rms_mm > 0.3,
            "{one:?} vs {zeroed:?}"
        );
        let e = fit(&all, &train, None, None, RestPose::Measured, search(1, 4)).unwrap_err();
        assert!(
            e.to_string()
                .contains("sigma_a_eq_offset is set by the runs' zeros"),
            "{e}"
        );
    }

    #[test]
    fn fit_parameters_are_named_by_plant_file_key_and_unknown_or_repeated_ones_are_refused() {
        let b = bounds_of(&["mismatch.stiffness_scale[1]", "servo.time_constant_secs"]).unwrap();
        let e = effects_of(&b, &[0.7, 0.08]);
        let m = e.mismatch.unwrap();
        assert_eq!(m.stiffness_scale, [1.0, 0.7], "only rod 1");
        assert_eq!(e.servo.unwrap().time_constant_secs, 0.08);
        let both = effects_of(&bounds_of(&["backlash.play_rad"]).unwrap(), &[0.05]);
        assert_eq!(both.backlash.unwrap().play_rad, [0.05, 0.05]);
        // Creep only where a creep key is fitted, from the starting time constant.
        assert!(e.creep.is_none() && both.creep.is_none());
        let c = effects_of(&bounds_of(&["creep.fraction[0]"]).unwrap(), &[0.2])
            .creep
            .unwrap();
        assert_eq!((c.fraction, c.time_constant_secs), ([0.2, 0.0], 5.0));
        let b = bounds_of(&["creep.time_constant_secs", "creep.fraction"]).unwrap();
        let c = effects_of(&b, &[1.5, 0.1]).creep.unwrap();
        assert_eq!((c.fraction, c.time_constant_secs), ([0.1, 0.1], 1.5));
        let b = bounds_of(&["calibration.replay_dead_time_secs"]).unwrap();
        let c = effects_of(&b, &[0.12]).calibration.unwrap();
        assert_eq!(
            (c.replay_dead_time_secs, c.rest_pose),
            (Some(0.12), RestPose::Plant)
        );
        // Every fittable key maps to a field (none reaches the unreachable arm).
        for f in FITTABLE {
            let _ = effects_of(&[f], &[f.start]);
            assert!(f.lo < f.hi && (f.lo..=f.hi).contains(&f.start), "{f:?}");
        }
        let e = bounds_of(&["mismatch.stifness_scale"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("stifness_scale") && e.contains("expected one of"),
            "{e}"
        );
        let e = bounds_of(&["backlash.play_rad", "backlash.play_rad"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("twice"), "{e}");
        assert!(bounds_of(&DEFAULT_FIT_PARAMS).is_ok());
        // The torque limit scales the no-load speed, which must be fitted beside it.
        let e = bounds_of(&["servo.stall_twist_rad"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs servo.max_speed_rad_per_s"), "{e}");
        let b = bounds_of(&["servo.stall_twist_rad", "servo.max_speed_rad_per_s"]).unwrap();
        let s = effects_of(&b, &[8.0, 6.0]).servo.unwrap();
        assert_eq!(
            (s.stall_twist_rad, s.max_speed_rad_per_s),
            (Some(8.0), Some(6.0))
        );
        let b = bounds_of(&["mismatch.shear_stiffness_scale[1]"]).unwrap();
        let m = effects_of(&b, &[2.5]).mismatch.unwrap();
        assert_eq!(m.shear_stiffness_scale, [1.0, 2.5]);
        let b = bounds_of(&["mismatch.shear_stiffness_scale"]).unwrap();
        let m = effects_of(&b, &[0.5]).mismatch.unwrap();
        assert_eq!(m.shear_stiffness_scale, [0.5, 0.5]);
    }

    /// The long-format run `head` (its attractor or setpoint curves) with its end effector held
    /// at `at_mm` until `end_secs`: a run to simulate before its end effector is known.
    fn unmeasured(head: &str, at_mm: [f64; 2], end_secs: f64) -> LongCurves {
        let [x, y] = at_mm;
        LongCurves::parse(&format!(
            "{head}endeffector_x,0,{x}\nendeffector_x,{end_secs},{x}\n\
             endeffector_y,0,{y}\nendeffector_y,{end_secs},{y}\n"
        ))
        .unwrap()
    }

    /// The long-format run `head` (its attractor curves) with `samples`' end effector, every
    /// fifth sample, as its measured end effector.
    fn measured_as(head: &str, samples: &[TrackSample]) -> LongCurves {
        let mut text = head.to_string();
        for (axis, of) in [("x", 0), ("y", 1)] {
            for s in samples.iter().step_by(5) {
                let v = [s.ee.x_m, s.ee.y_m][of] * 1e3;
                text += &format!("endeffector_{axis},{},{v}\n", s.t_secs);
            }
        }
        LongCurves::parse(&text).unwrap()
    }

    #[test]
    fn the_closed_loop_run_is_followed_under_its_experiment_s_conditions_and_an_adl_run_is_refused()
    {
        use super::super::GainsArg;
        let data = crate::test_kit::shared_dir().join("data/robot");
        let privileged = data.join("privileged_20231030_181558.csv");
        let (_, curves, c) = closed_loop_of(&privileged.display().to_string())
            .unwrap()
            .unwrap();
        assert_eq!((c.gains, c.start), (GainsArg::Isotropic, StartArg::Rest));
        // What the fit has always followed it under: 300·I N/m from rest.
        let term = ClosedLoopTerm::setpoint_run_from_rest(&curves, 1.0);
        assert_eq!(term.gains, c.gains.gains().unwrap());
        assert!(closed_loop_of("none").unwrap().is_none());
        // The ADL run pressed a nozzle: it belongs in --fit-contact, not here.
        let adl = data.join("adl_20231031_203004.csv");
        let e = format!(
            "{:#}",
            closed_loop_of(&adl.display().to_string()).unwrap_err()
        );
        assert!(
            e.contains("--fit-closed-loop") && e.contains("--fit-contact"),
            "{e}"
        );
        // A setpoint run logged mid-session starts where it was measured.
        let dir = std::env::temp_dir().join(format!("softbci-closed-loop-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let renamed = dir.join("bci_20231031_203004.csv");
        std::fs::copy(&adl, &renamed).unwrap();
        let (_, _, c) = closed_loop_of(&renamed.display().to_string())
            .unwrap()
            .unwrap();
        assert_eq!(
            (c.gains, c.start),
            (GainsArg::Isotropic, StartArg::Measured)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_approach_of_a_contact_run_counts_as_one_run_of_the_fit_and_ends_before_the_contact() {
        // A robot whose rods stiffen with twist less than the model's (twist stiffening 0.4)
        // followed an attractor from a bent pose, as the ADL run began: from (-20, 145) mm to
        // (10, 150) over 12 s, held to 20 s.
        let bounds = bounds_of(&["mismatch.twist_stiffness_scale"]).unwrap();
        let truth = effects_of(&bounds, &[0.4]);
        let head = "curve,t_s,value_mm\n\
                    attractor_x,0,-20\nattractor_x,12,10\nattractor_x,20,10\n\
                    attractor_y,0,145\nattractor_y,12,150\nattractor_y,20,150\n";
        let unmeasured = unmeasured(head, [-20.0, 145.0], 20.0);
        let gains = super::super::GainsArg::Run.gains().unwrap();
        let probe = ContactTerm {
            curves: &unmeasured,
            gains,
            window: [0.0, 20.0],
        };
        let task = ButtonConfig::default().centre_m;
        let (samples, _) = contact_track(&probe, &truth, task, None).unwrap();
        let curves = measured_as(head, &samples);
        let approach = ContactTerm {
            curves: &curves,
            ..probe
        };
        let nominal = PlantEffects::default();
        let off = approach_rms_m(&approach, &nominal).unwrap();
        assert!(off > 5e-4, "the nominal plant must differ: {off} m");
        // The approach alone recovers the twist stiffening.
        let (x, report) = fit(
            &bounds,
            &[],
            None,
            Some(approach),
            RestPose::Plant,
            search(2, 12),
        )
        .unwrap();
        assert!((x[0] - 0.4).abs() < 0.05, "twist stiffening {}", x[0]);
        assert!(
            report.fitted_train_rms_mm < 0.1 * report.nominal_train_rms_mm,
            "{report:?}"
        );
        // Beside a replay it counts as one run of the mean.
        let run = synthetic(&nominal);
        let (_, at_start) = fit(
            &bounds,
            &[&run],
            None,
            Some(approach),
            RestPose::Plant,
            search(0, 1),
        )
        .unwrap();
        let replay = replay_rms_m(&run, &nominal).unwrap();
        assert!((at_start.nominal_train_rms_mm - (replay + off) / 2.0 * 1e3).abs() < 1e-9);
        // The option: none, or a window ending by the contact's start.
        assert_eq!(approach_window("none", 74.0).unwrap(), None);
        assert_eq!(approach_window("0,74", 74.0).unwrap(), Some([0.0, 74.0]));
        assert_eq!(
            approach_window(" 10 , 60 ", 74.0).unwrap(),
            Some([10.0, 60.0])
        );
        let e = approach_window("0,80", 74.0).unwrap_err().to_string();
        assert!(
            e.contains("--fit-contact-approach 0,80") && e.contains("must end by 74"),
            "{e}"
        );
        for bad in ["60,10", "-1,10", "0,inf", "0", "0,1,2", "a,b"] {
            let e = approach_window(bad, 74.0).unwrap_err().to_string();
            assert!(e.contains(&format!("--fit-contact-approach {bad}")), "{e}");
        }
    }

    #[test]
    fn the_contact_stage_finds_where_a_synthetic_run_s_nozzle_was_and_reports_each_part() {
        // A robot (the nominal plant) pressed a nozzle 4 mm nearer than the ADL task's along the
        // pressing direction: the attractor goes 36 mm up from 6 s to 14 s and stays there, then
        // comes back.
        let truth_m = nozzle_at_depth(-0.004);
        let head = "curve,t_s,value_mm\n\
                    attractor_x,0,5\nattractor_x,22,5\n\
                    attractor_y,0,140\nattractor_y,6,140\nattractor_y,14,176\n\
                    attractor_y,18,176\nattractor_y,20,140\nattractor_y,22,140\n";
        let unmeasured = unmeasured(head, [5.0, 140.0], 22.0);
        let gains = super::super::GainsArg::Run.gains().unwrap();
        let probe = ContactTerm {
            curves: &unmeasured,
            gains,
            window: [6.0, 18.0],
        };
        let nominal = PlantEffects::default();
        let (samples, _) = contact_track(&probe, &nominal, truth_m, None).unwrap();
        let curves = measured_as(head, &samples);
        let term = ContactTerm {
            curves: &curves,
            ..probe
        };
        let c = contact_stage(
            "synthetic",
            super::super::GainsArg::Run,
            &term,
            &nominal,
            false,
        )
        .unwrap();
        // The depth is found to 0.1 mm (the bracket resolves it to about 0.05 mm), and the centre
        // is on the pressing line through the task's.
        assert!((c.depth_mm + 4.0).abs() < 0.1, "{c:?}");
        let along = nozzle_at_depth(c.depth_mm * 1e-3);
        for i in 0..2 {
            assert!(
                (c.nozzle_centre_mm[i] - along[i] * 1e3).abs() < 1e-9,
                "{c:?}"
            );
            assert!(
                (c.nozzle_centre_mm[i] - truth_m[i] * 1e3).abs() < 0.1,
                "{c:?}"
            );
        }
        assert_eq!(c.task_centre_mm, [5.0, 150.0]);
        assert_eq!(c.window_secs, [6.0, 18.0]);
        assert_eq!(c.evaluations, 1 + NOZZLE_DEPTH_EVALS, "{c:?}");
        let parts: Vec<_> = c.parts.iter().map(|p| (p.part, p.window_secs)).collect();
        assert_eq!(
            parts,
            [
                ("whole run", [0.0, 22.0]),
                ("before the contact", [0.0, 6.0]),
                ("the contact (fitted)", [6.0, 18.0]),
                ("after the contact", [18.0, 22.0]),
            ]
        );
        let contact = &c.parts[2];
        // The same plant with the fitted nozzle is within 0.2 mm of the run over the contact, the
        // task's nozzle at least 2 mm off; nominal and fitted plant are one here.
        assert!(contact.fitted_rms_mm < 0.2, "{contact:?}");
        assert!(contact.fitted_task_nozzle_rms_mm > 2.0, "{contact:?}");
        assert_eq!(contact.nominal_rms_mm, contact.fitted_task_nozzle_rms_mm);
        assert_eq!(contact.nominal_fitted_nozzle_rms_mm, contact.fitted_rms_mm);
        // Before the contact the nozzle is not touched: both nozzles give the same trace.
        let before = &c.parts[1];
        assert!(
            (before.fitted_rms_mm - before.fitted_task_nozzle_rms_mm).abs() < 1e-9,
            "{before:?}"
        );
        let lines = contact_lines(&c);
        assert!(
            lines.starts_with("contact of synthetic (gains run), fitted over 6–18 s with the plant fixed: nozzle centre ("),
            "{lines}"
        );
        assert!(
            lines.contains(&format!(
                "{:+.2} mm along its pressing direction from the ADL task's (5.0, 150.0)\n",
                c.depth_mm
            )),
            "{lines}"
        );
        assert_eq!(lines.lines().count(), 2 + 4, "{lines}");
        assert!(lines.contains("the contact (fitted)"), "{lines}");
        // A window that is not START < END is refused, naming the option.
        for w in [[18.0, 6.0], [f64::NAN, 6.0], [-1.0, 6.0]] {
            let bad = ContactTerm { window: w, ..term };
            let e = fit_nozzle(&bad, &nominal, 3).unwrap_err();
            assert!(e.to_string().contains("--fit-contact-window"), "{e}");
        }
    }

    #[test]
    fn a_run_s_line_says_how_many_times_closer_the_fitted_plant_is_with_and_without_the_zero() {
        let mut r = RunFit {
            run: "20230925_113825".into(),
            held_out: true,
            nominal_rms_mm: 2.25,
            fitted_rms_mm: 0.75,
            nominal_zeroed_rms_mm: Some(1.8),
            steps: None,
        };
        assert_eq!(
            run_line(&r),
            "20230925_113825 (held out): nominal 2.25 mm, fitted 0.75 mm (3.00× as close) \
             (nominal with the same zero 1.80 mm: 2.40×)"
        );
        r.held_out = false;
        r.nominal_zeroed_rms_mm = None;
        assert_eq!(
            run_line(&r),
            "20230925_113825: nominal 2.25 mm, fitted 0.75 mm (3.00× as close)"
        );
    }

    #[test]
    fn the_fit_takes_every_closed_loop_run_of_the_folder_and_leaves_out_the_system_identification()
    {
        let dir = crate::test_kit::shared_dir().join("data/robot/iser-2023");
        let RunFolder { runs, left_out } = closed_loop_runs(&dir).unwrap();
        let ids: Vec<&str> = runs.iter().map(|(id, _)| id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "20230925_092200",
                "20230925_093236",
                "20230925_094023",
                "20230925_095416",
                "20230925_102428",
                "20230925_113825"
            ]
        );
        assert_eq!(
            left_out,
            ["20230621_165020", "20230621_171345", "20230621_183620"]
        );
        // A run of another day in the folder is taken as well.
        let tmp = std::env::temp_dir().join(format!("softbci-fit-dir-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        let text =
            "t_s,phi_goal_1_rad,phi_goal_2_rad,ee_x_mm,ee_y_mm\n0,0,0,0,110\n0.025,1,1,0,110\n";
        std::fs::write(tmp.join("20231201_100000_tidy.csv"), text).unwrap();
        std::fs::write(tmp.join("notes.csv"), "not a run").unwrap();
        let RunFolder { runs, left_out } = closed_loop_runs(&tmp).unwrap();
        assert_eq!(runs.len(), 1);
        assert_eq!(runs[0].0, "20231201_100000");
        assert!(left_out.is_empty());
        let _ = std::fs::remove_dir_all(&tmp);
    }

    #[test]
    fn golden_section_finds_the_minimum_of_a_parabola_within_the_bracket() {
        let mut f = |v: f64| Ok((v - 0.3).powi(2));
        let (x, fx) = golden(&mut f, 0.0, 1.0, 20, 0.0, 0.09).unwrap();
        assert!((x - 0.3).abs() < 1e-3 && fx < 1e-6, "{x} {fx}");
    }
}
