//! The dashboard shows the server's refusals next to the control that caused them.

use std::time::Duration;

use fantoccini::key::Key;
use serde_json::{Value, json};
use softbci_e2e::Console;
use softbci_e2e::browser::{Browser, rest};

use super::{WAIT, clicked, mode_becomes};

/// The console's stiffness matrix is `expected`.
async fn assert_kp(rig: &Console, expected: Value) {
    let (_, imp) = rest(rig.addr, "GET", "/api/impedance", None).await;
    assert_eq!(imp["kp_n_per_m"], expected, "{imp}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_shows_refusals_next_to_the_control_that_caused_them() {
    let rig =
        Console::start("[sources]\nparticipant = \"label\"\n[session]\nautostart = \"none\"\n")
            .await;
    let b = Browser::start(1400, 1000).await;
    b.goto(&format!("http://{}/dashboard", rig.addr)).await;

    // A wrong token is refused at login.
    b.fill("token", "not-the-operator-token").await;
    clicked(&b, "login-btn", "login-msg", "wrong token").await;
    b.dashboard_login().await;
    b.wait_for(
        "the live stream and the forms filled",
        WAIT,
        "return document.getElementById('conn').textContent === 'live' && document.getElementById('imp-kp').value === '300';",
    )
    .await;

    // 422: a negative stiffness; nothing changes.
    b.fill("imp-kp", "-5").await;
    let m = clicked(&b, "impedance-apply", "impedance-msg", "422 Invalid: ").await;
    assert!(m.starts_with("msg error|"), "{m}");
    assert_kp(&rig, json!([[300.0, 0.0], [0.0, 300.0]])).await;
    // 422: a stiffness matrix that is not positive definite (eigenvalues −100 and 700).
    b.eval("document.querySelector('input[name=imp-mode][value=matrix]').click(); return true;")
        .await;
    b.fill("imp-kp01", "400").await;
    b.fill("imp-kp10", "400").await;
    clicked(&b, "impedance-apply", "impedance-msg", "422 Invalid: ").await;
    assert_kp(&rig, json!([[300.0, 0.0], [0.0, 300.0]])).await;
    // A valid one is applied and said so.
    b.fill("imp-kp01", "20").await;
    b.fill("imp-kp10", "20").await;
    clicked(&b, "impedance-apply", "impedance-msg", "impedance applied").await;
    assert_kp(&rig, json!([[300.0, 20.0], [20.0, 300.0]])).await;

    // 422 from the planner: a 50 mm step is out of range.
    b.fill("pl-step", "50").await;
    clicked(&b, "planner-apply", "planner-msg", "422 Invalid: ").await;

    // 409: nothing to resume from.
    clicked(&b, "resume", "safety-msg", "409 Conflict: ").await;

    // 409: a second session while one runs, naming the running one.
    b.select("session-kind", "free_control").await;
    let started = clicked(&b, "session-start", "session-msg", "started free control: ").await;
    let folder = started.rsplit(": ").next().unwrap().to_owned();
    b.wait_for(
        "the session in the list",
        WAIT,
        &format!("return Boolean(document.querySelector('#sessions tr[data-folder={folder:?}]'));"),
    )
    .await;
    let refused = clicked(&b, "session-start", "session-msg", "409 Conflict: ").await;
    assert!(refused.contains(&folder), "{refused}");
    b.screenshot("dashboard-refusals").await;

    // Esc e-stops from anywhere; the banner says so; resume brings it back.
    b.press(Key::Escape, Duration::ZERO).await;
    b.wait_for(
        "the e-stop banner",
        WAIT,
        "return document.getElementById('mode').textContent === 'E-STOPPED';",
    )
    .await;
    let (_, st) = rest(rig.addr, "GET", "/api/state", None).await;
    assert_eq!(st["mode"]["kind"], "e_stopped", "{}", st["mode"]);
    b.screenshot("dashboard-estopped").await;
    b.click("resume").await;
    b.wait_for(
        "running again",
        WAIT,
        "return document.getElementById('mode').textContent === 'running';",
    )
    .await;

    clicked(
        &b,
        "session-stop",
        "session-msg",
        &format!("stopped {folder}"),
    )
    .await;
    // The row's report link opens the session's report page (fetched here from the page, as
    // the new tab would): the HTML with its figures inline.
    let href = b
        .wait_for(
            "the report link of the stopped session",
            WAIT,
            &format!(
                "const a = document.querySelector('#sessions tr[data-folder={folder:?}].complete a.report-link'); \
                 return a && a.target === '_blank' ? a.href : null;"
            ),
        )
        .await;
    let page = b
        .eval_async(&format!(
            "const done = arguments[arguments.length - 1]; \
             fetch({href}).then(async (r) => {{ \
               const doc = new DOMParser().parseFromString(await r.text(), 'text/html'); \
               done([r.status, r.headers.get('content-type'), \
                 doc.querySelector('[data-status]')?.dataset.status, \
                 doc.querySelectorAll('figure > svg').length, doc.querySelector('h1')?.textContent]); \
             }}, (e) => done(String(e)));"
        ))
        .await;
    assert_eq!(page[0], 200, "{page}");
    assert!(page[1].as_str().unwrap().starts_with("text/html"), "{page}");
    assert_eq!(page[2], "complete", "{page}");
    assert!(page[3].as_u64().unwrap() >= 3, "{page}");
    assert!(page[4].as_str().unwrap().contains(&folder), "{page}");
    // Logged out, the e-stop still stops (it needs no token); resuming needs the token.
    b.click("logout-btn").await;
    clicked(&b, "estop", "safety-msg", "E-stopped").await;
    mode_becomes(&rig, "e_stopped").await;
    clicked(&b, "resume", "safety-msg", "401 Not authorised: ").await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    mode_becomes(&rig, "e_stopped").await;
    b.assert_no_js_errors("/dashboard").await;

    b.close().await;
    rig.stop().await;
}
