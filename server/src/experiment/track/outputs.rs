//! What `softbci experiment track` writes: `report.json`, `trace.csv` (and `trace-compare.csv`
//! with `--compare`) and the figures.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::prelude::*;
use softbci_core::offline::runner::{Trace, TraceSample};

use super::super::figures;
use super::TrackRun;

fn trace_csv(run: &TrackRun) -> String {
    let mut t = String::from(
        "t_secs,ee_x_m,ee_y_m,ee_theta_rad,q_kappa,q_shear,q_axial,phi_cmd_1_rad,phi_cmd_2_rad,phi_rod_1_rad,phi_rod_2_rad,attractor_x_m,attractor_y_m,measured_ee_x_m,measured_ee_y_m,mocap_x_m,mocap_y_m\n",
    );
    let opt2 = |v: Option<[f64; 2]>| {
        v.map_or_else(|| ",".to_string(), |v| format!("{:.7},{:.7}", v[0], v[1]))
    };
    for (s, m) in run.samples.iter().zip(&run.measured_m) {
        let _ = writeln!(
            t,
            "{:.4},{:.7},{:.7},{:.6},{:.6},{:.6},{:.6},{:.5},{:.5},{:.5},{:.5},{},{},{}",
            s.t_secs,
            s.ee.x_m,
            s.ee.y_m,
            s.ee.theta_rad,
            s.q[0],
            s.q[1],
            s.q[2],
            s.phi_cmd_rad[0],
            s.phi_cmd_rad[1],
            s.phi_rod_rad[0],
            s.phi_rod_rad[1],
            opt2(s.attractor_m.map(|a| [a[0], a[1]])),
            opt2(*m),
            opt2(s.measured.map(|p| [p.x_m, p.y_m])),
        );
    }
    t
}

/// The run as the experiments' figure trace (fig_xy, fig_q, fig_phi), with the measured end
/// effector as the "goal" line left out.
fn figure_trace(run: &TrackRun) -> Trace {
    Trace {
        samples: run
            .samples
            .iter()
            .map(|s| TraceSample {
                t_secs: s.t_secs,
                ee_m: [s.ee.x_m, s.ee.y_m],
                attractor_m: s.attractor_m.map_or([s.ee.x_m, s.ee.y_m], |a| [a[0], a[1]]),
                goal_m: None,
                q: [s.q[0], s.q[1], s.q[2]],
                phi_rad: [s.phi_cmd_rad[0], s.phi_cmd_rad[1]],
                axis: softbci_core::bmi::Axis::X,
                force_n: 0.0,
                spraying: false,
            })
            .collect(),
        ..Trace::default()
    }
}

const SIM: RGBColor = RGBColor(31, 90, 180);
const MEASURED: RGBColor = RGBColor(200, 30, 30);
const TARGET: RGBColor = RGBColor(3, 128, 82);
const COMPARED: RGBColor = RGBColor(150, 150, 150);

/// `fig_track`: x and y in mm over time, simulated, measured and (attractor mode) the attractor.
fn draw_track<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    run: &TrackRun,
    trace: &Trace,
    title: &str,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = figures::titled(root, title)?;
    let areas = body.split_evenly((2, 1));
    // With a comparison the two simulated paths are named by their plants.
    let (sim_name, compared_name) = match &run.compared {
        Some(c) => (plant_label(&run.report.plant), plant_label(&c.report.plant)),
        None => ("simulated".to_string(), String::new()),
    };
    for (axis, area) in areas.iter().enumerate() {
        // A simulated end effector's coordinate over time, mm.
        let path = |r: &TrackRun| -> Vec<(f64, f64)> {
            r.samples
                .iter()
                .map(|s| (s.t_secs, [s.ee.x_m, s.ee.y_m][axis] * 1e3))
                .collect()
        };
        let meas: Vec<(f64, f64)> = run
            .samples
            .iter()
            .zip(&run.measured_m)
            .filter_map(|(s, m)| m.map(|m| (s.t_secs, m[axis] * 1e3)))
            .collect();
        let target: Vec<(f64, f64)> = run
            .samples
            .iter()
            .filter_map(|s| s.attractor_m.map(|a| (s.t_secs, a[axis] * 1e3)))
            .collect();
        // Drawn last on top: the simulated end effector (on the nominal plant it covers the
        // attractor it converges to).
        let mut series: Vec<figures::Series<'_>> = Vec::new();
        if !target.is_empty() {
            series.push(("attractor", TARGET, target));
        }
        if !meas.is_empty() {
            series.push(("measured", MEASURED, meas));
        }
        if let Some(other) = &run.compared {
            series.push((compared_name.as_str(), COMPARED, path(other)));
        }
        series.push((sim_name.as_str(), SIM, path(run)));
        let name = if axis == 0 { "x [mm]" } else { "y [mm]" };
        figures::line_panel(area, trace, name, &series)?;
    }
    Ok(())
}

/// `nominal plant`, `fitted plant`, or a plant file's name.
fn plant_label(plant: &str) -> String {
    match plant {
        "nominal" | "fitted" => format!("{plant} plant"),
        file => Path::new(file)
            .file_name()
            .map_or_else(|| file.to_string(), |n| n.to_string_lossy().into_owned()),
    }
}

fn write_track_figure(dir: &Path, run: &TrackRun, trace: &Trace) -> anyhow::Result<Vec<PathBuf>> {
    figures::register_font()?;
    let r = &run.report;
    let mut title = match r.rms {
        Some(e) => format!(
            "track {} — {} plant, RMS {:.2} mm",
            r.mode, r.plant, e.distance_mm
        ),
        None => format!("track {} — {} plant", r.mode, r.plant),
    };
    if let Some(c) = &r.comparison {
        title.push_str(&match c.rms {
            Some(e) => format!(" ({} plant {:.2} mm)", c.plant, e.distance_mm),
            None => format!(" (against the {} plant)", c.plant),
        });
    }
    let svg_path = dir.join("fig_track.svg");
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 640)).into_drawing_area();
        draw_track(&root, run, trace, &title)?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    std::fs::write(&svg_path, svg).with_context(|| format!("writing {}", svg_path.display()))?;
    let png_path = dir.join("fig_track.png");
    {
        let root = BitMapBackend::new(&png_path, (1000, 640)).into_drawing_area();
        draw_track(&root, run, trace, &title)?;
        root.present()
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", png_path.display()))?;
    }
    Ok(vec![svg_path, png_path])
}

/// Writes `trace.csv`, `report.json` and (when `draw`) the figures into `dir`; returns the files.
///
/// # Errors
/// On an I/O or drawing error.
pub fn write_outputs(dir: &Path, run: &TrackRun, draw: bool) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut files = Vec::new();
    let mut texts = vec![
        ("report.json", serde_json::to_string_pretty(&run.report)?),
        ("trace.csv", trace_csv(run)),
    ];
    if let Some(other) = &run.compared {
        texts.push(("trace-compare.csv", trace_csv(other)));
    }
    for (name, text) in texts {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        files.push(path);
    }
    if draw {
        let trace = figure_trace(run);
        files.extend(write_track_figure(dir, run, &trace)?);
        let ctx = figures::FigureContext {
            title: format!("track {} ({} plant)", run.report.mode, run.report.plant),
            adl: None,
            radius_m: 0.002,
        };
        files.extend(figures::write_all(dir, &trace, &ctx)?);
    }
    Ok(files)
}
