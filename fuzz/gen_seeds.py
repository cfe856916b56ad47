#!/usr/bin/env python3
"""Writes the small seed corpora under fuzz/seeds/ from independent tools (rosbags, numpy,
Pillow, Python's pickle) and the fixtures of tests/fixtures/. Run from the repository root:
`python3 fuzz/gen_seeds.py`. Deterministic; the output is committed."""
import io
import pickle
import shutil
import struct
import sys
from pathlib import Path

import numpy as np
from PIL import Image as PILImage
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

ROOT = Path(__file__).resolve().parent
SEEDS = ROOT / "seeds"
FIXTURES = ROOT.parent / "tests" / "fixtures"  # see tests/fixtures/README.md
ts = get_typestore(Stores.ROS2_JAZZY)
T = ts.types

# Same order as TYPES in fuzz_targets/cdr.rs and known_types().
TYPES = [
    "builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration", "std_msgs/msg/Header",
    "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "sensor_msgs/msg/RegionOfInterest",
    "geometry_msgs/msg/Vector3", "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose", "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistWithCovariance", "geometry_msgs/msg/Transform",
    "geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry", "nav_msgs/msg/Path",
    "tf2_msgs/msg/TFMessage", "rosgraph_msgs/msg/Clock", "diagnostic_msgs/msg/KeyValue",
    "diagnostic_msgs/msg/DiagnosticStatus", "diagnostic_msgs/msg/DiagnosticArray",
    "sensor_msgs/msg/CompressedImage",
]


def t(sec=1, ns=2):
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns)


def header(frame="cam"):
    return T["std_msgs/msg/Header"](stamp=t(), frame_id=frame)


def vec3():
    return T["geometry_msgs/msg/Vector3"](x=1.0, y=-2.0, z=0.5)


def point():
    return T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0)


def quat():
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)


def pose():
    return T["geometry_msgs/msg/Pose"](position=point(), orientation=quat())


def twist():
    return T["geometry_msgs/msg/Twist"](linear=vec3(), angular=vec3())


def transform():
    return T["geometry_msgs/msg/Transform"](translation=vec3(), rotation=quat())


def image(enc="rgb8", w=2, h=2, bpp=3, pad=1, be=0):
    step = w * bpp + pad
    return T["sensor_msgs/msg/Image"](header=header(), height=h, width=w, encoding=enc,
                                      is_bigendian=be, step=step,
                                      data=np.arange(step * h, dtype=np.uint8))


def roi():
    return T["sensor_msgs/msg/RegionOfInterest"](x_offset=1, y_offset=2, height=3, width=4,
                                                 do_rectify=True)


def camera_info():
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(), height=4, width=8, distortion_model="plumb_bob",
        d=np.array([0.1, 0.0, 0.0, 0.0, 0.0]), k=np.eye(3).ravel(), r=np.eye(3).ravel(),
        p=np.zeros(12), binning_x=0, binning_y=0, roi=roi())


def kv():
    return T["diagnostic_msgs/msg/KeyValue"](key="fps", value="10")


def status():
    return T["diagnostic_msgs/msg/DiagnosticStatus"](level=b"\x00"[0], name="node",
                                                     message="ok", hardware_id="", values=[kv()])


