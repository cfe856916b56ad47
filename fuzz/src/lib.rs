//! Helpers shared by the fuzz targets, and the node's parameters.

/// scenefilter-node's parameters (the folder node/src/params/), compiled from their source
/// files: scenefilter-node pulls burn and ros2-client. They name one type outside the
/// folder, `scenefilter_viz::RerunSink`, from scenefilter-viz without its `rerun` feature.
#[path = "../../node/src/params/mod.rs"]
#[allow(dead_code, unused_imports, clippy::all)]
pub mod params;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A scratch directory of this process (under `$TMPDIR`, best on a tmpfs such as
/// `/dev/shm`), for decoders that read files by path.
pub fn scratch_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("scenefilter-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("create the scratch directory");
        dir
    })
}

/// Writes `bytes` to `name` in the scratch directory and returns its path.
pub fn scratch_file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch_dir().join(name);
    std::fs::write(&path, bytes).expect("write a scratch file");
    path
}
