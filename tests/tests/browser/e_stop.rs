//! Every page's e-stop works without the operator token.

use std::time::Duration;

use fantoccini::key::Key;
use softbci_e2e::Console;
use softbci_e2e::browser::{Browser, rest};

use super::{WAIT, mode_becomes};

/// Every page carries an e-stop that works without the operator token (the projection and the
/// cue page are open on the participant's screens, the start page anywhere): a click stops the
/// robot, Esc too, and the page says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_page_has_an_e_stop_that_works_without_the_token() {
    let rig = Console::start("[sources]\nparticipant = \"none\"\n").await;
    let base = format!("http://{}", rig.addr);
    let b = Browser::start(900, 700).await;
    b.goto(&format!("{base}/")).await;
    // No token in this browser: the pages are as a logged-out operator or the participant has them.
    b.eval("localStorage.clear(); return true;").await;
    for (page, by_key) in [
        ("/projection", false),
        ("/cue", false),
        ("/", false),
        ("/projection", true),
    ] {
        mode_becomes(&rig, "running").await;
        b.goto(&format!("{base}{page}")).await;
        b.wait_for(
            "the e-stop button",
            WAIT,
            "return Boolean(document.getElementById('page-estop'));",
        )
        .await;
        if by_key {
            b.press(Key::Escape, Duration::ZERO).await;
        } else {
            b.click("page-estop").await;
        }
        b.wait_for(
            "the page says it stopped",
            WAIT,
            "return document.getElementById('page-estop-msg').textContent.startsWith('E-stopped');",
        )
        .await;
        mode_becomes(&rig, "e_stopped").await;
        b.assert_no_js_errors(page).await;
        let (s, r) = rest(rig.addr, "POST", "/api/resume", None).await;
        assert_eq!(s, 200, "{r}");
    }
    b.close().await;
    rig.stop().await;
}
