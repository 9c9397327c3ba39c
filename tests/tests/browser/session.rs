//! An experimenter calibrates, trains, accepts and drives from the dashboard.

use std::time::Duration;

use serde_json::{Value, json};
use softbci_e2e::Console;
use softbci_e2e::browser::{Browser, rest};

use super::{SPED_UP_SIGNAL, WAIT, clicked, dashboard, f, live};

/// The number in a "81.3 %"-style cell, as a fraction.
fn percent(text: &str) -> f64 {
    let n: f64 = text
        .trim()
        .split(' ')
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not a percentage: {text:?}"));
    n / 100.0
}

/// The cells of the report's metrics row `name` for classifier `which`: [OpenViBE, trial-wise].
async fn report_row(b: &Browser, which: &str, name: &str) -> Vec<String> {
    let script = format!(
        "const rows = [...document.querySelectorAll('#report section[data-classifier={which}] table.metrics tr')]; \
         const r = rows.find((r) => r.querySelector('th')?.textContent === {name:?}); \
         return r ? [...r.querySelectorAll('td')].map((d) => d.textContent) : null;"
    );
    let v = b.eval(&script).await;
    v.as_array()
        .unwrap_or_else(|| panic!("no {name:?} row for {which}"))
        .iter()
        .map(|c| c.as_str().unwrap().to_owned())
        .collect()
}

