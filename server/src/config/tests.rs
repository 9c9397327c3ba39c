use super::*;

#[test]
fn defaults_parse_and_validate() {
    let settings = Config::from_layers(None).unwrap().validate().unwrap();
    assert_eq!(settings.bind.to_string(), "127.0.0.1:8080");
    assert_eq!(settings.token, None);
    assert_eq!(settings.engine.control_rate_hz, 200.0);
    assert_eq!(settings.engine.gains, ImpedanceGains::paper_bci());
    assert!((settings.engine.planner.step_m - 2e-4).abs() < 1e-18);
    assert_eq!(settings.world.level, ParticipantLevel::Signal);
}

#[test]
fn an_overlay_changes_only_the_keys_it_names() {
    let cfg = Config::from_layers(Some((
        "[server]\nbind = \"127.0.0.1:9000\"\n[control]\nrate_hz = 200.0\n",
        "user.toml",
    )))
    .unwrap();
    assert_eq!(cfg.server.bind, "127.0.0.1:9000");
    assert_eq!(cfg.server.recordings, PathBuf::from("recordings"));
    assert_eq!(cfg.validate().unwrap().engine.control_rate_hz, 200.0);
}

#[test]
fn the_default_presets_load_and_a_bad_preset_names_its_field() {
    let settings = Config::from_layers(None).unwrap().validate().unwrap();
    let bank = &settings.engine.presets;
    let press = bank.gains(bank.index_of("press").unwrap()).unwrap();
    assert!((press.kp() - ImpedanceGains::paper_adl().kp()).norm() < 1e-9);
    assert_eq!(bank.cycle_names().collect::<Vec<_>>(), ["free", "press"]);
    assert!(!settings.engine.contact.enabled && !bank.locked());
    let preset = |k_par: &str| {
        format!(
            "[presets]\ncycle = [\"a\"]\n[[presets.preset]]\nname = \"a\"\nk_perp_n_per_m = 500.0\n\
             k_par_n_per_m = {k_par}\ntheta_perp_rad = 1.31\nkd_ns_per_m = 1.5\n"
        )
    };
    assert!(
        Config::from_layers(Some((&preset("50.0"), "u.toml")))
            .unwrap()
            .validate()
            .is_ok()
    );
    for bad in ["0.0", "-50.0", "1e6"] {
        let err = Config::from_layers(Some((&preset(bad), "u.toml")))
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("presets") && err.contains("k_par_n_per_m"),
            "{bad}: {err}"
        );
    }
}

#[test]
fn the_simulated_robot_can_be_the_fitted_plant_with_integral_action() {
    let cfg = Config::from_layers(Some((
        "[sim]\nplant = \"fitted\"\n[control]\nintegral_gain_per_s = 1.0\nintegral_max_mm = 40.0\n",
        "user.toml",
    )))
    .unwrap();
    let s = cfg.validate().unwrap();
    let fitted = crate::experiment::track::load_plant("fitted").unwrap();
    assert!(!fitted.is_nominal());
    assert_eq!(s.world.effects, fitted);
    assert_eq!(s.engine.integral.gain_per_s, 1.0);
    assert!((s.engine.integral.max_offset_m - 0.040).abs() < 1e-15);
    // The defaults: the controller's own model, no integral action (as the paper).
    let d = Config::from_layers(None).unwrap().validate().unwrap();
    assert!(d.world.effects.is_nominal());
    assert_eq!(d.engine.integral.gain_per_s, 0.0);
}

#[test]
fn unknown_keys_are_rejected_with_the_file_name() {
    let err = Config::from_layers(Some(("[server]\nbnd = \"x\"\n", "user.toml"))).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("user.toml") && msg.contains("bnd"), "{msg}");
}

