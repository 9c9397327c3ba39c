//! `report.json`: the settings, one seed's report, and the aggregate over seeds.

use super::*;

/// The paper's figures, written beside ours.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PaperFigures {
    /// BCI run: steps reached within 2 mm.
    pub bci_steps_reached: u32,
    /// Steps in the run.
    pub steps: u32,
    /// BCI run: success rate as the paper states it (6 of 9).
    pub bci_success_rate: f64,
    /// BCI run: mean response time, s.
    pub bci_mean_response_time_secs: f64,
    /// Re-computation from the digitised plots (`shared/spec/bmi-pipeline.md` §(c.4)).
    pub digitised_success_rate: f64,
    /// Re-computation: mean response time, s.
    pub digitised_mean_response_time_secs: f64,
    /// The ADL task was done in, s.
    pub adl_done_secs: f64,
}

/// The paper's numbers.
pub const PAPER: PaperFigures = PaperFigures {
    bci_steps_reached: 6,
    steps: 9,
    bci_success_rate: 6.0 / 9.0,
    bci_mean_response_time_secs: 21.5,
    digitised_success_rate: 5.0 / 9.0,
    digitised_mean_response_time_secs: 19.7,
    adl_done_secs: 86.0,
};

/// How the run was configured (written into the reports).
#[derive(Debug, Clone, Serialize)]
pub struct RunSettings {
    /// `setpoint`, `privileged` or `adl`.
    pub kind: String,
    /// `label`, `signal` or `none`.
    pub participant: ParticipantLevel,
    /// Parameter preset.
    pub model: ParticipantPreset,
    /// Label-level participant (label level).
    pub label: Option<LabelParticipantConfig>,
    /// Intent policy in force.
    pub policy: PolicyConfig,
    /// Workspace clamp of the attractor.
    pub clamp_to_workspace: bool,
    /// Probability dead band.
    pub dead_band: f64,
    /// Integral action (gain 0: off).
    pub integral: IntegralConfig,
    /// Setpoint sequence name.
    pub sequence: String,
    /// Setpoint steps.
    pub steps: Vec<SetpointStep>,
    /// ADL task (ADL only).
    pub adl: Option<AdlTask>,
    /// ADL gains preset.
    pub adl_gains: Option<GainsArg>,
    /// ADL: who set the stiffness.
    pub adl_stiffness: Option<StiffnessArg>,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// The real-EEG participant's recording, decoder CV and EEG available (real-EEG level).
    pub eeg: Option<EegSourceSummary>,
    /// `--plant`: `nominal`, `fitted` or the plant file.
    pub plant: String,
    /// The plant's effects (every one `None` on the nominal plant).
    pub plant_effects: PlantEffects,
}

/// `report.json` of one seed.
#[derive(Debug, Clone, Serialize)]
pub struct SingleReport {
    /// Format tag.
    pub schema: &'static str,
    /// How the run was configured.
    pub settings: RunSettings,
    /// Seed.
    pub seed: u64,
    /// Fraction of steps reached (setpoint runs).
    pub success_rate: Option<f64>,
    /// Mean response time over the reached steps, s.
    pub mean_response_time_secs: Option<f64>,
    /// The decoder's calibration CV: imagery trial-wise CV balanced accuracy over windows
    /// (signal level: the simulated calibration; real-EEG level: the training runs).
    pub calibration_cv_balanced_accuracy: Option<f64>,
    /// Real-EEG level: balanced accuracy of the imagery labels decoded during the task, scored
    /// against the EEG played over each label's window (pseudo-online).
    pub online_imagery_balanced_accuracy: Option<f64>,
    /// Setpoint metrics with every step.
    pub setpoint: Option<SetpointReport>,
    /// ADL metrics.
    pub adl: Option<AdlReport>,
    /// ADL: misalignment sweeps (task gains first, then the isotropic BCI gains).
    pub misalignment: Vec<MisalignmentSweep>,
    /// Decoder calibration (signal level; real-EEG level: the training runs).
    pub calibration: Option<runner::CalibrationSummary>,
    /// Real-EEG level: every pseudo-online label figure.
    pub online: Option<OnlineAccuracy>,
    /// Real-EEG level: seconds of each class available and played, reuse, joins.
    pub eeg_play: Option<PlayStats>,
    /// Axis switches by jaw clench.
    pub axis_switches: usize,
    /// ADL: impedance preset switches (task time s, preset, by jaw clench).
    pub preset_changes: Vec<(f64, String, bool)>,
    /// Engine counters.
    pub counters: softbci_core::engine::Counters,
    /// The paper's figures.
    pub paper: PaperFigures,
}

