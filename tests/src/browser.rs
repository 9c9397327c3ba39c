//! A real headless chromium driven over WebDriver: [`Browser::start`] launches Debian's
//! `chromedriver` on a free loopback port as a child process and opens a fantoccini session
//! with a fresh profile. Dropping the [`Browser`] ends the session, kills the driver and removes
//! the profile, on every exit path (a failing assertion included).
//!
//! Chromium and chromedriver are required: when either is missing the test FAILS with a message
//! saying how to install them (a browser test that skips would count as passing).
//!
//! Paths: `SOFTBCI_CHROMIUM` (default `/usr/bin/chromium`), `SOFTBCI_CHROMEDRIVER` (default
//! `/usr/bin/chromedriver`). Screenshots go to [`artifacts_dir`].

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{Value, json};

pub use crate::http::rest;

/// The chromium flags every session uses (headless, no background traffic, no first-run UI).
pub const CHROMIUM_FLAGS: [&str; 8] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
];

static NEXT_PROFILE: AtomicUsize = AtomicUsize::new(0);

/// Where screenshots are kept: `SOFTBCI_ARTIFACTS`, else `$CARGO_TARGET_DIR/artifacts`, else the
/// workspace's `target/artifacts` (created on first use; never committed).
pub fn artifacts_dir() -> PathBuf {
    let dir = std::env::var_os("SOFTBCI_ARTIFACTS")
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("CARGO_TARGET_DIR").map(|t| PathBuf::from(t).join("artifacts"))
        })
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/artifacts"));
    std::fs::create_dir_all(&dir).expect("create the artifacts folder");
    dir
}

fn tool(var: &str, default: &str, what: &str) -> PathBuf {
    let path = std::env::var_os(var).map_or_else(|| PathBuf::from(default), PathBuf::from);
    assert!(
        path.is_file(),
        "{what} not found at {} (set {var} to override). The browser tests need Debian's \
         chromium and chromedriver: `apt-get install chromium chromium-driver`.",
        path.display()
    );
    path
}

/// A headless chromium session (see the module docs).
pub struct Browser {
    /// The WebDriver client.
    pub client: Client,
    driver: Child,
    driver_addr: SocketAddr,
    session: Option<String>,
    profile: PathBuf,
}