#[test]
fn bad_values_name_their_key() {
    for (toml, key) in [
        ("[server]\nbind = \"nowhere\"\n", "server.bind"),
        ("[control]\nkp_n_per_m = -1.0\n", "control.kp_n_per_m"),
        ("[control]\nlaw = \"pid\"\n", "control.law"),
        ("[planner]\ndead_band = 0.7\n", "planner"),
        (
            "[sources]\nparticipant = \"robot\"\n",
            "sources.participant",
        ),
        (
            "[participant]\nimagery_accuracy = 1.5\n",
            "participant.imagery_accuracy",
        ),
        ("[sim]\nintegrator = \"rk4\"\n", "sim.integrator"),
        ("[sim]\nplant = \"no/such/plant.toml\"\n", "sim.plant"),
        (
            "[control]\nintegral_gain_per_s = -1.0\n",
            "control.integral_gain_per_s",
        ),
        (
            "[control]\nintegral_max_mm = 0.0\n",
            "control.integral_max_mm",
        ),
        ("[sources]\neeg = \"bluetooth\"\n", "sources.eeg"),
        ("[sources]\nrobot = \"dynamixel\"\n", "sources.pose"),
        ("[sources]\npose = \"natnet\"\n", "sources.pose"),
        ("[sources]\neeg = \"replay\"\n", "eeg.replay.file"),
        (
            "[pose.natnet]\nbase_body_id = \"three\"\n[sources]\nrobot = \"dynamixel\"\npose = \"natnet\"\neeg = \"lsl\"\n",
            "pose.natnet",
        ),
        (
            "[eeg.lsl]\nstall_ms = 3\nbogus = 1\n[sources]\neeg = \"lsl\"\n",
            "eeg.lsl",
        ),
        // Device sections are validated whether or not their device is selected.
        ("[robot.dynamixel]\nbaud_rate = 57600\n", "robot.dynamixel"),
        ("[pose.natnet]\ndata_port = \"x\"\n", "pose.natnet"),
        ("[pose.bogus]\nx = 1\n", "[pose.bogus]"),
        ("[robot.servo]\n", "[robot.servo]"),
        ("[eeg.openvibe]\njaw_prot = 1\n", "eeg.openvibe"),
        ("[eeg.replay]\nloop = true\n", "eeg.replay"),
        ("[eeg.lsl]\nbogus = 1\n", "eeg.lsl"),
        ("[eeg.edf]\n", "[eeg.edf]"),
        (
            "[outlets.lsl_streams]\nlabel_name = \"x\"\n",
            "outlets.lsl_streams",
        ),
        (
            "[server]\nallowed_origins = [\"lab.example\"]\n",
            "server.allowed_origins",
        ),
        (
            "[server]\nallowed_origins = [\"http://lab.example/console\"]\n",
            "server.allowed_origins",
        ),
    ] {
        // A closed-set key's unknown name is refused as the file is read, the rest in validation.
        let msg = Config::from_layers(Some((toml, "u.toml")))
            .and_then(|cfg| cfg.validate())
            .unwrap_err()
            .to_string();
        assert!(msg.contains(key), "{toml}: {msg}");
    }
}

#[test]
fn the_real_eeg_participant_needs_its_recording() {
    let cfg = Config::from_layers(Some(("[sources]\nparticipant = \"eeg\"\n", "u.toml"))).unwrap();
    let msg = cfg.validate().unwrap_err().to_string();
    assert!(
        msg.contains("participant.eeg") && msg.contains("eeg_play_runs"),
        "{msg}"
    );
    let toml = "[sources]\nparticipant = \"eeg\"\n[participant.eeg]\neeg_dir = \"S007\"\n\
                eeg_train_runs = \"R04,R08\"\neeg_play_runs = \"R12\"\n";
    let settings = Config::from_layers(Some((toml, "u.toml")))
        .unwrap()
        .validate()
        .unwrap();
    assert_eq!(settings.world.level, ParticipantLevel::Eeg);
    let e = settings.eeg_participant.unwrap();
    assert_eq!(e.eeg_play_runs.as_deref(), Some("R12"));
    assert_eq!(
        e.eeg_classes, "T0=rest,T2=imagery",
        "defaults fill the rest"
    );
    let bad = "[participant.eeg]\neeg_dir = \"S007\"\nbogus = 1\n";
    assert!(Config::from_layers(Some((bad, "u.toml"))).is_err());
}

#[test]
fn a_closed_set_key_lists_its_names() {
    for (toml, key, names) in [
        (
            "[control]\nlaw = \"pid\"\n",
            "control.law",
            &["reference_3x3", "paper_2x3"][..],
        ),
        (
            "[sources]\neeg = \"bluetooth\"\n",
            "sources.eeg",
            &["simulated", "replay", "lsl", "openvibe", "none"],
        ),
        (
            "[session]\nautostart = \"adl\"\n",
            "session.autostart",
            &["none", "free_control"],
        ),
        (
            "[sim]\nintegrator = \"rk4\"\n",
            "sim.integrator",
            &["rosenbrock", "euler"],
        ),
    ] {
        let msg = Config::from_layers(Some((toml, "u.toml")))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("u.toml") && msg.contains(key), "{msg}");
        assert!(names.iter().all(|n| msg.contains(n)), "{msg}");
    }
    assert_eq!(
        parse_name::<RobotSource>("dynamixel"),
        Ok(RobotSource::Dynamixel)
    );
    assert!(
        parse_name::<PoseSource>("mocap")
            .unwrap_err()
            .contains("natnet")
    );
}