def sample(name):
    M = T[name]
    return {
        "builtin_interfaces/msg/Time": lambda: t(),
        "builtin_interfaces/msg/Duration": lambda: M(sec=-1, nanosec=5),
        "std_msgs/msg/Header": header,
        "sensor_msgs/msg/Image": image,
        "sensor_msgs/msg/CameraInfo": camera_info,
        "sensor_msgs/msg/RegionOfInterest": roi,
        "geometry_msgs/msg/Vector3": vec3,
        "geometry_msgs/msg/Point": point,
        "geometry_msgs/msg/Quaternion": quat,
        "geometry_msgs/msg/Pose": pose,
        "geometry_msgs/msg/PoseStamped": lambda: M(header=header(), pose=pose()),
        "geometry_msgs/msg/PoseWithCovariance": lambda: M(pose=pose(), covariance=np.zeros(36)),
        "geometry_msgs/msg/Twist": twist,
        "geometry_msgs/msg/TwistWithCovariance": lambda: M(twist=twist(), covariance=np.zeros(36)),
        "geometry_msgs/msg/Transform": transform,
        "geometry_msgs/msg/TransformStamped": lambda: M(header=header(), child_frame_id="base",
                                                        transform=transform()),
        "nav_msgs/msg/Odometry": lambda: M(
            header=header("odom"), child_frame_id="base",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(), covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist(),
                                                             covariance=np.zeros(36))),
        "nav_msgs/msg/Path": lambda: M(header=header(), poses=[
            T["geometry_msgs/msg/PoseStamped"](header=header(), pose=pose())] * 2),
        "tf2_msgs/msg/TFMessage": lambda: M(transforms=[
            T["geometry_msgs/msg/TransformStamped"](header=header(), child_frame_id="b",
                                                    transform=transform())]),
        "rosgraph_msgs/msg/Clock": lambda: M(clock=t()),
        "diagnostic_msgs/msg/KeyValue": kv,
        "diagnostic_msgs/msg/DiagnosticStatus": status,
        "diagnostic_msgs/msg/DiagnosticArray": lambda: M(header=header(), status=[status()]),
        "sensor_msgs/msg/CompressedImage": lambda: M(
            header=header(), format="jpeg",
            data=np.frombuffer(b"\xff\xd8\xff\xd9", dtype=np.uint8)),
    }[name]()


def reset(name):
    d = SEEDS / name
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    return d