impl Browser {
    /// Starts chromedriver and a chromium session with a `width`×`height` window.
    ///
    /// # Panics
    /// If chromium or chromedriver is missing, or the driver does not come up within 20 s.
    pub async fn start(width: u32, height: u32) -> Self {
        let chromium = tool("SOFTBCI_CHROMIUM", "/usr/bin/chromium", "chromium");
        let chromedriver = tool(
            "SOFTBCI_CHROMEDRIVER",
            "/usr/bin/chromedriver",
            "chromedriver",
        );
        let profile = std::env::temp_dir().join(format!(
            "softbci-chromium-{}-{}",
            std::process::id(),
            NEXT_PROFILE.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&profile);
        std::fs::create_dir_all(&profile).expect("create the chromium profile folder");
        // The port comes from below the ephemeral range (a port taken with a bind to 0 and
        // released can be handed to another socket before chromedriver binds it — a fresh run
        // saw the session refused on such a port). What listens must be our chromedriver: if it
        // exited (its port was taken after all), another port is tried.
        let mut guard = None;
        for _attempt in 0..3 {
            // A failed attempt's guard removed the profile folder.
            std::fs::create_dir_all(&profile).expect("create the chromium profile folder");
            let port = crate::reliability::free_tcp_port();
            let driver = Command::new(&chromedriver)
                .arg(format!("--port={port}"))
                .arg("--allowed-ips=127.0.0.1")
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap_or_else(|e| panic!("cannot run {}: {e}", chromedriver.display()));
            let driver_addr = SocketAddr::from(([127, 0, 0, 1], port));
            // Owned by a guard until the session exists, so a failure while connecting still
            // kills the driver instead of leaking a chromedriver process.
            let mut g = PartialBrowser {
                driver: Some(driver),
                driver_addr,
                session: None,
                profile: profile.clone(),
            };
            let deadline = Instant::now() + Duration::from_secs(20);
            while TcpStream::connect_timeout(&driver_addr, Duration::from_millis(200)).is_err() {
                assert!(
                    Instant::now() < deadline,
                    "chromedriver did not listen on {driver_addr} within 20 s"
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
            let alive = g
                .driver
                .as_mut()
                .is_some_and(|d| matches!(d.try_wait(), Ok(None)));
            if alive {
                guard = Some(g);
                break;
            }
        }
        let mut guard = guard.expect("chromedriver stays up on one of three ports");
        let driver_addr = guard.driver_addr;
        let mut args: Vec<String> = CHROMIUM_FLAGS.iter().map(|s| (*s).to_owned()).collect();
        args.push(format!("--user-data-dir={}", profile.display()));
        args.push(format!("--window-size={width},{height}"));
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".into(),
            json!({ "binary": chromium, "args": args }),
        );
        // Keeps the page's console and uncaught errors for [`Browser::js_errors`].
        caps.insert("goog:loggingPrefs".into(), json!({ "browser": "ALL" }));
        let client = tokio::time::timeout(
            Duration::from_secs(30),
            ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
                .capabilities(caps)
                .connect(&format!("http://{driver_addr}")),
        )
        .await
        .expect("chromium session within 30 s")
        .expect("chromium session starts");
        guard.session = client.session_id().await.ok().flatten();
        guard.into_browser(client)
    }

    /// Opens `url` and waits for the load event.
    ///
    /// # Panics
    /// If navigation fails.
    pub async fn goto(&self, url: &str) {
        self.client
            .goto(url)
            .await
            .unwrap_or_else(|e| panic!("open {url}: {e}"));
    }

    /// Runs `script` (a function body; `return` a JSON-able value) in the page.
    ///
    /// # Panics
    /// If the script throws.
    pub async fn eval(&self, script: &str) -> Value {
        self.client
            .execute(script, vec![])
            .await
            .unwrap_or_else(|e| panic!("script failed: {e}\n{script}"))
    }

    /// Runs an asynchronous `script`: it gets a callback as its last argument and passes the
    /// result to it.
    ///
    /// # Panics
    /// If the script throws or does not call back within the session's script timeout.
    pub async fn eval_async(&self, script: &str) -> Value {
        self.client
            .execute_async(script, vec![])
            .await
            .unwrap_or_else(|e| panic!("async script failed: {e}\n{script}"))
    }

    /// Polls `script` every 50 ms until it returns something truthy (not null/false/0/""), and
    /// returns that value. A poll that hits the driver's script timeout counts as falsy.
    ///
    /// # Panics
    /// After `timeout`, naming `what` and the last value.
    pub async fn wait_for(&self, what: &str, timeout: Duration, script: &str) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            // A page starved of CPU (a loaded machine) can miss the driver's script timeout on
            // a one-line poll: that is "not yet", like a falsy value; any other error is real.
            let v = match self.client.execute(script, vec![]).await {
                Ok(v) => v,
                Err(e) if e.to_string().contains("script timeout") => Value::Null,
                Err(e) => panic!("script failed: {e}\n{script}"),
            };
            let truthy = match &v {
                Value::Null => false,
                Value::Bool(b) => *b,
                Value::Number(n) => n.as_f64().is_some_and(|x| x != 0.0),
                Value::String(s) => !s.is_empty(),
                _ => true,
            };
            if truthy {
                return v;
            }
            if Instant::now() >= deadline {
                // What the page looked like is the first thing one wants to know.
                let name: String = what
                    .chars()
                    .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
                    .collect();
                let shot = self.screenshot(&format!("timeout-{name}")).await;
                panic!(
                    "timed out after {timeout:?} waiting for {what} (last value: {v}); \
                     screenshot {}",
                    shot.display()
                );
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Clicks the element with id `id`.
    ///
    /// # Panics
    /// If there is no such element or it cannot be clicked.
    pub async fn click(&self, id: &str) {
        // In the middle of the viewport, as a user scrolls to it: at the top edge the
        // dashboard's fixed e-stop button would take the click.
        let _ = self
            .client
            .execute(
                "const e = document.getElementById(arguments[0]); if (e) e.scrollIntoView({block: 'center'});",
                vec![serde_json::Value::from(id)],
            )
            .await;
        self.client
            .find(Locator::Id(id))
            .await
            .unwrap_or_else(|e| panic!("no #{id}: {e}"))
            .click()
            .await
            .unwrap_or_else(|e| panic!("click #{id}: {e}"));
    }

    /// Clicks the first element matching the CSS `selector`, as a user would.
    ///
    /// # Panics
    /// If there is no such element or it cannot be clicked.
    pub async fn click_css(&self, selector: &str) {
        // A live list (the sessions) may be redrawn between finding and clicking: a user
        // would click the redrawn element, so find it again (a few times at most).
        for attempt in 0.. {
            let el = self
                .client
                .find(Locator::Css(selector))
                .await
                .unwrap_or_else(|e| panic!("no {selector}: {e}"));
            match el.click().await {
                Ok(()) => return,
                Err(e) if attempt < 5 && e.to_string().contains("stale element") => {
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                }
                Err(e) => panic!("click {selector}: {e}"),
            }
        }
    }

    /// The page's JavaScript errors since the last call: uncaught exceptions and
    /// `console.error` (failed requests the page handles, e.g. a 409, are not errors).
    ///
    /// # Panics
    /// If chromedriver does not hand out the browser log.
    pub async fn js_errors(&self) -> Vec<String> {
        let id = self.session.clone().expect("a live session");
        let (status, body) = driver_call(
            self.driver_addr,
            "POST",
            &format!("/session/{id}/se/log"),
            &json!({ "type": "browser" }),
        )
        .await;
        assert_eq!(status, 200, "chromedriver's browser log: {body}");
        body["value"]
            .as_array()
            .expect("log entries")
            .iter()
            .filter(|e| e["level"] == "SEVERE" && e["source"] != "network")
            .map(|e| e["message"].as_str().unwrap_or_default().to_owned())
            .collect()
    }

    /// Asserts that the page logged no JavaScript error since the last check.
    ///
    /// # Panics
    /// If it did, listing them.
    pub async fn assert_no_js_errors(&self, page: &str) {
        let errors = self.js_errors().await;
        assert!(
            errors.is_empty(),
            "JavaScript errors on {page}: {errors:#?}"
        );
    }

    /// Replaces the value of the input with id `id` by typing `text`.
    ///
    /// # Panics
    /// If there is no such element.
    pub async fn fill(&self, id: &str, text: &str) {
        let e = self
            .client
            .find(Locator::Id(id))
            .await
            .unwrap_or_else(|e| panic!("no #{id}: {e}"));
        e.clear()
            .await
            .unwrap_or_else(|e| panic!("clear #{id}: {e}"));
        e.send_keys(text)
            .await
            .unwrap_or_else(|e| panic!("type into #{id}: {e}"));
    }

    /// The text content of the element with id `id`.
    pub async fn text(&self, id: &str) -> String {
        let script = format!("return document.getElementById({id:?})?.textContent ?? null;");
        self.eval(&script)
            .await
            .as_str()
            .unwrap_or_default()
            .to_owned()
    }

    /// Sets the `<select>` with id `id` to `value` and fires `change`, as a user's choice would.
    ///
    /// # Panics
    /// If there is no such select or no such option.
    pub async fn select(&self, id: &str, value: &str) {
        let script = format!(
            "const s = document.getElementById({id:?}); \
             if (!s || ![...s.options].some((o) => o.value === {value:?})) return false; \
             s.value = {value:?}; s.dispatchEvent(new Event('change', {{ bubbles: true }})); return true;"
        );
        assert_eq!(
            self.eval(&script).await,
            Value::Bool(true),
            "select #{id} = {value}"
        );
    }

    /// Presses and releases `key` (a [`fantoccini::key::Key`] or a character), after holding it
    /// for `hold`.
    ///
    /// # Panics
    /// If the driver refuses the actions.
    pub async fn press(&self, key: impl Into<char>, hold: Duration) {
        use fantoccini::actions::{InputSource, KeyAction, KeyActions};
        let value = key.into();
        let keys = KeyActions::new("keyboard".into())
            .then(KeyAction::Down { value })
            .pause(hold)
            .then(KeyAction::Up { value });
        self.client
            .perform_actions(keys)
            .await
            .expect("key actions");
    }

    /// Logs in on the dashboard page (open) with [`crate::TOKEN`], as an operator would.
    ///
    /// # Panics
    /// If the page does not confirm the login within 15 s.
    pub async fn dashboard_login(&self) {
        self.fill("token", crate::TOKEN).await;
        self.click("login-btn").await;
        self.wait_for(
            "the dashboard login",
            Duration::from_secs(15),
            "return document.getElementById('login-state').textContent === 'operator logged in';",
        )
        .await;
    }

    /// Saves a PNG screenshot as `<artifacts>/<name>.png` and returns its path.
    ///
    /// # Panics
    /// If the screenshot cannot be taken or written.
    pub async fn screenshot(&self, name: &str) -> PathBuf {
        let png = self.client.screenshot().await.expect("screenshot");
        let path = artifacts_dir().join(format!("{name}.png"));
        std::fs::write(&path, png).expect("write the screenshot");
        path
    }

    /// Ends the session cleanly (Drop does the same, best effort).
    pub async fn close(mut self) {
        let client = self.client.clone();
        if client.close().await.is_ok() {
            self.session = None;
        }
    }
}

/// A driver without a session yet (see [`Browser::start`]).
struct PartialBrowser {
    driver: Option<Child>,
    driver_addr: SocketAddr,
    session: Option<String>,
    profile: PathBuf,
}

impl PartialBrowser {
    fn into_browser(mut self, client: Client) -> Browser {
        Browser {
            client,
            driver: self.driver.take().expect("driver present"),
            driver_addr: self.driver_addr,
            session: self.session.take(),
            profile: std::mem::take(&mut self.profile),
        }
    }
}

impl Drop for PartialBrowser {
    fn drop(&mut self) {
        if let Some(mut d) = self.driver.take() {
            let _ = d.kill();
            let _ = d.wait();
        }
        remove_profile(&self.profile);
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // Ask chromedriver to quit chromium first (killing the driver alone can orphan it).
        if let Some(id) = self.session.take() {
            delete_session(self.driver_addr, &id);
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
        remove_profile(&self.profile);
    }
}

fn remove_profile(profile: &Path) {
    if !profile.as_os_str().is_empty() {
        let _ = std::fs::remove_dir_all(profile);
    }
}

/// `DELETE /session/{id}` over a plain blocking socket (Drop cannot await).
fn delete_session(addr: SocketAddr, id: &str) {
    let Ok(mut s) = TcpStream::connect_timeout(&addr, Duration::from_secs(1)) else {
        return;
    };
    let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
    let req = format!(
        "DELETE /session/{id} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: 0\r\n\r\n"
    );
    if s.write_all(req.as_bytes()).is_ok() {
        let mut sink = Vec::new();
        let _ = s.read_to_end(&mut sink);
    }
}

/// One JSON call to chromedriver (commands fantoccini does not wrap).
async fn driver_call(addr: SocketAddr, method: &str, path: &str, body: &Value) -> (u16, Value) {
    crate::http::http_json(addr, method, path, &[], Some(body.clone())).await
}
