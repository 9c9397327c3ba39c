//! The ADL misalignment sweep: the button pressed from attractors off the nozzle axis.

use super::*;

/// One point of a [`misalignment_sweep`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MisalignmentPoint {
    /// Tangential offset of the attractor from the nozzle axis, m (signed along the cap tangent).
    pub offset_m: f64,
    /// The button still sprays at the end of the hold.
    pub spraying_at_end: bool,
    /// Where the end effector ended up along the cap, m.
    pub ee_offset_m: f64,
    /// Normal force at the end, N.
    pub normal_n: f64,
}

/// How much tangential misalignment of the command the contact tolerates with given gains.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MisalignmentSweep {
    /// Gains during the sweep.
    pub gains: ImpedanceGains,
    /// Every offset tried, in the order given.
    pub points: Vec<MisalignmentPoint>,
    /// Largest positive offset such that it and every smaller positive offset still spray, m.
    pub tolerated_positive_m: f64,
    /// The same on the negative side (as a magnitude), m.
    pub tolerated_negative_m: f64,
}

/// Attractor speed of the scripted sweep: the BCI's top speed, 0.2 mm per label at 17.86 Hz, m/s.
pub const SWEEP_SPEED_M_PER_S: f64 = 2e-4 * 125.0 / 7.0;

/// Presses the button with a scripted attractor (no participant) and then slides the attractor
/// along the cap by each offset in turn: down the nozzle axis to the task's goal, hold 2 s, move
/// sideways by the offset at [`SWEEP_SPEED_M_PER_S`], hold 3 s, and check whether it still sprays. The
/// workspace clamp is off so the scripted path is followed exactly; everything else is as in
/// `engine`/`world` (the participant is ignored).
///
/// # Errors
/// As [`run`].
pub fn misalignment_sweep(
    engine: &EngineConfig,
    world: &WorldConfig,
    task: &AdlTask,
    offsets_m: &[f64],
) -> Result<MisalignmentSweep, RunError> {
    let mut engine_cfg = engine.clone();
    engine_cfg.planner.clamp_to_workspace = false;
    let world_cfg = WorldConfig {
        level: ParticipantLevel::None,
        ..world.clone()
    };
    let b = task.button;
    let goal = Vec2::from(b.goal_m(task.press_depth_m));
    let above = Vec2::from(b.centre_m) - b.normal() * 0.003;
    let mut points = Vec::with_capacity(offsets_m.len());
    for &offset in offsets_m {
        if !offset.is_finite() {
            return Err(RunError::Invalid("offsets must be finite".into()));
        }
        let mut eng = Engine::new(engine_cfg.clone())?;
        let mut w = SimWorld::new(world_cfg.clone())?;
        let mut button = PushButton::new(b)?;
        let dt = 1.0 / engine_cfg.control_rate_hz;
        let mut out = Vec::new();
        let start = Vec2::from(engine_cfg.planner.start_m);
        let aside = goal + b.tangent() * offset;
        // Waypoints with the hold after reaching each, s.
        let path = [(start, 1.0), (above, 0.0), (goal, 2.0), (aside, 3.0)];
        handle(
            &mut eng,
            0.0,
            Command::Start(Protocol::Adl {
                target_m: [goal[0], goal[1]],
                gains: task.gains,
                duration_secs: 1e6,
            }),
            &mut out,
            "start protocol",
        )?;
        let mut k = 0u64;
        let mut target = start;
        for (waypoint, hold) in path {
            let mut hold_ticks = (hold / dt).round() as u64;
            loop {
                let d = waypoint - target;
                let reached = d.norm() <= 1e-12;
                if reached {
                    if hold_ticks == 0 {
                        break;
                    }
                    hold_ticks -= 1;
                } else {
                    let step = (SWEEP_SPEED_M_PER_S * dt).min(d.norm());
                    target += d * (step / d.norm());
                }
                k += 1;
                let t = k as f64 * dt;
                handle(
                    &mut eng,
                    t,
                    Command::SetAttractor([target[0], target[1]]),
                    &mut out,
                    "set attractor",
                )?;
                out.clear();
                w.step_with_force(&mut eng, t, &mut out, None, &button)?;
                let pose = w.plant().ee_pose();
                let v = w.plant().ee_velocity();
                button.after_step(&Vec2::new(pose.x_m, pose.y_m), &Vec2::new(v[0], v[1]));
            }
        }
        let pose = w.plant().ee_pose();
        let v = w.plant().ee_velocity();
        let c = button.contact(&Vec2::new(pose.x_m, pose.y_m), &Vec2::new(v[0], v[1]));
        points.push(MisalignmentPoint {
            offset_m: offset,
            spraying_at_end: c.normal_n >= b.spray_force_n,
            ee_offset_m: c.offset_m,
            normal_n: c.normal_n,
        });
    }
    let tolerated = |sign: f64| {
        let mut side: Vec<&MisalignmentPoint> =
            points.iter().filter(|p| p.offset_m * sign >= 0.0).collect();
        side.sort_by(|a, b| (a.offset_m * sign).total_cmp(&(b.offset_m * sign)));
        side.iter()
            .take_while(|p| p.spraying_at_end)
            .last()
            .map_or(0.0, |p| p.offset_m.abs())
    };
    Ok(MisalignmentSweep {
        gains: task.gains,
        tolerated_positive_m: tolerated(1.0),
        tolerated_negative_m: tolerated(-1.0),
        points,
    })
}
