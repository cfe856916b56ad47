//! Child processes of the fault and load tests: the workspace's binaries, killed on drop,
//! and what `/proc` says about a process (memory, threads, file descriptors).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// `target/<profile>/<name>`: a binary of the workspace, built by `cargo test --workspace`
/// beside the test binaries (`target/<profile>/deps/<test>-<hash>`). Binaries of other
/// packages have no `CARGO_BIN_EXE_*` here, so they are found by this path.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binary in target/<profile>/deps");
    let path = profile_dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the workspace's binaries first (`cargo test --workspace` or \
         `cargo build --workspace --bins`)",
        path.display()
    );
    path
}

/// A child process that is SIGKILLed and reaped when dropped (a failing test leaves none).
pub struct Proc {
    pub name: String,
    child: Option<Child>,
}

impl Proc {
    /// Spawns `cmd` (stdout to null unless the caller set it).
    pub fn spawn(name: &str, mut cmd: Command) -> Proc {
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Proc {
            name: name.to_owned(),
            child: Some(child),
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().expect("process still owned").id()
    }

    /// Still running (not exited, not reaped)?
    pub fn is_running(&mut self) -> bool {
        match self.child.as_mut() {
            Some(c) => c.try_wait().expect("try_wait").is_none(),
            None => false,
        }
    }

    /// Sends `signal` (e.g. "KILL", "TERM") to the process by its id.
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .args([format!("-{signal}"), self.pid().to_string()])
            .status()
            .expect("kill");
        assert!(status.success(), "kill -{signal} {} failed", self.name);
    }

    /// Waits up to `timeout` for the exit; `None` if it is still running then.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.as_mut()?.try_wait().expect("try_wait") {
                self.child = None;
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends `signal` and waits up to `within` for the exit; panics if it is still
    /// running then.
    pub fn stop(&mut self, signal: &str, within: Duration) -> ExitStatus {
        self.signal(signal);
        self.wait_timeout(within)
            .unwrap_or_else(|| panic!("{}: no exit within {within:?} of SIG{signal}", self.name))
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) -> Option<ExitStatus> {
        let mut c = self.child.take()?;
        let _ = c.kill();
        c.wait().ok()
    }

    /// Waits for the exit and returns (status, stdout, stderr) for a process started with
    /// piped output.
    pub fn output(mut self) -> std::process::Output {
        self.child
            .take()
            .expect("process still owned")
            .wait_with_output()
            .expect("wait_with_output")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// What `/proc/PID` says about a process.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ProcStats {
    /// Resident set size now, KiB.
    pub rss_kb: u64,
    /// Peak resident set size since the start, KiB.
    pub hwm_kb: u64,
    pub threads: u64,
    pub fds: u64,
    /// UDP sockets among the fds (DDS readers and writers do not open sockets; participants do).
    pub sockets: u64,
}

/// Reads `/proc/PID/status` and `/proc/PID/fd`; `None` when the process is gone.
pub fn proc_stats(pid: u32) -> Option<ProcStats> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    let mut fds = 0;
    let mut sockets = 0;
    if let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/fd")) {
        for e in dir.flatten() {
            fds += 1;
            if std::fs::read_link(e.path())
                .map(|t| t.to_string_lossy().starts_with("socket:"))
                .unwrap_or(false)
            {
                sockets += 1;
            }
        }
    }
    Some(ProcStats {
        rss_kb: field("VmRSS:"),
        hwm_kb: field("VmHWM:"),
        threads: field("Threads:"),
        fds,
        sockets,
    })
}

/// A `perception_node` command on a small random network (tiny config, 64x32 input),
/// diagnostics twice a second, in `domain`; `extra` are more `--ros-args -p` settings
/// (`name:=value`), applied after those, so they override them (`diagnostics_period`).
pub fn node_command(domain: u16, extra: &[&str]) -> Command {
    node_command_at(domain, (64, 32), extra)
}

/// [`node_command`] with another model input size (width, height).
pub fn node_command_at(domain: u16, size: (u32, u32), extra: &[&str]) -> Command {
    let mut cmd = Command::new(bin("perception_node"));
    cmd.arg("--random-weights")
        .args(["--input-width", &size.0.to_string()])
        .args(["--input-height", &size.1.to_string()]);
    cmd.args(["--ros-args", "-p", "diagnostics_period:=0.5"]);
    for p in extra {
        cmd.args(["-p", p]);
    }
    cmd.env("ROS_DOMAIN_ID", domain.to_string())
        .env(
            "RUST_LOG",
            std::env::var("RUST_LOG").unwrap_or("info,rustdds=error,ros2_client=warn".into()),
        )
        .stdout(Stdio::null());
    cmd
}

/// `cond` polled every 20 ms until true, or panics with `what` after `timeout`.
pub fn wait_until(timeout: Duration, what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !cond() {
        assert!(
            Instant::now() < deadline,
            "timed out after {timeout:?}: {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}
