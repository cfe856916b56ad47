//! Parameters from the command line (rclcpp's `--ros-args` and plain flags), from ROS 2
//! YAML parameter files, topic resolution with remaps, and the errors for bad values.

use scenefilter_node::params::{CommandLine, MissingFlow, OutputSize, ParamError, WeightsSource};

fn parse(args: &[&str]) -> Result<CommandLine, ParamError> {
    CommandLine::parse(args)
}

#[test]
fn ros_args_set_parameters_and_remap_topics() {
    let cl = parse(&[
        "--ros-args",
        "-p",
        "sync_slop:=0.02",
        "-p",
        "missing_flow:=skip",
        "-p",
        "publish_tf:=false",
        "-p",
        "reset_gap:=2", // an integer where a double is declared
        "--param",
        "output_size:=input",
        "-r",
        "/camera/image_raw:=/carla/rgb",
        "-r",
        "~/depth:=/perception/depth",
        "-r",
        "__node:=sf",
        "-r",
        "__ns:=/robot",
        "--log-level",
        "debug",
    ])
    .unwrap();
    let p = cl.node_params().unwrap();
    assert_eq!(p.runtime.sync_slop, 0.02);
    assert_eq!(p.runtime.missing_flow, MissingFlow::Skip);
    assert!(!p.runtime.publish_tf);
    assert_eq!(p.runtime.reset_gap, 2.0);
    assert_eq!(p.output_size, OutputSize::Input);
    assert_eq!(cl.fully_qualified_name(), "/robot/sf");
    assert_eq!(cl.resolve_topic(&p.camera_topic), "/carla/rgb");
    assert_eq!(cl.resolve_topic(&p.depth_topic), "/perception/depth");
    assert_eq!(
        cl.resolve_topic(&p.segmentation_topic),
        "/robot/sf/segmentation"
    );
    assert_eq!(cl.resolve_topic("relative/topic"), "/robot/relative/topic");
    assert_eq!(cl.resolve_topic(&p.tf_topic), "/tf");
}

#[test]
fn plain_flags_and_order_of_sources() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("p.yaml");
    std::fs::write(
        &file,
        "/**:\n  ros__parameters:\n    sync_slop: 0.5\n    flow_timeout: 0.3\n",
    )
    .unwrap();
    let f = file.to_str().unwrap();
    // Later sources win.
    let cl = parse(&[
        "--sync-slop",
        "0.1",
        "--params-file",
        f,
        "--flow_timeout=0.05",
    ])
    .unwrap();
    let p = cl.node_params().unwrap();
    assert_eq!(p.runtime.sync_slop, 0.5);
    assert_eq!(p.runtime.flow_timeout, 0.05);
    let cl = parse(&["--params-file", f, "--ros-args", "-p", "sync_slop:=0.01"]).unwrap();
    assert_eq!(cl.node_params().unwrap().runtime.sync_slop, 0.01);
    // Bool flags with and without a value.
    let cl = parse(&[
        "--random-weights",
        "--publish-tf",
        "false",
        "--bag",
        "in",
        "--out",
        "out",
    ])
    .unwrap();
    let p = cl.node_params().unwrap();
    assert_eq!(p.weights, WeightsSource::Random("tiny".into()));
    assert!(!p.runtime.publish_tf);
    assert_eq!(cl.bag.as_deref(), Some(std::path::Path::new("in")));
    assert!(parse(&["--help"]).unwrap().help);
}

#[test]
fn yaml_files_in_the_ros2_format() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("params.yaml");
    std::fs::write(
        &file,
        r#"
/**:
  ros__parameters:
    camera_frame: cam_wildcard
    reset_gap: 3.0
scenefilter:
  ros__parameters:
    camera_frame: cam_by_name
    input_width: 256
    camera_topic: /front/image
other_node:
  ros__parameters:
    input_width: 9999
robot:
  scenefilter:
    ros__parameters:
      input_height: 48
"#,
    )
    .unwrap();
    let f = file.to_str().unwrap();
    let p = parse(&["--ros-args", "--params-file", f])
        .unwrap()
        .node_params()
        .unwrap();
    assert_eq!(p.camera_frame, "cam_by_name");
    assert_eq!(p.runtime.reset_gap, 3.0);
    assert_eq!(p.input_width, 256);
    let (_, shipped_height) =
        scenefilter_node::params::trained_input_size(&scenefilter_node::params::shipped_weights())
            .unwrap();
    assert_eq!(
        p.input_height,
        shipped_height, // the shipped weights' own size, not 48
        "the /robot/scenefilter block is for another namespace"
    );
    assert_eq!(p.camera_topic, "/front/image");
    let p = parse(&["--ros-args", "-r", "__ns:=/robot", "--params-file", f])
        .unwrap()
        .node_params()
        .unwrap();
    assert_eq!(p.input_height, 48);
    assert_eq!(p.camera_frame, "cam_wildcard");
}

#[test]
fn bad_parameters_are_named() {
    let err = |args: &[&str]| {
        parse(args)
            .and_then(|cl| cl.node_params())
            .unwrap_err()
            .to_string()
    };
    assert!(err(&["--ros-args", "-p", "no_such:=1"]).contains("no_such"));
    assert!(err(&["--ros-args", "-p", "input_width:=wide"]).contains("input_width"));
    assert!(err(&["--ros-args", "-p", "missing_flow:=maybe"]).contains("missing_flow"));
    assert!(err(&["--ros-args", "-p", "sync_slop:=-1"]).contains("sync_slop"));
    assert!(err(&["--ros-args", "-p", "sync_slop"]).contains("name:=value"));
    assert!(err(&["--ros-args", "--bogus"]).contains("--bogus"));
    assert!(err(&["stray"]).contains("stray"));
    assert!(err(&["--image-qos", "fast"]).contains("image_qos"));
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.yaml");
    std::fs::write(
        &bad,
        "scenefilter:\n  ros__parameters:\n    input_width: [1, 2]\n",
    )
    .unwrap();
    let msg = err(&["--params-file", bad.to_str().unwrap()]);
    assert!(
        msg.contains("bad.yaml") && msg.contains("input_width"),
        "{msg}"
    );
    std::fs::write(&bad, "just: text\n").unwrap();
    assert!(err(&["--params-file", bad.to_str().unwrap()]).contains("ros__parameters"));
    assert!(err(&["--params-file", "/nonexistent.yaml"]).contains("/nonexistent.yaml"));
}

#[test]
fn input_size_defaults_to_what_the_weights_were_trained_at() {
    let shipped = scenefilter_node::params::shipped_weights();
    let train: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(shipped.with_extension("train.json")).unwrap(),
    )
    .unwrap();
    let side = |k: &str| train[k].as_u64().unwrap() as usize;
    assert_eq!(
        scenefilter_node::params::trained_input_size(&shipped),
        Some((side("width"), side("height")))
    );
    let missing = std::path::Path::new("/nonexistent/weights.bpk");
    assert_eq!(scenefilter_node::params::trained_input_size(missing), None);
}
