"""A raw DDS writer (Cyclone DDS, PyPI `cyclonedds`) that sends malformed samples on
perception_node's input topics under their ROS 2 names and type names, so the node's
reader takes them as sensor_msgs/Image and must reject them:

  truncated   a header only: the sample ends where height would start
  huge_seq    every field up to `data`, whose length says 0xFFFFFFF0 bytes, then 16 bytes
  bad_utf8    `encoding` as raw bytes that are not UTF-8
  garbage     random bytes
  lying       a well-formed Image whose width x height (65535 x 65535) its data does not hold

Usage: python3 malformed_writer.py TOPIC KIND COUNT   (TOPIC e.g. rt/camera/image_raw;
CYCLONEDDS_URI points at the loopback config, ROS_DOMAIN_ID names the domain). Waits up
to 60 s for a matched reader, writes COUNT samples 50 ms apart, lingers 1 s so they are
delivered, prints one JSON line and exits 0."""

import json
import os
import random
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
import cyclonedds.idl.types as t
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

from ros_types import IMAGE, Header, Image, Time


@dataclass
class Truncated(IdlStruct, typename=IMAGE):
    header: Header


@dataclass
class HugeSeq(IdlStruct, typename=IMAGE):
    header: Header
    height: t.uint32
    width: t.uint32
    encoding: str
    is_bigendian: t.uint8
    step: t.uint32
    data_len: t.uint32
    tail: t.array[t.uint8, 16]


@dataclass
class BadUtf8(IdlStruct, typename=IMAGE):
    header: Header
    height: t.uint32
    width: t.uint32
    encoding: t.sequence[t.uint8]
    is_bigendian: t.uint8
    step: t.uint32
    data: t.sequence[t.uint8]


@dataclass
class Garbage(IdlStruct, typename=IMAGE):
    blob: t.sequence[t.uint8]


def header(i):
    return Header(stamp=Time(sec=1_700_000_900, nanosec=i * 1000), frame_id="malformed")


def sample(kind, i, rng):
    if kind == "truncated":
        return Truncated, Truncated(header=header(i))
    if kind == "huge_seq":
        return HugeSeq, HugeSeq(header=header(i), height=32, width=64, encoding="rgb8", is_bigendian=0,
                                step=192, data_len=0xFFFFFFF0, tail=[7] * 16)
    if kind == "bad_utf8":
        # The bytes of a CDR string with its terminating NUL, but not UTF-8.
        return BadUtf8, BadUtf8(header=header(i), height=32, width=64, encoding=[0xFF, 0xFE, 0xC3, 0x28, 0],
                                is_bigendian=0, step=192, data=[1] * 64)
    if kind == "garbage":
        return Garbage, Garbage(blob=[rng.randrange(256) for _ in range(rng.randrange(0, 200))])
    if kind == "lying":
        return Image, Image(header=header(i), height=65535, width=65535, encoding="rgb8", is_bigendian=0,
                            step=65535 * 3, data=[0] * 300)
    raise SystemExit(f"unknown kind {kind}")


def main():
    topic, kind, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    rng = random.Random(9)
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    ty, _ = sample(kind, 0, rng)
    qos = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(count),
              Policy.Durability.Volatile)
    writer = DataWriter(dp, Topic(dp, topic, ty), qos=qos)
    deadline = time.time() + 60
    while not writer.get_matched_subscriptions():
        if time.time() > deadline:
            print(json.dumps({"error": f"no reader matched {topic} within 60 s"}))
            return 1
        time.sleep(0.05)
    time.sleep(0.5)
    for i in range(count):
        writer.write(sample(kind, i, rng)[1])
        time.sleep(0.05)
    time.sleep(1.0)
    print(json.dumps({"topic": topic, "kind": kind, "written": count,
                      "matched": len(writer.get_matched_subscriptions())}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