/// Mean, sample standard deviation, extremes and count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1); 0 for one value.
    pub sd: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Values.
    pub n: usize,
}

impl Stat {
    /// Statistics of the finite values (None if there are none).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Some(Self {
            mean,
            sd,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            n,
        })
    }
}

/// Per-step figures over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct StepAggregate {
    /// Step index.
    pub index: usize,
    /// Setpoint, m.
    pub setpoint_m: [f64; 2],
    /// Fraction of seeds that reached it.
    pub success_fraction: f64,
    /// Response time over the seeds that reached it, s.
    pub response_time_secs: Option<Stat>,
    /// Smallest distance reached, m.
    pub min_distance_m: Option<Stat>,
}

/// Aggregate metrics over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    /// Per-seed success rate.
    pub success_rate: Option<Stat>,
    /// Per-seed mean response time, s.
    pub mean_response_time_secs: Option<Stat>,
    /// Per-seed mean time within the radius, s.
    pub mean_time_within_secs: Option<Stat>,
    /// Per-seed RMSE, m.
    pub rmse_m: Option<Stat>,
    /// Per step.
    pub steps: Vec<StepAggregate>,
    /// ADL: time to the first spray, s (over the seeds that sprayed).
    pub time_to_first_spray_secs: Option<Stat>,
    /// ADL: fraction of seeds that sprayed.
    pub sprayed_fraction: Option<f64>,
    /// ADL: spray duration, s.
    pub spray_duration_secs: Option<Stat>,
    /// ADL: peak force, N.
    pub peak_force_n: Option<Stat>,
    /// ADL: attractor offset from the nozzle axis tolerated while spraying, m.
    pub max_attractor_offset_spraying_m: Option<Stat>,
    /// Axis switches per run.
    pub axis_switches: Option<Stat>,
    /// ADL: slips off the cap per run.
    pub slips: Option<Stat>,
    /// ADL: preset switches per run.
    pub preset_switches: Option<Stat>,
    /// ADL: task time of the first switch to `press`, s (participant stiffness).
    pub first_press_secs: Option<Stat>,
    /// Imagery CV balanced accuracy of the calibration (signal level: simulated; real-EEG
    /// level: the training runs, the same every seed).
    pub imagery_cv_balanced_accuracy: Option<Stat>,
    /// Real-EEG level: pseudo-online imagery label accuracy during the task.
    pub online_imagery_accuracy: Option<Stat>,
    /// Real-EEG level: pseudo-online imagery label balanced accuracy during the task.
    pub online_imagery_balanced_accuracy: Option<Stat>,
    /// Real-EEG level: pseudo-online jaw label balanced accuracy during the task.
    pub online_jaw_balanced_accuracy: Option<Stat>,
    /// Real-EEG level: lag-1 correlation of the imagery label errors during the task.
    pub online_imagery_error_correlation: Option<Stat>,
    /// Real-EEG level: imagery seconds played / available.
    pub imagery_reuse_factor: Option<Stat>,
    /// Real-EEG level: rest seconds played / available.
    pub rest_reuse_factor: Option<Stat>,
}

/// One seed's headline numbers in the aggregate report.
#[derive(Debug, Clone, Serialize)]
pub struct RunLine {
    /// Seed.
    pub seed: u64,
    /// Success rate.
    pub success_rate: Option<f64>,
    /// Mean response time, s.
    pub mean_response_time_secs: Option<f64>,
    /// ADL: time to the first spray, s.
    pub time_to_first_spray_secs: Option<f64>,
    /// Real-EEG level: pseudo-online imagery label balanced accuracy.
    pub online_imagery_balanced_accuracy: Option<f64>,
}