/// Runs an imagery calibration from the dashboard's form and waits until the list shows it
/// complete with its cues; returns its folder.
async fn calibrate(b: &Browser, trials_per_class: usize, seed: u64) -> String {
    b.select("session-kind", "imagery_calibration").await;
    b.fill("opt-trials", &trials_per_class.to_string()).await;
    b.fill("opt-seed", &seed.to_string()).await;
    b.fill("opt-note", "P01 browser").await;
    assert_eq!(
        b.eval("return document.getElementById('opt-trials').value;")
            .await,
        json!(trials_per_class.to_string())
    );
    let started = clicked(
        b,
        "session-start",
        "session-msg",
        "started imagery calibration: ",
    )
    .await;
    let folder = started.rsplit(": ").next().unwrap().to_owned();
    let row = format!("#sessions tr[data-folder={folder:?}]");
    let cues = b
        .wait_for(
            "the calibration complete in the list",
            Duration::from_secs(90),
            &format!(
                "const r = document.querySelector({row:?}); \
                 return r && r.classList.contains('complete') ? r.children[6].textContent : null;"
            ),
        )
        .await;
    let n = trials_per_class;
    assert_eq!(
        cues,
        format!("imagery {n}, rest {n}"),
        "cues per class in the list"
    );
    folder
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_experimenter_calibrates_trains_accepts_and_drives_from_the_dashboard() {
    // The signal-level participant at ×50: 6 + 6 trials (≈ 2 min of protocol) take ≈ 3 s.
    let rig = Console::start(SPED_UP_SIGNAL).await;
    let b = dashboard(&rig).await;
    b.wait_for(
        "the live stream, no decoder yet",
        WAIT,
        "return document.getElementById('conn').textContent === 'live' && document.getElementById('model').textContent === 'No decoder in use.';",
    )
    .await;

    // Bad input first: nothing ticked, then a calibration with too few trials to train on.
    clicked(
        &b,
        "train",
        "train-msg",
        "tick at least one calibration session",
    )
    .await;
    let short = calibrate(&b, 2, 1).await;
    b.click_css(&format!("input[data-folder={short:?}]")).await;
    let refused = clicked(&b, "train", "train-msg", "422 Invalid: too few trials").await;
    assert!(refused.starts_with("msg error|"), "{refused}");
    assert_eq!(
        b.eval("return [document.getElementById('report').childElementCount, document.getElementById('accept').disabled];")
            .await,
        json!([0, true]),
        "no report, nothing to accept"
    );
    b.click_css(&format!("input[data-folder={short:?}]")).await;

    // Imagery calibration, 6 trials per class.
    let calibration = calibrate(&b, 6, 3).await;

    // Tick it, train, and read the report.
    b.click_css(&format!("input[data-folder={calibration:?}]"))
        .await;
    assert_eq!(
        b.text("train-selection").await,
        format!("imagery: {calibration}")
    );
    b.click("train").await;
    let trained = b
        .wait_for(
            "the training report",
            Duration::from_secs(60),
            "const m = document.getElementById('train-msg'); \
             return m.textContent.startsWith('trained ') && document.querySelector('#report .report') ? m.textContent : (m.className.includes('error') ? 'ERROR ' + m.textContent : null);",
        )
        .await;
    let trained = trained.as_str().unwrap();
    assert!(!trained.starts_with("ERROR"), "{trained}");
    let id = trained
        .strip_prefix("trained ")
        .and_then(|s| s.split(':').next())
        .unwrap()
        .to_owned();
    let (s, result) = rest(rig.addr, "GET", &format!("/api/train/{id}"), None).await;
    assert_eq!(s, 200, "{result}");
    let imagery = &result["report"]["imagery"];
    let (ov, tw) = (
        &imagery["openvibe_cv"],
        &imagery["trialwise_cv"]["trial_metrics"],
    );
    // Both cross-validations, side by side, with the server's figures (0.05 %: rounding).
    let near = |cell: &str, x: &Value| (percent(cell) - f(x)).abs() <= 0.0005 + 1e-9;
    let acc = report_row(&b, "imagery", "accuracy").await;
    assert!(near(&acc[0], &ov["mean_accuracy"]), "{acc:?} vs {ov}");
    assert!(near(&acc[1], &tw["accuracy"]), "{acc:?} vs {tw}");
    let bal = report_row(&b, "imagery", "balanced accuracy").await;
    assert!(near(&bal[1], &tw["balanced_accuracy"]), "{bal:?} vs {tw}");
    let kappa = report_row(&b, "imagery", "Cohen's kappa").await;
    assert!(
        (kappa[1].parse::<f64>().unwrap() - f(&tw["kappa"])).abs() <= 0.0005 + 1e-9,
        "{kappa:?}"
    );
    let heads = b
        .eval(
            "return [...document.querySelectorAll('#report section[data-classifier=imagery] table.metrics th')].map((t) => t.textContent).join('|');",
        )
        .await;
    let heads = heads.as_str().unwrap();
    assert!(
        heads.contains("OpenViBE-compatible (") && heads.contains("trial-wise ("),
        "{heads}"
    );
    // The paper's thresholds on the chart, the imagery one marked, and the verdict.
    let marks = b
        .eval(
            "return [...document.querySelectorAll('#report section[data-classifier=imagery] text.threshold-label')].map((t) => t.textContent + (t.classList.contains('active') ? '*' : ''));",
        )
        .await;
    assert_eq!(marks, json!(["75 %*", "85 %"]), "threshold marks");
    let meets = f(&ov["mean_accuracy"]) >= 0.75;
    assert_eq!(result["meets_paper_thresholds"], meets, "{}", ov);
    let verdict = b.text("report-verdict").await;
    assert_eq!(
        verdict,
        if meets {
            "meets the paper's thresholds"
        } else {
            "does not meet the paper's thresholds"
        }
    );
    // ERD/ERS plots and the ICA components, one row each.
    let counts = b
        .eval(
            "return [document.querySelectorAll('#report .plots svg').length, document.querySelectorAll('#report table.ica tr').length - 1];",
        )
        .await;
    assert!(f(&counts[0]) >= 1.0, "ERD/ERS plots: {counts}");
    let components = result["report"]["ica"]["components"].as_array().unwrap();
    assert_eq!(f(&counts[1]) as usize, components.len(), "{counts}");
    b.eval("document.querySelector('#report section[data-classifier=imagery]').scrollIntoView(); return true;")
        .await;
    b.screenshot("dashboard-training-report").await;

    // Accept: the decoder in use is this training. Twelve trials of the simulated participant
    // can land at or under the 95 % chance bound (a loaded machine, an unlucky fold draw): then
    // the page must hold the accept button back until "accept anyway" is ticked.
    let at_chance = result["report"]["imagery"]["at_chance"]
        .as_bool()
        .expect("the report says whether the classifier is at chance");
    let gate = "return [document.getElementById('accept').disabled, document.getElementById('accept-anyway-label').hidden];";
    if at_chance {
        assert_eq!(
            b.eval(gate).await,
            json!([true, false]),
            "held back at chance"
        );
        b.click("accept-anyway").await;
        assert_eq!(
            b.eval("return document.getElementById('accept').disabled;")
                .await,
            json!(false),
            "ticking accept anyway releases the button"
        );
    } else {
        assert_eq!(b.eval(gate).await, json!([false, true]), "above chance");
    }
    clicked(&b, "accept", "train-msg", &format!("model {id} accepted")).await;
    b.wait_for(
        "the decoder shown",
        WAIT,
        &format!(
            "return document.getElementById('model').textContent.startsWith('Decoder in use: {id} (imagery ');"
        ),
    )
    .await;
    let (_, model) = rest(rig.addr, "GET", "/api/model", None).await;
    assert_eq!(model["source"], id.as_str(), "{model}");

    // Free control toward a goal: the attractor and the robot move.
    b.eval("window.scrollTo(0, 0); return true;").await;
    b.select("session-kind", "free_control").await;
    let started = clicked(&b, "session-start", "session-msg", "started free control: ").await;
    let free = started.rsplit(": ").next().unwrap().to_owned();
    let (a0, ee0) = live(&b).await;
    b.fill("goal-x", "-15").await;
    b.fill("goal-y", "150").await;
    clicked(&b, "goal-set", "goal-msg", "goal set").await;
    // The accepted decoder's labels move the attractor, and the robot follows. (Not "to the
    // goal": a decoder from 6 + 6 trials may be poor, and the verdict above says so.)
    b.wait_for(
        "the attractor 2 mm and the robot 1 mm on",
        Duration::from_secs(30),
        &format!(
            "const f = window.softbciDashboard.last; \
             return f.decoding && f.goal_m && Math.hypot(f.attractor_m[0] - {}, f.attractor_m[1] - {}) > 0.002 \
                 && Math.hypot(f.robot.ee_m[0] - {}, f.robot.ee_m[1] - {}) > 0.001;",
            a0[0], a0[1], ee0[0], ee0[1]
        ),
    )
    .await;
    // The live x plot shows the attractor (its green) and the end effector (white).
    let drawn = b
        .eval(
            "const c = document.getElementById('plot-x'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; \
             let green = 0, white = 0; \
             for (let i = 0; i < d.length; i += 4) { \
               if (Math.abs(d[i] - 46) < 12 && Math.abs(d[i + 1] - 204) < 12 && Math.abs(d[i + 2] - 113) < 12) green++; \
               if (d[i] > 240 && d[i + 1] > 240 && d[i + 2] > 240) white++; } \
             return [green, white];",
        )
        .await;
    assert!(
        f(&drawn[0]) > 20.0 && f(&drawn[1]) > 20.0,
        "plot pixels: {drawn}"
    );
    b.eval("document.getElementById('live-panel').scrollIntoView(); return true;")
        .await;
    b.screenshot("dashboard-free-control").await;

    // Stop: both recordings listed, complete, nothing overwritten.
    clicked(
        &b,
        "session-stop",
        "session-msg",
        &format!("stopped {free} (complete)"),
    )
    .await;
    let rows = b
        .wait_for(
            "all sessions complete in the list",
            WAIT,
            "const rows = [...document.querySelectorAll('#sessions tr[data-folder]')]; \
             return rows.length === 3 && rows.every((r) => r.classList.contains('complete')) \
               ? rows.map((r) => [r.dataset.folder, r.children[2].textContent]) : null;",
        )
        .await;
    assert_eq!(
        rows,
        json!([
            [free, "free control"],
            [calibration, "imagery calibration"],
            [short, "imagery calibration"]
        ]),
        "newest first"
    );
    for folder in [&free, &calibration, &short] {
        assert!(rig.recordings.join(folder).join("manifest.json").is_file());
    }
    b.eval("window.scrollTo(0, 0); return true;").await;
    b.screenshot("dashboard-sessions").await;
    b.assert_no_js_errors("/dashboard").await;
    b.close().await;
    rig.stop().await;
}
