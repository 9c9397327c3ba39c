//! Running the real `softbci` binary as a child process: start it on 127.0.0.1 port 0, learn
//! its address from what it prints, talk plain HTTP/1.1 to it, capture everything it prints.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The operator token the tests pass through `SOFTBCI_TOKEN`.
pub const TOKEN: &str = "process-test-token-5f1c9a7e3b";

/// The Python the tests run (`SOFTBCI_PYTHON`, default `python3`).
pub fn python() -> String {
    std::env::var("SOFTBCI_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// A fresh empty folder under the system temp folder.
pub fn temp_dir(name: &str) -> PathBuf {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "softbci-proc-{name}-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A running `softbci serve` (or another subcommand, see [`spawn_command`]).
pub struct Server {
    pub child: Child,
    /// Where `softbci serve` listens.
    pub addr: SocketAddr,
    /// Every line printed on stdout and stderr so far, in arrival order per stream.
    pub output: Arc<Mutex<Vec<String>>>,
    readers: Vec<std::thread::JoinHandle<()>>,
}

fn capture(
    stream: impl Read + Send + 'static,
    output: Arc<Mutex<Vec<String>>>,
) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("child-output".into())
        .spawn(move || {
            for line in BufReader::new(stream).lines() {
                let Ok(line) = line else { break };
                output.lock().unwrap().push(line);
            }
        })
        .unwrap()
}

/// How to start the binary.
pub struct Launch<'a> {
    pub args: Vec<String>,
    pub env: Vec<(&'a str, String)>,
    /// Remove these variables from the child's environment.
    pub env_remove: Vec<&'a str>,
}

impl Default for Launch<'_> {
    fn default() -> Self {
        Self {
            args: Vec::new(),
            env: vec![("SOFTBCI_TOKEN", TOKEN.to_owned())],
            env_remove: vec!["RUST_LOG"],
        }
    }
}

/// Starts `softbci serve` and waits (up to `timeout`) until it prints its address.
pub fn spawn(launch: Launch<'_>, timeout: Duration) -> Server {
    let (mut server, mut addr) = spawn_command("serve", launch, timeout, |lines| {
        lines.iter().find_map(|l| {
            l.strip_prefix("softbci console:  http://")
                .and_then(|rest| rest.trim_end_matches('/').parse::<SocketAddr>().ok())
        })
    });
    if addr.ip().is_unspecified() {
        addr.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
    }
    server.addr = addr;
    server
}

/// Starts `softbci <subcommand>` and waits (up to `timeout`) until `ready` finds what it
/// needs in the lines printed so far (stdout and stderr); `addr` is left unspecified.
pub fn spawn_command<T>(
    subcommand: &str,
    launch: Launch<'_>,
    timeout: Duration,
    ready: impl Fn(&[String]) -> Option<T>,
) -> (Server, T) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_softbci"));
    cmd.arg(subcommand)
        .args(&launch.args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for k in &launch.env_remove {
        cmd.env_remove(k);
    }
    for (k, v) in &launch.env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().expect("spawn softbci");
    let output = Arc::new(Mutex::new(Vec::new()));
    let readers = vec![
        capture(child.stdout.take().unwrap(), output.clone()),
        capture(child.stderr.take().unwrap(), output.clone()),
    ];
    let deadline = Instant::now() + timeout;
    loop {
        let found = ready(&output.lock().unwrap());
        if let Some(found) = found {
            let server = Server {
                child,
                addr: SocketAddr::from(([0, 0, 0, 0], 0)),
                output,
                readers,
            };
            return (server, found);
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!(
                "softbci {subcommand} exited ({status}) before it was ready:\n{}",
                output.lock().unwrap().join("\n")
            );
        }
        assert!(
            Instant::now() < deadline,
            "softbci {subcommand} was not ready within {timeout:?}:\n{}",
            output.lock().unwrap().join("\n")
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl Server {
    /// `kill -9`.
    pub fn kill9(&mut self) {
        self.child.kill().expect("SIGKILL");
        self.child.wait().expect("reap");
    }

    /// SIGTERM (graceful stop) and wait for exit; returns whether it exited successfully.
    pub fn terminate(&mut self, timeout: Duration) -> bool {
        let pid = self.child.id().to_string();
        let ok = Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        assert!(ok, "kill -TERM {pid}");
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status.success();
            }
            if Instant::now() > deadline {
                self.kill9();
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Everything printed, after the child has exited (joins the reader threads).
    pub fn all_output(mut self) -> Vec<String> {
        for r in self.readers.drain(..) {
            let _ = r.join();
        }
        self.output.lock().unwrap().clone()
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// An HTTP response.
#[derive(Debug)]
pub struct Reply {
    pub status: u16,
    pub body: String,
}

impl Reply {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {:?}", self.body))
    }
}

/// One HTTP/1.1 request with `Connection: close`.
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> Reply {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
    if let Some(t) = token {
        req.push_str(&format!("Authorization: Bearer {t}\r\n"));
    }
    let body = body.unwrap_or("");
    if !body.is_empty() || method != "GET" {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            body.len()
        ));
    }
    req.push_str("\r\n");
    req.push_str(body);
    s.write_all(req.as_bytes()).unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let text = String::from_utf8_lossy(&raw).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no status line: {head:?}"));
    let body = if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        dechunk(body)
    } else {
        body.to_owned()
    };
    Reply { status, body }
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((len, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(len.trim(), 16).unwrap_or(0);
        if n == 0 || rest.len() < n {
            break;
        }
        out.push_str(&rest[..n]);
        s = rest[n..].trim_start_matches("\r\n");
    }
    out
}

/// GET /api/state as JSON.
pub fn state(addr: SocketAddr) -> serde_json::Value {
    let r = http(addr, "GET", "/api/state", None, None);
    assert_eq!(r.status, 200, "{}", r.body);
    r.json()
}

/// Polls `/api/state` until `pred` holds (panics after `timeout`).
pub fn wait_state(
    addr: SocketAddr,
    timeout: Duration,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + timeout;
    loop {
        let s = state(addr);
        if pred(&s) {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {s}"
        );
        std::thread::sleep(Duration::from_millis(25));
    }
}

/// `serve` arguments: `config`, a free loopback port, recordings under `dir`.
pub fn serve_args(config: &Path, dir: &Path) -> Vec<String> {
    vec![
        "--config".into(),
        config.display().to_string(),
        "--bind".into(),
        "127.0.0.1:0".into(),
        "--recordings".into(),
        dir.join("recordings").display().to_string(),
    ]
}

/// A TOML string literal for a path.
pub fn toml_path(p: &Path) -> String {
    format!("{:?}", p.display().to_string())
}