/// `report.json` of several seeds.
#[derive(Debug, Clone, Serialize)]
pub struct AggregateReport {
    /// Format tag.
    pub schema: &'static str,
    /// How the runs were configured (the seed varies).
    pub settings: RunSettings,
    /// Seeds run.
    pub seeds: Vec<u64>,
    /// Mean over seeds of the success rate.
    pub success_rate: Option<f64>,
    /// Mean over seeds of the mean response time, s.
    pub mean_response_time_secs: Option<f64>,
    /// Mean over seeds of the decoder's calibration CV balanced accuracy (imagery, windows).
    pub calibration_cv_balanced_accuracy: Option<f64>,
    /// Mean over seeds of the pseudo-online imagery label balanced accuracy (real-EEG level).
    pub online_imagery_balanced_accuracy: Option<f64>,
    /// Everything as mean ± sd.
    pub aggregate: Aggregate,
    /// Per seed.
    pub runs: Vec<RunLine>,
    /// ADL: misalignment sweeps (deterministic, run once).
    pub misalignment: Vec<MisalignmentSweep>,
    /// The paper's figures.
    pub paper: PaperFigures,
}

/// The metrics of a simulated run: the Engine's setpoint report (every tick), the ADL monitor's.
pub fn run_metrics(r: &RunResult) -> RunMetrics {
    RunMetrics::new(r.setpoint.as_ref(), r.adl.as_ref(), &r.trace)
}

pub(super) fn single(
    settings: &RunSettings,
    r: &RunResult,
    sweeps: &[MisalignmentSweep],
) -> SingleReport {
    let m = run_metrics(r);
    SingleReport {
        schema: "softbci.experiment.v2",
        settings: settings.clone(),
        seed: r.seed,
        success_rate: m.success_rate,
        mean_response_time_secs: m.mean_response_time_secs,
        calibration_cv_balanced_accuracy: r.calibration.map(|c| c.imagery_cv_balanced_accuracy),
        online_imagery_balanced_accuracy: r.online.and_then(|o| o.imagery_balanced_accuracy),
        setpoint: r.setpoint.clone(),
        adl: r.adl,
        misalignment: sweeps.to_vec(),
        calibration: r.calibration,
        online: r.online,
        eeg_play: r.eeg_play,
        axis_switches: m.axis_switches,
        preset_changes: r.trace.preset_changes.clone(),
        counters: r.counters,
        paper: PAPER,
    }
}

