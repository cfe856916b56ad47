//! The `ros2msg` schema texts are complete (every non-primitive field type has its own
//! `MSG:` block, once), and the nalgebra and time conversions are exact inverses.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use scenefilter_msgs::builtin_interfaces::{Duration, Time};
use scenefilter_msgs::diagnostic_msgs::*;
use scenefilter_msgs::geometry_msgs::*;
use scenefilter_msgs::nav_msgs::{Odometry, Path};
use scenefilter_msgs::rosgraph_msgs::Clock;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image, RegionOfInterest};
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// Checks the schema of `T` is self-contained and returns its `MSG:` block names.
fn check_schema<T: RosMessage>() -> Vec<String> {
    let text = T::definition();
    let sep = "=".repeat(80);
    let mut blocks: Vec<(String, Vec<String>)> =
        vec![(format!("{}/{}", T::PACKAGE, T::NAME), vec![])];
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        if line == sep {
            let name = lines
                .next()
                .and_then(|l| l.strip_prefix("MSG: "))
                .expect("MSG: line after separator");
            blocks.push((name.to_owned(), vec![]));
        } else {
            assert!(
                !line.starts_with("==="),
                "{}: separator of the wrong length",
                T::NAME
            );
            blocks.last_mut().unwrap().1.push(line.to_owned());
        }
    }
    let names: Vec<String> = blocks.iter().map(|b| b.0.clone()).collect();
    for (name, body) in &blocks {
        let pkg = name.split('/').next().unwrap();
        for line in body.iter().filter(|l| !l.trim().is_empty()) {
            let ty = line.split_whitespace().next().unwrap();
            let base = ty.split('[').next().unwrap();
            if PRIMITIVES.contains(&base) {
                continue;
            }
            let full = if base.contains('/') {
                base.to_owned()
            } else {
                format!("{pkg}/{base}")
            };
            assert!(
                names.contains(&full),
                "{}: field type {full} (in {name}) has no MSG block",
                T::NAME
            );
        }
    }
    let mut unique = names.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(
        unique.len(),
        names.len(),
        "{}: a dependency appears twice",
        T::NAME
    );
    names
}

#[test]
fn schemas_are_complete() {
    check_schema::<Time>();
    check_schema::<Duration>();
    check_schema::<Header>();
    check_schema::<Image>();
    check_schema::<RegionOfInterest>();
    check_schema::<CameraInfo>();
    check_schema::<Vector3Msg>();
    check_schema::<Point>();
    check_schema::<Quaternion>();
    check_schema::<Pose>();
    check_schema::<PoseStamped>();
    check_schema::<PoseWithCovariance>();
    check_schema::<Twist>();
    check_schema::<TwistWithCovariance>();
    check_schema::<Transform>();
    check_schema::<TransformStamped>();
    check_schema::<Path>();
    check_schema::<TFMessage>();
    check_schema::<Clock>();
    check_schema::<KeyValue>();
    check_schema::<DiagnosticStatus>();
    check_schema::<DiagnosticArray>();
    let odom = check_schema::<Odometry>();
    assert_eq!(
        odom,
        [
            "nav_msgs/Odometry",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ]
    );
    assert_eq!(Odometry::type_name(), "nav_msgs/msg/Odometry");
    assert!(Image::definition().starts_with("std_msgs/Header header\n"));
}

type Vector3Msg = scenefilter_msgs::geometry_msgs::Vector3;

fn sample_isometry() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(1.5, -2.25, 0.125),
        UnitQuaternion::from_euler_angles(0.1, -0.3, 0.785),
    )
}