def cdr():
    d = reset("cdr")
    for i, name in enumerate(TYPES):
        raw = bytes(ts.serialize_cdr(sample(name), name))
        (d / f"{i:02d}_{name.split('/')[-1]}").write_bytes(bytes([i]) + raw)
    # The fixtures of tests/fixtures/ (rosbags-written) with their type selector.
    fixture_type = {"camera_info": 4, "clock": 19, "diagnostic_array": 22, "image_32fc1": 3,
                    "image_32fc2": 3, "image_rgb8_padded": 3, "odometry": 16, "path": 17,
                    "pose_stamped": 10, "tf_message": 18}
    for stem, i in fixture_type.items():
        raw = (FIXTURES / "cdr" / f"{stem}.cdr").read_bytes()
        (d / f"fixture_{stem}").write_bytes(bytes([i]) + raw)
    # A big-endian sample.
    be = bytes(ts.serialize_cdr(sample("nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry",
                                little_endian=False))
    (d / "odometry_be").write_bytes(bytes([16]) + be)


ENCODINGS = [("rgb8", 3), ("bgr8", 3), ("rgba8", 4), ("bgra8", 4), ("mono8", 1),
             ("mono16", 2), ("16UC1", 2), ("32FC1", 4), ("32FC2", 8)]


def images():
    d = reset("image")
    for i, (enc, bpp) in enumerate(ENCODINGS):
        for be in (0, 1):
            msg = image(enc, w=3, h=2, bpp=bpp, pad=2, be=be)
            raw = bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/Image"))
            (d / f"cdr_{enc}_{'be' if be else 'le'}").write_bytes(b"\x00" + raw)
        # Structured form (see fuzz_targets/image.rs): odd selector, encoding index,
        # width 3, height 2, little-endian, step delta 2, fit data.
        head = bytes([1, i]) + struct.pack("<HHB", 3, 2, 0) + struct.pack("<I", 2) + b"\x01"
        (d / f"structured_{enc}").write_bytes(head + bytes(range(16)))
    for stem in ("image_32fc1", "image_32fc2", "image_rgb8_padded"):
        (d / f"fixture_{stem}").write_bytes(b"\x00" + (FIXTURES / "cdr" / f"{stem}.cdr").read_bytes())
    # CompressedImage form (selector 2, then the format index of fuzz_targets/image.rs):
    # small JPEG and PNG files from Pillow, and a JPEG cut short.
    rgb = (np.arange(8 * 6 * 3, dtype=np.uint32).reshape(6, 8, 3) * 5 % 256).astype(np.uint8)
    buf = io.BytesIO()
    PILImage.fromarray(rgb, "RGB").save(buf, format="JPEG", quality=80)
    jpeg = buf.getvalue()
    (d / "compressed_jpeg").write_bytes(bytes([2, 0]) + jpeg)
    (d / "compressed_jpeg_long_format").write_bytes(bytes([2, 2]) + jpeg)
    (d / "compressed_jpeg_cut").write_bytes(bytes([2, 0]) + jpeg[: len(jpeg) // 2])
    (d / "compressed_png").write_bytes(bytes([2, 1]) + png(rgb, "RGB"))
    (d / "compressed_png_grey").write_bytes(bytes([2, 3]) + png(rgb[:, :, 0], "L"))


def small_bag(tmp, plugin):
    shutil.rmtree(tmp, ignore_errors=True)
    with Writer(tmp, version=9, storage_plugin=plugin) as w:
        ci = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        co = w.add_connection("/ground_truth/odom", "nav_msgs/msg/Odometry", typestore=ts)
        w.write(ci, 1_700_000_000_000_000_000,
                bytes(ts.serialize_cdr(image(), "sensor_msgs/msg/Image")))
        w.write(co, 1_700_000_000_050_000_000,
                bytes(ts.serialize_cdr(sample("nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry")))
    return tmp


def bags():
    d = reset("bag")
    bd = reset("bag_dir")
    tmp = Path("/tmp/scenefilter-fuzz-seeds")
    tmp.mkdir(exist_ok=True)
    m = small_bag(tmp / "m", StoragePlugin.MCAP)
    s = small_bag(tmp / "s", StoragePlugin.SQLITE3)
    mcap = next(m.glob("*.mcap")).read_bytes()
    db3 = next(s.glob("*.db3")).read_bytes()
    (bd / "small.mcap").write_bytes(mcap)
    (bd / "small.db3").write_bytes(db3)
    (d / "mcap_small").write_bytes(b"\x00" + mcap)
    (d / "mcap_truncated").write_bytes(b"\x00" + mcap[: len(mcap) // 2])
    (d / "db3_small").write_bytes(b"\x01" + db3)
    for plugin, src in (("mcap", m), ("sqlite3", s)):
        text = (src / "metadata.yaml").read_text()
        (d / f"metadata_{plugin}").write_bytes(b"\x02" + text.encode())
        # The same metadata pointing at the fixed files of bag_dir/.
        name = "small.mcap" if plugin == "mcap" else "small.db3"
        stem = next(src.glob("*." + name.split(".")[1])).name
        (d / f"dir_{plugin}").write_bytes(b"\x03" + text.replace(stem, name).encode())
    for plugin in ("mcap", "sqlite3"):
        (d / f"metadata_fixture_{plugin}").write_bytes(
            b"\x02" + (FIXTURES / "bags" / plugin / "metadata.yaml").read_bytes())


def png(arr, mode):
    buf = io.BytesIO()
    PILImage.fromarray(arr, mode).save(buf, format="PNG")
    return buf.getvalue()


def carla():
    d = reset("carla")
    fx = FIXTURES / "carla" / "Town03" / "seq_0042"
    (d / "0_meta_fixture").write_bytes(b"\x00" + (fx / "meta.pkl").read_bytes())
    (d / "1_meta_fixture").write_bytes(b"\x01" + (fx / "meta.pkl").read_bytes())
    ext = np.stack([np.eye(4)] * 2)
    for proto in (2, 4, 5):
        for name, obj in (
            ("ext_fov", {"extrinsics": ext, "fov": 90.0}),
            ("ext_k", {"extrinsics": ext.astype(np.float32), "K": np.eye(3)}),
            ("ext_dict", {"extrinsics": ext.tolist(),
                          "intrinsics": {"fx": 1.0, "fy": 1.0, "cx": 2.0, "cy": 3.0}}),
            ("fortran", {"extrinsics": np.asfortranarray(ext), "camera_matrix": np.eye(3)}),
        ):
            (d / f"1_meta_{name}_p{proto}").write_bytes(b"\x01" + pickle.dumps(obj, protocol=proto))
        misc = {"a": [1, 2.5, None, True, "s", b"b", (1, 2)], "n": -(2**70), "set": {1}}
        (d / f"0_pickle_misc_p{proto}").write_bytes(b"\x00" + pickle.dumps(misc, protocol=proto))
    flow = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    for name, arr in (("f4_chw", flow), ("f2_hwc", flow.transpose(1, 2, 0).astype(np.float16)),
                      ("f8_be", flow.astype(">f8")), ("f4_fortran", np.asfortranarray(flow))):
        buf = io.BytesIO()
        np.save(buf, arr)
        (d / f"2_npy_{name}").write_bytes(b"\x02" + buf.getvalue())
    buf = io.BytesIO()
    np.lib.format.write_array(buf, flow, version=(2, 0))
    (d / "2_npy_v2").write_bytes(b"\x02" + buf.getvalue())
    w, h = 4, 3
    uv = np.stack([flow[0], flow[1]], axis=-1).astype("<f4")
    flo = struct.pack("<fii", 202021.25, w, h) + uv.tobytes()
    (d / "3_flo").write_bytes(b"\x03" + flo)
    rgb = np.arange(h * w * 3, dtype=np.uint8).reshape(h, w, 3) * 7
    (d / "4_depth_png").write_bytes(b"\x04" + png(rgb, "RGB"))
    (d / "5_seg_png").write_bytes(b"\x05" + png(rgb, "RGB"))
    rgba = np.dstack([rgb, np.full((h, w), 255, np.uint8)])
    (d / "5_seg_rgba_png").write_bytes(b"\x05" + png(rgba, "RGBA"))
    (d / "4_depth_gray_png").write_bytes(b"\x04" + png(rgb[:, :, 0], "L"))
    (d / "4_depth_fixture").write_bytes(b"\x04" + (fx / "depth_000.png").read_bytes())
    (d / "5_seg_fixture").write_bytes(b"\x05" + (fx / "segmentation_000.png").read_bytes())


def params():
    d = reset("params")
    yaml = """scenefilter:
  ros__parameters:
    camera_topic: /cam/image
    threads: 2
    sync_slop: 0.05
    publish_tf: true
    input_width: 256
    output_size: input
/**:
  ros__parameters:
    image_qos: best_effort
    missing_flow: zero
"""
    (d / "yaml_basic").write_bytes(b"\x00" + yaml.encode())
    (d / "yaml_ns").write_bytes(b"\x00" + b"/robot/scenefilter:\n  ros__parameters:\n    reset_gap: 1.5\n    random_weights: true\n")
    args = ["--ros-args", "-p", "threads:=3", "-p", "random_config:=seed", "-r", "__node:=sf", "-r", "__ns:=/robot",
            "-r", "image:=/cam/image", "--params-file", "F", "--log-level", "info", "--",
            "--random-weights", "--bag", "in", "--out", "o"]
    (d / "args_ros").write_bytes(b"\x01" + "\0".join(args).encode() + b"\0\xff" + yaml.encode())
    (d / "args_flags").write_bytes(b"\x01" + "\0".join(["--threads=2", "--help", "--metrics", "m.json", "--publish-tf", "false", "--sync_slop", "0.1"]).encode())


if __name__ == "__main__":
    which = sys.argv[1:] or ["cdr", "images", "bags", "carla", "params"]
    for name in which:
        globals()[name]()
    total = sum(f.stat().st_size for f in SEEDS.rglob("*") if f.is_file())
    print(f"seeds: {sum(1 for f in SEEDS.rglob('*') if f.is_file())} files, {total} bytes")
