//! The paper's seven-step study run from the dashboard's study panel.

use std::time::Duration;

use serde_json::{Value, json};
use softbci_e2e::Console;
use softbci_e2e::browser::{Browser, rest};

use super::{SPED_UP_SIGNAL, WAIT, clicked, dashboard};

/// `POST /api/study/next` asking for the accept step.
async fn ask_for_accept(rig: &Console) -> (u16, Value) {
    rest(
        rig.addr,
        "POST",
        "/api/study/next",
        Some(json!({ "step": "accept" })),
    )
    .await
}

/// The paper's seven steps, short: 6 trials per class, 2 s setpoints, a 10 s ADL task.
const SHORT_PAPER_STUDY: &str = "[study]\nname = \"paper-short\"\n\
    [[study.steps]]\nid = \"calibrate_imagery\"\nkind = \"imagery_calibration\"\ntrials_per_class = 6\nseed = 3\n\
    [[study.steps]]\nid = \"calibrate_jaw\"\nkind = \"jaw_calibration\"\ntrials_per_class = 6\nseed = 4\n\
    [[study.steps]]\nid = \"train\"\nkind = \"train\"\n\
    [[study.steps]]\nid = \"accept\"\nkind = \"accept\"\n\
    [[study.steps]]\nid = \"setpoint_regulation\"\nkind = \"setpoint_regulation\"\nstep_secs = 2.0\n\
    [[study.steps]]\nid = \"privileged_baseline\"\nkind = \"privileged_baseline\"\nstep_secs = 2.0\n\
    [[study.steps]]\nid = \"adl\"\nkind = \"adl_task\"\nduration_secs = 10.0\n";

/// The status the study panel shows for step `id`.
async fn step_status(b: &Browser, id: &str) -> Value {
    b.eval(&format!(
        "const li = document.querySelector('#study-steps li[data-step={id:?}]'); return li ? li.dataset.status : null;"
    ))
    .await
}

