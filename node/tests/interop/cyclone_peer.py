"""An independent DDS peer for perception_node: Cyclone DDS (PyPI `cyclonedds`) publishes
camera frames and optical flow with ROS 2 type names and QoS, subscribes to the node's
outputs and checks them. Exits 0 when every check passed; prints one JSON summary line.

Usage: python3 cyclone_peer.py FRAMES WIDTH HEIGHT   (CYCLONEDDS_URI points at the loopback
config, ROS_DOMAIN_ID names the domain)."""

import json
import os
import struct
import sys
import time
from pathlib import Path

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

# The ROS 2 types as Cyclone structs, shared with the other Cyclone peers of the tests.
sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "tests" / "python"))
from ros_types import Header, Image, Odometry, Time  # noqa: E402


def main():
    frames, width, height = (int(a) for a in sys.argv[1:4])
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    dp = DomainParticipant(domain)
    sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
    reliable = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(10),
                   Policy.Durability.Volatile)
    keep = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(100))
    cam_w = DataWriter(dp, Topic(dp, "rt/camera/image_raw", Image), qos=sensor)
    flow_w = DataWriter(dp, Topic(dp, "rt/camera/optical_flow", Image), qos=sensor)
    readers = {
        "seg": DataReader(dp, Topic(dp, "rt/scenefilter/segmentation", Image), qos=keep),
        "color": DataReader(dp, Topic(dp, "rt/scenefilter/segmentation/color", Image), qos=keep),
        "depth": DataReader(dp, Topic(dp, "rt/scenefilter/depth", Image), qos=keep),
    }
    odom_r = DataReader(dp, Topic(dp, "rt/scenefilter/odom", Odometry),
                        qos=Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(100)))

    # Wait until the node matched our writers and we matched its writers.
    deadline = time.time() + 60
    while time.time() < deadline:
        if (cam_w.get_matched_subscriptions() and flow_w.get_matched_subscriptions()
                and odom_r.get_matched_publications()
                and all(r.get_matched_publications() for r in readers.values())):
            break
        time.sleep(0.05)
    else:
        print(json.dumps({"error": "no match with perception_node within 60 s"}))
        return 1
    time.sleep(1.0)

    got = {k: {} for k in list(readers) + ["odom"]}
    sent = []
    base = 1_700_000_100
    for i in range(frames):
        stamp = Time(sec=base, nanosec=i * 100_000_000)
        hdr = Header(stamp=stamp, frame_id="cyclone_camera")
        rgb = bytes(((x * 3 + y * 5 + i * 7) % 256) for y in range(height) for x in range(width) for _ in range(3))
        bgr = Image(header=hdr, height=height, width=width, encoding="bgr8", is_bigendian=0, step=width * 3,
                    data=list(rgb))
        flow = struct.pack("<%df" % (2 * width * height), *([1.0, 0.5] * (width * height)))
        fl = Image(header=hdr, height=height, width=width, encoding="32FC2", is_bigendian=0, step=width * 8,
                   data=list(flow))
        flow_w.write(fl)
        cam_w.write(bgr)
        sent.append((stamp.sec, stamp.nanosec))
        # Collect until this frame's odometry arrived (or 20 s).
        until = time.time() + 20
        while time.time() < until:
            for k, r in readers.items():
                for s in r.take(N=20):
                    got[k][(s.header.stamp.sec, s.header.stamp.nanosec)] = s
            for s in odom_r.take(N=20):
                got["odom"][(s.header.stamp.sec, s.header.stamp.nanosec)] = s
            if sent[-1] in got["odom"]:
                break
            time.sleep(0.01)
    time.sleep(0.5)
    for k, r in readers.items():
        for s in r.take(N=100):
            got[k][(s.header.stamp.sec, s.header.stamp.nanosec)] = s

    problems = []
    want = set(sent)
    for k in got:
        if set(got[k]) != want:
            problems.append(f"{k}: stamps {sorted(got[k])} != sent {sorted(want)}")
    expect_enc = {"seg": "mono8", "color": "rgb8", "depth": "32FC1"}
    for k, enc in expect_enc.items():
        for s in got[k].values():
            if (s.encoding, s.width, s.height) != (enc, width, height):
                problems.append(f"{k}: {s.encoding} {s.width}x{s.height}")
            if s.header.frame_id != "cyclone_camera":
                problems.append(f"{k}: frame_id {s.header.frame_id}")
            if len(s.data) != s.step * s.height:
                problems.append(f"{k}: {len(s.data)} bytes for step {s.step} x {s.height}")
    for s in got["odom"].values():
        if (s.header.frame_id, s.child_frame_id) != ("odom", "camera_link"):
            problems.append(f"odom frames {s.header.frame_id} -> {s.child_frame_id}")
    print(json.dumps({"sent": len(sent), "received": {k: len(v) for k, v in got.items()}, "problems": problems}))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
