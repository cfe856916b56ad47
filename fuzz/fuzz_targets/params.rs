//! Node parameters (node/src/params/): the ROS 2 YAML parameter file and the command
//! line with `--ros-args`.
//!
//! Byte 0 even: the rest is a YAML parameter file applied for node `/scenefilter`. Byte 0
//! odd: the rest, up to a 0xFF byte, is the argument list split at NUL bytes; after 0xFF
//! comes the text of the parameter file every `--params-file` argument is pointed at.
//!
//! Checks: no panic; what parses yields typed parameters or a clear error; topic names
//! resolve.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use scenefilter_fuzz::params::{CommandLine, ParamSet};
use scenefilter_fuzz::scratch_file;

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    if sel & 1 == 0 {
        let Ok(text) = std::str::from_utf8(rest) else {
            return;
        };
        let mut params = ParamSet::default();
        let _ = params.apply_yaml(text, Path::new("params.yaml"), "/scenefilter");
        return;
    }
    let (args, file) = match rest.iter().position(|&b| b == 0xff) {
        Some(i) => (&rest[..i], &rest[i + 1..]),
        None => (rest, &[][..]),
    };
    let Ok(args) = std::str::from_utf8(args) else {
        return;
    };
    let file_path = scratch_file("params.yaml", file);
    let file_path = file_path.to_str().unwrap();
    let mut list: Vec<&str> = args.split('\0').collect();
    for i in 1..list.len() {
        if list[i - 1] == "--params-file" {
            list[i] = file_path;
        }
    }
    let Ok(cl) = CommandLine::parse(&list) else {
        return;
    };
    let _ = cl.fully_qualified_name();
    for topic in ["~/depth", "image", "/abs/topic", "~", ""] {
        let _ = cl.resolve_topic(topic);
    }
    let _ = cl.node_params();
});
