//! No source file of any crate imports a file that imports it back, directly or around a
//! loop (`tests/python/import_cycles.py` builds the file-level graph of `crate::`,
//! `super::` and `self::` paths and reports every circle).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn import_cycles(dirs: &[PathBuf]) -> Output {
    Command::new("python3")
        .arg(repo().join("tests/python/import_cycles.py"))
        .args(dirs)
        .output()
        .expect("python3 tests/python/import_cycles.py")
}

/// Every `src/` folder of a package in the repository (workspace members and the fuzz crate).
fn crate_sources(dir: &Path, out: &mut Vec<PathBuf>) {
    if dir.join("Cargo.toml").is_file() && dir.join("src").is_dir() {
        out.push(dir.join("src"));
    }
    for entry in std::fs::read_dir(dir).expect("read_dir") {
        let path = entry.expect("dir entry").path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if path.is_dir() && !name.starts_with('.') && name != "target" && name != "src" {
            crate_sources(&path, out);
        }
    }
}

#[test]
fn no_source_file_imports_a_file_that_imports_it_back() {
    let mut dirs = Vec::new();
    crate_sources(&repo(), &mut dirs);
    assert!(
        dirs.len() >= 5,
        "found only {dirs:?}: the crate search is broken"
    );
    let out = import_cycles(&dirs);
    let report = String::from_utf8_lossy(&out.stdout);
    println!("{report}");
    assert!(
        out.status.success(),
        "{report}{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_checker_finds_a_circle_through_super_and_a_grouped_use() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    std::fs::create_dir_all(src.join("a")).unwrap();
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\n").unwrap();
    std::fs::write(src.join("a/mod.rs"), "pub mod inner;\n").unwrap();
    // a/inner.rs -> b.rs (grouped use) -> a/inner.rs (inline path): a circle
    std::fs::write(
        src.join("a/inner.rs"),
        "use crate::{b::{Thing}, a};\n#[cfg(test)]\nmod tests { use super::*; }\n",
    )
    .unwrap();
    std::fs::write(
        src.join("b.rs"),
        "pub struct Thing;\nfn f() { crate::a::inner::g() } // crate::lib::nothing\n",
    )
    .unwrap();
    let out = import_cycles(std::slice::from_ref(&src));
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{report}");
    assert!(
        report.contains("a/inner.rs -> ") && report.contains("b.rs"),
        "{report}"
    );

    // the same tree without the inline path back has no circle
    std::fs::write(src.join("b.rs"), "pub struct Thing;\n").unwrap();
    let out = import_cycles(&[src]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}