pub(super) fn aggregate(
    settings: &RunSettings,
    seeds: &[u64],
    results: &[RunResult],
    sweeps: &[MisalignmentSweep],
) -> AggregateReport {
    let metrics: Vec<RunMetrics> = results.iter().map(run_metrics).collect();
    let sp: Vec<&SetpointReport> = results.iter().filter_map(|r| r.setpoint.as_ref()).collect();
    let adl: Vec<&AdlReport> = results.iter().filter_map(|r| r.adl.as_ref()).collect();
    let n_steps = sp.first().map_or(0, |s| s.steps.len());
    let steps = (0..n_steps)
        .map(|i| {
            let runs: Vec<_> = sp.iter().filter_map(|s| s.steps.get(i)).collect();
            StepAggregate {
                index: i,
                setpoint_m: runs.first().map_or([0.0; 2], |s| s.setpoint_m),
                success_fraction: runs.iter().filter(|s| s.success).count() as f64
                    / runs.len().max(1) as f64,
                response_time_secs: Stat::of(runs.iter().filter_map(|s| s.response_time_secs)),
                min_distance_m: Stat::of(runs.iter().map(|s| s.min_distance_m)),
            }
        })
        .collect();
    let agg = Aggregate {
        success_rate: Stat::of(metrics.iter().filter_map(|m| m.success_rate)),
        mean_response_time_secs: Stat::of(metrics.iter().filter_map(|m| m.mean_response_time_secs)),
        mean_time_within_secs: Stat::of(metrics.iter().filter_map(|m| m.mean_time_within_secs)),
        rmse_m: Stat::of(metrics.iter().filter_map(|m| m.rmse_m)),
        steps,
        time_to_first_spray_secs: Stat::of(
            metrics.iter().filter_map(|m| m.time_to_first_spray_secs),
        ),
        sprayed_fraction: (!adl.is_empty()).then(|| {
            adl.iter()
                .filter(|a| a.time_to_first_spray_secs.is_some())
                .count() as f64
                / adl.len() as f64
        }),
        spray_duration_secs: Stat::of(metrics.iter().filter_map(|m| m.spray_duration_secs)),
        peak_force_n: Stat::of(adl.iter().map(|a| a.peak_force_n)),
        max_attractor_offset_spraying_m: Stat::of(
            adl.iter()
                .filter(|a| a.time_to_first_spray_secs.is_some())
                .map(|a| a.max_attractor_offset_spraying_m),
        ),
        axis_switches: Stat::of(metrics.iter().map(|m| m.axis_switches as f64)),
        slips: Stat::of(adl.iter().map(|a| f64::from(a.slips))),
        preset_switches: (!adl.is_empty())
            .then(|| Stat::of(metrics.iter().map(|m| m.preset_switches as f64)))
            .flatten(),
        first_press_secs: Stat::of(results.iter().filter_map(|r| {
            r.trace
                .preset_changes
                .iter()
                .find(|c| c.1 == "press")
                .map(|c| c.0)
        })),
        imagery_cv_balanced_accuracy: Stat::of(
            results
                .iter()
                .filter_map(|r| r.calibration.map(|c| c.imagery_cv_balanced_accuracy)),
        ),
        online_imagery_accuracy: Stat::of(
            results
                .iter()
                .filter_map(|r| r.online.and_then(|o| o.imagery_accuracy)),
        ),
        online_imagery_balanced_accuracy: Stat::of(
            results
                .iter()
                .filter_map(|r| r.online.and_then(|o| o.imagery_balanced_accuracy)),
        ),
        online_jaw_balanced_accuracy: Stat::of(
            results
                .iter()
                .filter_map(|r| r.online.and_then(|o| o.jaw_balanced_accuracy)),
        ),
        online_imagery_error_correlation: Stat::of(
            results
                .iter()
                .filter_map(|r| r.online.and_then(|o| o.imagery_error_correlation)),
        ),
        imagery_reuse_factor: Stat::of(
            results
                .iter()
                .filter_map(|r| r.eeg_play.map(|p| p.imagery.reuse_factor)),
        ),
        rest_reuse_factor: Stat::of(
            results
                .iter()
                .filter_map(|r| r.eeg_play.map(|p| p.rest.reuse_factor)),
        ),
    };
    AggregateReport {
        schema: "softbci.experiment.aggregate.v2",
        settings: settings.clone(),
        seeds: seeds.to_vec(),
        success_rate: agg.success_rate.map(|s| s.mean),
        mean_response_time_secs: agg.mean_response_time_secs.map(|s| s.mean),
        calibration_cv_balanced_accuracy: agg.imagery_cv_balanced_accuracy.map(|s| s.mean),
        online_imagery_balanced_accuracy: agg.online_imagery_balanced_accuracy.map(|s| s.mean),
        aggregate: agg,
        runs: results
            .iter()
            .zip(&metrics)
            .map(|(r, m)| RunLine {
                seed: r.seed,
                success_rate: m.success_rate,
                mean_response_time_secs: m.mean_response_time_secs,
                time_to_first_spray_secs: m.time_to_first_spray_secs,
                online_imagery_balanced_accuracy: r
                    .online
                    .and_then(|o| o.imagery_balanced_accuracy),
            })
            .collect(),
        misalignment: sweeps.to_vec(),
        paper: PAPER,
    }
}
