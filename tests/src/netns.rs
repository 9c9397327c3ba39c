//! A private network namespace with only `lo` up, for tests that use LSL (its discovery
//! multicasts must never leave this machine). Std only: the hardware crate's LSL tests include
//! this file too (`hardware/tests/support/`), since they cannot depend on this crate.

/// Set (to the namespace's name) in a test re-executed by [`in_private_netns`].
pub const NETNS_ENV: &str = "SOFTBCI_E2E_NETNS";

struct Netns(String);

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = ip(&["netns", "delete", &self.0]);
    }
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = std::process::Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run `ip`: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// LSL discovery multicasts, which must never leave this machine: a test that uses LSL calls
/// this first. In the test process it re-executes the test `test_path` (as libtest names it,
/// e.g. `faults_eeg::name`) inside a fresh network namespace with only `lo` up, waits, deletes
/// the namespace and returns `false` (the child's failure fails the test). Inside the namespace
/// it checks that only `lo` exists and returns `true`: run the body.
///
/// # Panics
/// If the namespace cannot be made (needs root and iproute2; the test fails, it never skips) or
/// the child failed.
pub fn in_private_netns(test_path: &str) -> bool {
    if std::env::var_os(NETNS_ENV).is_some() {
        let mut interfaces: Vec<String> = std::fs::read_dir("/sys/class/net")
            .expect("/sys/class/net")
            .filter_map(Result::ok)
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        interfaces.sort();
        assert_eq!(
            interfaces,
            ["lo"],
            "refusing to run LSL outside a loopback-only namespace"
        );
        return true;
    }
    static COUNTER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let name = format!(
        "sbci-e2e-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
    );
    if let Err(e) = ip(&["netns", "add", &name]) {
        panic!(
            "LSL tests run in a private network namespace (LSL discovery multicasts), and \
             creating one failed: {e}. Run the tests as root with iproute2 installed."
        );
    }
    let ns = Netns(name);
    ip(&["netns", "exec", &ns.0, "ip", "link", "set", "lo", "up"]).expect("lo up");
    ip(&[
        "netns",
        "exec",
        &ns.0,
        "ip",
        "route",
        "add",
        "224.0.0.0/4",
        "dev",
        "lo",
    ])
    .expect("multicast route on lo");
    let exe = std::env::current_exe().expect("test executable");
    let status = std::process::Command::new("ip")
        .args(["netns", "exec", &ns.0])
        .arg(&exe)
        .args(["--exact", test_path, "--nocapture", "--test-threads=1"])
        .env(NETNS_ENV, &ns.0)
        .status()
        .expect("run the test inside the namespace");
    drop(ns);
    assert!(
        status.success(),
        "{test_path} failed inside its network namespace ({status})"
    );
    false
}