/// Waits until the study panel shows step `id` as `status`.
async fn step_becomes(b: &Browser, id: &str, status: &str, limit: Duration) {
    b.wait_for(
        &format!("step {id} {status}"),
        limit,
        &format!(
            "const li = document.querySelector('#study-steps li[data-step={id:?}]'); \
             return li && li.dataset.status === {status:?} ? true : null;"
        ),
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_experimenter_runs_the_papers_seven_step_study_from_the_dashboard() {
    let started = std::time::Instant::now();
    let rig = Console::start(&format!("{SPED_UP_SIGNAL}{SHORT_PAPER_STUDY}")).await;
    let b = dashboard(&rig).await;
    b.wait_for(
        "the live stream and the empty study panel",
        WAIT,
        "return document.getElementById('conn').textContent === 'live' \
           && document.getElementById('study-current').textContent.startsWith('No study yet') ? true : null;",
    )
    .await;

    // Not a plain code: the server's refusal, next to the form; no study.
    b.fill("study-participant", "P-01").await;
    let refused = clicked(
        &b,
        "study-start",
        "study-msg",
        "422 Invalid: participant \"P-01\"",
    )
    .await;
    assert!(refused.starts_with("msg error|"), "{refused}");
    let (_, none) = rest(rig.addr, "GET", "/api/study", None).await;
    assert_eq!(none, Value::Null);

    // The configured protocol is shown, editable; an edited protocol out of order is refused
    // with the server's reason, and "Configured protocol" puts the configured one back.
    let ids = "return JSON.parse(document.getElementById('study-protocol').value || '[]').map((s) => s.id).join(',') || null;";
    let listed = b.wait_for("the configured protocol", WAIT, ids).await;
    let seven =
        "calibrate_imagery,calibrate_jaw,train,accept,setpoint_regulation,privileged_baseline,adl";
    assert_eq!(listed, seven);
    b.eval("document.getElementById('study-protocol-box').open = true; return true;")
        .await;
    b.fill("study-participant", "P01").await;
    b.fill("study-protocol", r#"[{"id": "accept", "kind": "accept"}]"#)
        .await;
    let refused = clicked(&b, "study-start", "study-msg", "422 Invalid: step 1").await;
    assert!(
        refused.contains("an accept step needs a train step before it"),
        "{refused}"
    );
    let (_, none) = rest(rig.addr, "GET", "/api/study", None).await;
    assert_eq!(none, Value::Null);
    b.click("study-protocol-reset").await;
    assert_eq!(b.eval(ids).await, seven);
    let ok = clicked(&b, "study-start", "study-msg", "study ").await;
    assert!(ok.ends_with("started for P01"), "{ok}");
    let (_, st) = rest(rig.addr, "GET", "/api/study", None).await;
    assert_eq!(
        st["protocol"], "paper-short",
        "the configured protocol: {st}"
    );
    let steps = [
        ("calibrate_imagery", "imagery_calibration"),
        ("calibrate_jaw", "jaw_calibration"),
        ("train", "train"),
        ("accept", "accept"),
        ("setpoint_regulation", "setpoint_regulation"),
        ("privileged_baseline", "privileged_baseline"),
        ("adl", "adl_task"),
    ];
    let shown = b
        .eval("return [...document.querySelectorAll('#study-steps li')].map((li) => li.dataset.step + ':' + li.dataset.status);")
        .await;
    let mut want: Vec<String> = steps
        .iter()
        .map(|(id, _)| format!("{id}:pending"))
        .collect();
    want[0] = "calibrate_imagery:next".into();
    assert_eq!(shown, json!(want), "seven steps, the first next");

    // A step out of order (another client, or a stale page): 409 with the reason, nothing runs.
    let (s, e) = ask_for_accept(&rig).await;
    assert_eq!(s, 409, "{e}");
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("the next step is \"calibrate_imagery\""),
        "{e}"
    );
    let (_, state) = rest(rig.addr, "GET", "/api/state", None).await;
    assert!(state["session"].is_null(), "{state}");

    let mut training_id = String::new();
    for (id, kind) in steps {
        assert_eq!(
            b.text("study-next").await,
            format!("Run next step: {id}"),
            "the panel names the next step"
        );
        if kind == "accept" {
            // The training's go/no-go before accept, from its report (shown in the training
            // panel). Six trials per class of the simulated participant can land at chance:
            // then the step is held back until "accept anyway" is ticked.
            let gate = b.text("study-gate").await;
            let (_, t) = rest(rig.addr, "GET", &format!("/api/train/{training_id}"), None).await;
            let at_chance = ["imagery", "jaw"]
                .iter()
                .any(|c| t["report"][c]["at_chance"] == true);
            let held = b
                .eval("return [document.getElementById('study-next').disabled, document.getElementById('study-anyway-label').hidden];")
                .await;
            if at_chance {
                assert!(gate.starts_with("no-go: "), "{gate}");
                assert_eq!(held, json!([true, false]), "held back at chance");
                let (s, e) = ask_for_accept(&rig).await;
                assert_eq!(s, 409, "the server holds it back too: {e}");
                b.click("study-anyway").await;
            } else {
                assert!(gate.starts_with("go: "), "{gate}");
                assert_eq!(held, json!([false, true]), "above chance");
            }
            b.wait_for(
                "the training report in the training panel",
                WAIT,
                &format!(
                    "return window.softbciDashboard.training?.training_id === {training_id:?} \
                       && document.querySelector('#report .report') ? true : null;"
                ),
            )
            .await;
        }
        b.click("study-next").await;
        let limit = if kind.ends_with("_calibration") || kind == "train" {
            Duration::from_secs(120)
        } else {
            Duration::from_secs(60)
        };
        step_becomes(&b, id, "done", limit).await;
        let (_, st) = rest(rig.addr, "GET", "/api/study", None).await;
        let step = st["steps"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["spec"]["id"] == id)
            .unwrap()
            .clone();
        assert_eq!(step["status"], "done", "{st}");
        match kind {
            "train" => {
                training_id = step["training_id"].as_str().unwrap().to_owned();
                assert!(
                    matches!(step["go"].as_str(), Some("go" | "no-go")),
                    "{step}"
                );
            }
            "accept" => {
                assert_eq!(step["training_id"], training_id.as_str());
                b.wait_for(
                    "the accepted decoder shown",
                    WAIT,
                    &format!(
                        "return document.getElementById('model').textContent.startsWith('Decoder in use: {training_id} (') ? true : null;"
                    ),
                )
                .await;
            }
            _ => {
                let folder = step["sessions"][0].as_str().unwrap();
                let m =
                    softbci_server::record::Manifest::read(&rig.recordings.join(folder)).unwrap();
                assert_eq!(
                    (m.kind.to_string().as_str(), m.status),
                    (kind, softbci_server::record::SessionStatus::Complete)
                );
                assert_eq!(m.participant.as_deref(), Some("P01"));
                assert_eq!(m.study.map(|s| s.step).as_deref(), Some(id));
            }
        }
        // Done steps stay done.
        assert_eq!(step_status(&b, id).await, "done");
    }
    b.wait_for(
        "the study complete",
        WAIT,
        "return document.getElementById('study-current').textContent.endsWith('complete') \
           && document.getElementById('study-next').disabled ? true : null;",
    )
    .await;
    let (_, list) = rest(rig.addr, "GET", "/api/sessions", None).await;
    let mut recorded: Vec<(String, String)> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            assert_eq!(s["participant"], "P01", "{s}");
            (
                s["study_step"].as_str().unwrap().to_owned(),
                s["status"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    recorded.sort();
    assert_eq!(
        recorded,
        [
            "adl",
            "calibrate_imagery",
            "calibrate_jaw",
            "privileged_baseline",
            "setpoint_regulation"
        ]
        .map(|s| (s.to_owned(), "complete".to_owned())),
        "five sessions, one per session step"
    );
    b.eval("document.getElementById('study-panel').scrollIntoView(); return true;")
        .await;
    b.screenshot("dashboard-study").await;
    b.assert_no_js_errors("/dashboard").await;
    b.close().await;
    rig.stop().await;
    eprintln!(
        "seven-step study in the browser: {:.1} s wall time",
        started.elapsed().as_secs_f64()
    );
}