#[test]
fn pose_transform_and_odometry_roundtrip_through_nalgebra() {
    let iso = sample_isometry();
    let back = Isometry3::try_from(&Pose::from(&iso)).unwrap();
    assert!((back.to_homogeneous() - iso.to_homogeneous()).abs().max() < 1e-12);
    let back = Isometry3::try_from(&Transform::from(&iso)).unwrap();
    assert!((back.to_homogeneous() - iso.to_homogeneous()).abs().max() < 1e-12);
    let odom = Odometry::from_isometry(
        Header::default(),
        "camera_link",
        &iso,
        Vector3::new(3.0, 0.0, -0.5),
        Vector3::new(0.0, 0.01, -0.2),
    );
    assert_eq!(odom.child_frame_id, "camera_link");
    assert_eq!(odom.twist.twist.linear.x, 3.0);
    let back = Isometry3::try_from(&odom).unwrap();
    assert!((back.to_homogeneous() - iso.to_homogeneous()).abs().max() < 1e-12);
}

#[test]
fn quaternion_field_order_matches_ros() {
    // The fixture odometry holds a 45 degree yaw as (0, 0, 0.3827, 0.9239).
    let pose = Pose {
        position: Point::default(),
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.3826834323650898,
            w: 0.9238795325112867,
        },
    };
    let iso = Isometry3::try_from(&pose).unwrap();
    let (_, _, yaw) = iso.rotation.euler_angles();
    assert!((yaw - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
}

#[test]
fn bad_quaternions_and_positions_are_rejected_naming_the_field() {
    let mut pose = Pose {
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        },
        ..Default::default()
    };
    let err = Isometry3::try_from(&pose).unwrap_err();
    assert!(err.to_string().starts_with("pose.orientation"), "{err}");
    pose.orientation = Quaternion {
        x: f64::NAN,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
    assert!(Isometry3::try_from(&pose).is_err());
    pose.orientation = Quaternion::default();
    pose.position.y = f64::INFINITY;
    let err = Isometry3::try_from(&pose).unwrap_err();
    assert!(err.to_string().starts_with("pose.position"), "{err}");
    // A slightly denormalised quaternion is accepted and normalised.
    pose.position.y = 0.0;
    pose.orientation = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.001,
    };
    let iso = Isometry3::try_from(&pose).unwrap();
    assert!((iso.rotation.w - 1.0).abs() < 1e-15);
}

#[test]
fn time_converts_to_std_and_nanoseconds() {
    let t = Time {
        sec: 1_700_000_000,
        nanosec: 123_456_789,
    };
    assert_eq!(t.to_nanos(), 1_700_000_000_123_456_789);
    assert_eq!(Time::from_nanos(t.to_nanos()).unwrap(), t);
    let sys: std::time::SystemTime = t.into();
    assert_eq!(Time::try_from(sys).unwrap(), t);
    assert_eq!(
        Time::from_nanos(-1).unwrap(),
        Time {
            sec: -1,
            nanosec: 999_999_999
        }
    );
    assert!(Time::from_nanos(i64::MAX).is_err(), "beyond int32 seconds");
    let d = Duration::try_from(std::time::Duration::from_millis(1500)).unwrap();
    assert_eq!(
        d,
        Duration {
            sec: 1,
            nanosec: 500_000_000
        }
    );
    assert_eq!(
        std::time::Duration::try_from(d).unwrap(),
        std::time::Duration::from_millis(1500)
    );
    assert!(std::time::Duration::try_from(Duration {
        sec: -1,
        nanosec: 0
    })
    .is_err());
    assert!(Time {
        sec: 0,
        nanosec: 1_000_000_000
    }
    .validate()
    .is_err());
    let later = Time {
        sec: 1_700_000_001,
        nanosec: 23_456_789,
    };
    assert_eq!(
        later.since(t),
        Duration {
            sec: 0,
            nanosec: 900_000_000
        }
    );
    assert_eq!(t.since(later).to_nanos(), -900_000_000);
}

#[test]
fn camera_info_from_fov() {
    let ci = CameraInfo::from_horizontal_fov(Header::default(), 1024, 512, 90.0);
    let (fx, fy, cx, cy) = ci.intrinsics();
    assert!((fx - 512.0).abs() < 1e-9 && (fy - 512.0).abs() < 1e-9);
    assert_eq!((cx, cy), (511.5, 255.5));
}
