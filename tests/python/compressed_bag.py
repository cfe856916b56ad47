#!/usr/bin/env python3
"""Writes an MCAP bag of sensor_msgs/CompressedImage camera frames with independent tools
(Pillow encodes the images, rosbags writes the bag), for the node's `compressed` image
transport: JPEG frames (image_transport's long format "rgb8; jpeg compressed bgr8") and
PNG frames ("png") alternating on /camera/image_raw/compressed at 10 fps, then, if asked,
one JPEG cut short (a counted rejection for the node).

Usage: compressed_bag.py OUT_BAG_DIR [--frames N] [--width W] [--height H] [--truncated]
Prints one JSON line: the stamps (ns) and formats of the frames written.
"""
import argparse
import io
import json

import numpy as np
from PIL import Image as PILImage
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TOPIC = "/camera/image_raw/compressed"
TYPE = "sensor_msgs/msg/CompressedImage"


def frame(i, width, height):
    y, x = np.mgrid[0:height, 0:width]
    rgb = np.stack([(x * 255 // max(width - 1, 1) + 8 * i) % 256,
                    y * 255 // max(height - 1, 1),
                    np.full_like(x, (40 * i) % 256)], axis=-1).astype(np.uint8)
    return PILImage.fromarray(rgb, "RGB")


def encode(img, fmt):
    buf = io.BytesIO()
    img.save(buf, format=fmt, **({"quality": 90} if fmt == "JPEG" else {}))
    return buf.getvalue()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--height", type=int, default=48)
    ap.add_argument("--truncated", action="store_true")
    a = ap.parse_args()

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    start = 1_700_000_000_000_000_000
    written = []
    with Writer(a.out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(TOPIC, TYPE, typestore=ts)

        def put(ns, fmt, data):
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                frame_id="camera_optical_frame")
            msg = T[TYPE](header=header, format=fmt, data=np.frombuffer(data, dtype=np.uint8))
            w.write(conn, ns, bytes(ts.serialize_cdr(msg, TYPE)))
            written.append({"stamp_ns": ns, "format": fmt, "bytes": len(data)})

        for i in range(a.frames):
            ns = start + i * 100_000_000
            img = frame(i, a.width, a.height)
            if i % 2 == 0:
                put(ns, "rgb8; jpeg compressed bgr8", encode(img, "JPEG"))
            else:
                put(ns, "png", encode(img, "PNG"))
        if a.truncated:
            ns = start + a.frames * 100_000_000
            data = encode(frame(a.frames, a.width, a.height), "JPEG")
            put(ns, "jpeg", data[: len(data) // 2])
    print(json.dumps({"frames": written}))


if __name__ == "__main__":
    main()
