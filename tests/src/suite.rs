//! Helpers for the tests that run the node suite's binaries: where `cargo test` put them, a
//! simulated bag, the Python peers' interpreter.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The directory of the workspace's binaries for the running test's profile
/// (`target/<profile>/`, the parent of the test executable's `deps/`). `cargo test` builds
/// `rsu` and the node binaries there because their crates have integration tests.
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent()?.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("target/debug"))
}

/// The binaries of the suite, or the name of the first one missing.
pub fn suite_bins() -> Result<PathBuf, String> {
    let dir = bin_dir();
    for b in ["rsu", "rsu_discovery", "rsu_tracker", "rsu_recorder"] {
        if !dir.join(b).is_file() {
            return Err(format!(
                "{} is missing (cargo test --workspace builds it)",
                dir.join(b).display()
            ));
        }
    }
    Ok(dir)
}

/// Runs `rsu ARGS` from `bins`, panicking with its stderr when it fails.
pub fn rsu(bins: &Path, args: &[&str]) {
    let out = Command::new(bins.join("rsu"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run rsu: {e}"));
    assert!(
        out.status.success(),
        "rsu {args:?} failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Simulates `duration_s` of the default crossing with `seed` into `dir` (bag, gt.json, site.yaml).
pub fn simulate(bins: &Path, dir: &Path, duration_s: f64, seed: u64) {
    rsu(
        bins,
        &[
            "simulate",
            "--duration-s",
            &duration_s.to_string(),
            "--seed",
            &seed.to_string(),
            "--out",
            &dir.display().to_string(),
        ],
    );
}

/// The Python of the interop peers (`RSU_PYTHON`, as tests/run_all.sh sets it), if it can import
/// `module`.
pub fn python_with(module: &str) -> Option<PathBuf> {
    let py = PathBuf::from(std::env::var_os("RSU_PYTHON")?);
    let ok = Command::new(&py)
        .args(["-c", &format!("import {module}")])
        .output()
        .is_ok_and(|o| o.status.success());
    ok.then_some(py)
}

/// A node binary running as a child process, its log (stderr and stdout) in a file; killed if the
/// test ends before it exits.
#[derive(Debug)]
pub struct NodeProcess {
    child: std::process::Child,
    /// The binary's name.
    pub name: String,
    /// Its log file.
    pub log: PathBuf,
}

impl NodeProcess {
    /// Starts `bins/name args` in DDS domain `domain_id`, on loopback only, logging to `log`.
    pub fn spawn(bins: &Path, name: &str, args: &[&str], domain_id: u16, log: &Path) -> Self {
        let file = std::fs::File::create(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
        let err = file
            .try_clone()
            .unwrap_or_else(|e| panic!("{}: {e}", log.display()));
        let child = Command::new(bins.join(name))
            .args(["--dds-interfaces", "lo"])
            .args(args)
            .env("ROS_DOMAIN_ID", domain_id.to_string())
            .stdout(file)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Self {
            child,
            name: name.to_owned(),
            log: log.to_path_buf(),
        }
    }

    /// Sends `signal` (`-INT`, `-TERM`, `-KILL`).
    pub fn signal(&self, signal: &str) {
        let ok = Command::new("kill")
            .args([signal, &self.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "kill {signal} {}", self.name);
    }

    /// True while it runs.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Waits up to `timeout` for it to exit; its status.
    pub fn wait(&mut self, timeout: std::time::Duration) -> std::process::ExitStatus {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "{} did not exit within {timeout:?}; log:\n{}",
                self.name,
                self.log_text()
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        if self.running() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Runs `cmd`, panicking with its stderr when it fails; returns its stdout parsed as JSON (the
/// check scripts and `rsu eval --json` print one JSON object).
pub fn json_output(cmd: &mut Command) -> serde_json::Value {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{cmd:?} printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// Runs the check script `tests/python/<script>` with `args` in `python`; its JSON output.
pub fn python_check(python: &Path, script: &str, args: &[&Path]) -> serde_json::Value {
    json_output(
        Command::new(python)
            .arg(crate::workspace_root().join("tests/python").join(script))
            .args(args),
    )
}

/// The `.mcap` file of a bag directory.
pub fn mcap_file(bag_dir: &Path) -> PathBuf {
    std::fs::read_dir(bag_dir)
        .unwrap_or_else(|e| panic!("{}: {e}", bag_dir.display()))
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap_or_else(|| panic!("no .mcap file in {}", bag_dir.display()))
}
