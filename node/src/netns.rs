//! Keeping DDS participants off the network: a process that speaks DDS in tests and
//! benchmarks runs inside a private network namespace whose only interface is loopback
//! (`unshare -n`, which needs root and util-linux).

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, ExitStatus};

/// Set in the environment of a process that runs inside the private namespace.
pub const NETNS_MARKER: &str = "SCENEFILTER_PRIVATE_NETNS";

/// Whether this process runs inside the private namespace (its parent said so).
pub fn inside() -> bool {
    std::env::var_os(NETNS_MARKER).is_some()
}

/// Brings `lo` up and lets it carry multicast (a route for 224.0.0.0/4), so RustDDS joins
/// its discovery group on loopback and, at exit, leaves it without an error. Multicast on
/// `lo` of a private namespace stays inside it; should the route fail, `lo` is still up.
const SETUP_LOOPBACK: &str =
    "ip link set lo up && { ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo || true; }";

/// `exe args...` in a new network namespace with `lo` up (see [`SETUP_LOOPBACK`]), marked as
/// inside it and with ROS 2 discovery limited to the host.
pub fn command<I, S>(exe: &Path, args: I) -> Command
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let mut cmd = Command::new("unshare");
    let script = format!("{SETUP_LOOPBACK} && exec \"$0\" \"$@\"");
    cmd.args(["-n", "sh", "-c", &script])
        .arg(exe)
        .args(args)
        .env(NETNS_MARKER, "1")
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("ROS_LOCALHOST_ONLY", "1");
    cmd
}

/// For a binary: `None` when already inside the namespace (go on); otherwise runs this
/// executable again, with the same arguments, inside one and returns its exit status.
pub fn rerun_inside() -> std::io::Result<Option<ExitStatus>> {
    if inside() {
        return Ok(None);
    }
    let exe = std::env::current_exe()?;
    command(&exe, std::env::args_os().skip(1))
        .status()
        .map(Some)
}
