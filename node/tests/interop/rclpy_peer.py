"""A ROS 2 Jazzy graph beside perception_node: rclpy 7.1 with rmw_fastrtps_cpp (the PyPI
wheels of tests/requirements-jazzy.txt), every setting at its default, as a new user's node
would be. Publishes camera frames, flow and camera_info, subscribes to every output the
wheels have types for (tf2_msgs is not on PyPI), and checks what the node shows of itself.
Prints one JSON line; exits 0 when every check passed.

Usage (ROS_DOMAIN_ID names the domain; run inside a private network namespace):
  rclpy_peer.py graph FRAMES WIDTH HEIGHT DEPTH_ENCODING
      the graph (node, topics, types), the parameter services, /parameter_events,
      ~/reset, every output with stamps and encodings
  rclpy_peer.py count FRAMES WIDTH HEIGHT DEPTH_ENCODING
      only the outputs: frames received of FRAMES per output
  rclpy_peer.py sim_time FIRST_NS LAST_NS
      use_sim_time: /clock from `bag_replay --clock` and the node's stamps inside the bag
  rclpy_peer.py lifecycle FRAMES WIDTH HEIGHT
      a managed node driven as `ros2 lifecycle set` drives it
"""

import json
import struct
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, qos_profile_parameter_events

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Empty

NODE = "/scenefilter"
BASE_SEC = 1_700_000_300
IMAGES = {
    "segmentation": "/scenefilter/segmentation",
    "segmentation_color": "/scenefilter/segmentation/color",
    "depth": "/scenefilter/depth",
}
STEP_BYTES = {"mono8": 1, "rgb8": 3, "32FC1": 4, "16UC1": 2}
PUBLISHERS = {
    "/scenefilter/segmentation": "sensor_msgs/msg/Image",
    "/scenefilter/segmentation/color": "sensor_msgs/msg/Image",
    "/scenefilter/depth": "sensor_msgs/msg/Image",
    "/scenefilter/optical_flow": "sensor_msgs/msg/Image",
    "/scenefilter/pose": "geometry_msgs/msg/PoseStamped",
    "/scenefilter/odom": "nav_msgs/msg/Odometry",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
SUBSCRIPTIONS = {
    "/camera/image_raw": "sensor_msgs/msg/Image",
    "/camera/optical_flow": "sensor_msgs/msg/Image",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/scenefilter/reset": "std_msgs/msg/Empty",
}


def stamp_key(stamp):
    return (stamp.sec, stamp.nanosec)


class Peer:
    """The rclpy node: its publishers, its subscriptions to every output and what came."""

    def __init__(self, node):
        self.node = node
        self.got = {k: {} for k in list(IMAGES) + ["pose", "odom"]}
        self.diagnostics = []
        self.events = []
        self.clocks = []
        for name, topic in IMAGES.items():
            node.create_subscription(Image, topic, self.keep(name), qos_profile_sensor_data)
        node.create_subscription(PoseStamped, "/scenefilter/pose", self.keep("pose"), 10)
        node.create_subscription(Odometry, "/scenefilter/odom", self.keep("odom"), 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        node.create_subscription(ParameterEvent, "/parameter_events", self.events.append,
                                 qos_profile_parameter_events)
        node.create_subscription(Clock, "/clock", self.clocks.append, 10)
        self.camera = node.create_publisher(Image, "/camera/image_raw", 10)
        self.flow = node.create_publisher(Image, "/camera/optical_flow", 10)
        self.info = node.create_publisher(CameraInfo, "/camera/camera_info", 10)
        self.reset = node.create_publisher(Empty, "/scenefilter/reset", 10)

    def keep(self, name):
        def on_message(msg):
            summary = {"frame_id": msg.header.frame_id}
            if isinstance(msg, Image):
                summary.update(encoding=msg.encoding, width=msg.width, height=msg.height,
                               step=msg.step, bytes=len(msg.data), data=msg.data)
            self.got[name][stamp_key(msg.header.stamp)] = summary
        return on_message

    def spin_until(self, done, timeout):
        until = time.time() + timeout
        while time.time() < until:
            if done():
                return True
            rclpy.spin_once(self.node, timeout_sec=0.02)
        return done()

    def spin_for(self, seconds):
        self.spin_until(lambda: False, seconds)

    def matched(self):
        """The node subscribes to our inputs and publishes every output we read."""
        counts = [self.camera.get_subscription_count(), self.flow.get_subscription_count()]
        counts += [self.node.count_publishers(t) for t in list(IMAGES.values())
                   + ["/scenefilter/pose", "/scenefilter/odom", "/diagnostics"]]
        return all(c > 0 for c in counts)

    def send_frames(self, frames, width, height, first=0, period=0.2, wait=10):
        """FRAMES camera + flow pairs 100 ms apart in stamps from frame FIRST on; each
        waits for its odometry (or WAIT seconds)."""
        sent = []
        flow = struct.pack("<%df" % (2 * width * height), *([1.0, 0.5] * (width * height)))
        for i in range(first, first + frames):
            stamp = rclpy.time.Time(seconds=BASE_SEC, nanoseconds=i * 100_000_000).to_msg()
            cam = Image(height=height, width=width, encoding="bgr8", is_bigendian=0,
                        step=width * 3)
            cam.header.stamp, cam.header.frame_id = stamp, "rclpy_camera"
            cam.data = bytes(((x * 3 + i * 7) % 256) for x in range(width * 3)) * height
            fl = Image(height=height, width=width, encoding="32FC2", is_bigendian=0,
                       step=width * 8, data=flow)
            fl.header = cam.header
            info = CameraInfo(width=width, height=height, distortion_model="plumb_bob")
            info.header = cam.header
            info.k = [width / 2.0, 0.0, (width - 1) / 2.0, 0.0, width / 2.0, (height - 1) / 2.0,
                      0.0, 0.0, 1.0]
            self.info.publish(info)
            self.flow.publish(fl)
            self.camera.publish(cam)
            key = stamp_key(stamp)
            sent.append(key)
            self.spin_until(lambda: key in self.got["odom"], wait)
            self.spin_for(period)
        self.spin_for(1.0)
        return sent

    def check_outputs(self, sent, width, height, depth_encoding, problems):
        encodings = {"segmentation": "mono8", "segmentation_color": "rgb8",
                     "depth": depth_encoding}
        for name, enc in encodings.items():
            for key, s in self.got[name].items():
                if key not in sent:
                    problems.append(f"{name}: stamp {key} was never sent")
                if (s["encoding"], s["width"], s["height"]) != (enc, width, height):
                    problems.append(f"{name}: {s['encoding']} {s['width']}x{s['height']}")
                if s["step"] != width * STEP_BYTES[enc] or s["bytes"] != s["step"] * height:
                    problems.append(f"{name}: step {s['step']}, {s['bytes']} bytes")
                if s["frame_id"] != "rclpy_camera":
                    problems.append(f"{name}: frame_id {s['frame_id']}")
        for name in ("pose", "odom"):
            if set(self.got[name]) != set(sent):
                problems.append(f"{name}: {len(self.got[name])} of {len(sent)} stamps")
            for s in self.got[name].values():
                if s["frame_id"] != "odom":
                    problems.append(f"{name}: frame_id {s['frame_id']}")
        for s in self.got["depth"].values():
            if depth_encoding == "16UC1":
                mm = struct.unpack("<%dH" % (width * height), bytes(s["data"]))
                if not any(mm):
                    problems.append("depth: 16UC1 all zero")
            s.pop("data")
        for name in encodings:
            for s in self.got[name].values():
                s.pop("data", None)

    def received(self):
        return {k: len(v) for k, v in self.got.items()}


def call(node, srv_type, name, request, timeout=10.0):
    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=timeout):
        raise RuntimeError(f"service {name} not available")
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise RuntimeError(f"service {name}: no answer in {timeout} s")
    return future.result()


def check_graph(node, problems):
    """`ros2 node list` / `ros2 node info` as rclpy's graph API answers them."""
    names = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
    if NODE not in names:
        problems.append(f"{NODE} not in the graph: {names}")
        return {}
    pubs = dict(node.get_publisher_names_and_types_by_node("scenefilter", "/"))
    subs = dict(node.get_subscriber_names_and_types_by_node("scenefilter", "/"))
    for table, want in ((pubs, PUBLISHERS), (subs, SUBSCRIPTIONS)):
        for topic, type_name in want.items():
            if table.get(topic) != [type_name]:
                problems.append(f"{topic}: {table.get(topic)} != [{type_name}]")
    return {"publishers": len(pubs), "subscriptions": len(subs)}


def param_value(v):
    return {ParameterType.PARAMETER_BOOL: v.bool_value,
            ParameterType.PARAMETER_INTEGER: v.integer_value,
            ParameterType.PARAMETER_DOUBLE: v.double_value,
            ParameterType.PARAMETER_STRING: v.string_value}.get(v.type)


def set_param(node, name, value):
    v = ParameterValue()
    if isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    else:
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    req = SetParameters.Request(parameters=[Parameter(name=name, value=v)])
    return call(node, SetParameters, f"{NODE}/set_parameters", req).results[0]


def check_parameters(peer, problems):
    """list/get/set/describe_parameters and /parameter_events, as `ros2 param` uses them."""
    node = peer.node
    listed = call(node, ListParameters, f"{NODE}/list_parameters", ListParameters.Request())
    names = list(listed.result.names)
    for want in ("weights", "sync_slop", "use_sim_time", "camera_topic"):
        if want not in names:
            problems.append(f"list_parameters: no {want}")
    got = call(node, GetParameters, f"{NODE}/get_parameters",
               GetParameters.Request(names=["sync_slop", "camera_topic"])).values
    if [param_value(v) for v in got] != [0.005, "/camera/image_raw"]:
        problems.append(f"get_parameters: {[param_value(v) for v in got]}")
    described = call(node, DescribeParameters, f"{NODE}/describe_parameters",
                     DescribeParameters.Request(names=["sync_slop", "weights"])).descriptors
    if [(d.name, d.type) for d in described] != [
            ("sync_slop", ParameterType.PARAMETER_DOUBLE),
            ("weights", ParameterType.PARAMETER_STRING)]:
        problems.append(f"describe_parameters: {[(d.name, d.type) for d in described]}")

    ok = set_param(node, "sync_slop", 0.01)
    if not ok.successful:
        problems.append(f"set sync_slop refused: {ok.reason}")

    def event_seen():
        return any(e.node == NODE and any(p.name == "sync_slop" and p.value.double_value == 0.01
                                          for p in e.changed_parameters) for e in peer.events)
    if not peer.spin_until(event_seen, 5):
        problems.append(f"/parameter_events: no change of sync_slop in {len(peer.events)} events")
    after = call(node, GetParameters, f"{NODE}/get_parameters",
                 GetParameters.Request(names=["sync_slop"])).values
    if param_value(after[0]) != 0.01:
        problems.append(f"sync_slop after set: {param_value(after[0])}")
    refused = set_param(node, "weights", "/tmp/other.bpk")
    if refused.successful or "read-only" not in refused.reason:
        problems.append(f"set weights: successful={refused.successful} `{refused.reason}`")
    wrong_type = set_param(node, "sync_slop", "fast")
    if wrong_type.successful:
        problems.append("set sync_slop to a string was accepted")
    return {"parameters": len(names), "events": len(peer.events),
            "weights_refused": refused.reason}


def diagnostic(peer, key):
    """The latest value of `key` in the node's /diagnostics."""
    for array in reversed(peer.diagnostics):
        for status in array.status:
            for kv in status.values:
                if kv.key == key:
                    return kv.value
    return None


def graph(frames, width, height, depth_encoding):
    rclpy.init()
    node = Node("rclpy_peer")
    peer = Peer(node)
    problems = []
    if not peer.spin_until(peer.matched, 60):
        return {"problems": ["no match with perception_node within 60 s"]}
    peer.spin_for(1.0)
    summary = {"graph": check_graph(node, problems)}
    summary.update(check_parameters(peer, problems))
    sent = peer.send_frames(frames, width, height)
    peer.check_outputs(sent, width, height, depth_encoding, problems)
    summary["received"] = peer.received()
    for name in IMAGES:
        if len(peer.got[name]) < len(sent) - 1:
            problems.append(f"{name}: {len(peer.got[name])} of {len(sent)}")

    # ~/reset: the next frame starts from a fresh state, counted in /diagnostics.
    before = diagnostic(peer, "resets.requested")
    peer.reset.publish(Empty())
    peer.spin_for(0.5)
    peer.send_frames(1, width, height, first=len(sent))
    peer.spin_until(lambda: diagnostic(peer, "resets.requested") == "1", 5)
    summary["resets_requested"] = [before, diagnostic(peer, "resets.requested")]
    if summary["resets_requested"] != [None, "1"]:
        problems.append(f"~/reset: resets.requested went {summary['resets_requested']}")
    summary["diagnostics"] = len(peer.diagnostics)
    if not peer.diagnostics:
        problems.append("no /diagnostics")
    summary["problems"] = problems
    return summary


def count(frames, width, height, depth_encoding):
    rclpy.init()
    peer = Peer(Node("rclpy_counter"))
    if not peer.spin_until(peer.matched, 60):
        return {"problems": ["no match with perception_node within 60 s"]}
    peer.spin_for(1.0)
    sent = peer.send_frames(frames, width, height)
    problems = []
    peer.check_outputs(sent, width, height, depth_encoding, problems)
    return {"size": f"{width}x{height}", "sent": len(sent), "received": peer.received(),
            "problems": problems}


def sim_time(first_ns, last_ns):
    """The node runs on /clock: its diagnostics are stamped in the bag's time."""
    rclpy.init()
    peer = Peer(Node("rclpy_clock"))
    problems = []
    peer.spin_until(lambda: len(peer.clocks) >= 10 and len(peer.diagnostics) >= 2, 60)
    clocks = [c.clock.sec * 10**9 + c.clock.nanosec for c in peer.clocks]
    stamps = [a.header.stamp.sec * 10**9 + a.header.stamp.nanosec for a in peer.diagnostics]
    if len(clocks) < 10:
        problems.append(f"{len(clocks)} /clock messages")
    if any(not first_ns <= c <= last_ns for c in clocks):
        problems.append(f"/clock outside the bag: {clocks[:3]}")
    late = [s for s in stamps[1:] if not first_ns <= s <= last_ns]
    if len(stamps) < 2 or late:
        problems.append(f"diagnostics stamps {stamps} not in the bag's {first_ns}..{last_ns}")
    return {"clocks": len(clocks), "diagnostics": len(stamps), "problems": problems}


def lifecycle(frames, width, height):
    """The walk of the design article, as `ros2 lifecycle set` takes it: each transition
    by the id listed for its label in ~/get_available_transitions; FRAMES frames sent in
    each state and what came back counted."""
    from lifecycle_msgs.msg import Transition, TransitionEvent
    from lifecycle_msgs.srv import (ChangeState, GetAvailableStates, GetAvailableTransitions,
                                    GetState)
    rclpy.init()
    node = Node("rclpy_lifecycle")
    peer = Peer(node)
    events = []
    node.create_subscription(TransitionEvent, f"{NODE}/transition_event", events.append, 10)
    problems = []

    def state():
        return call(node, GetState, f"{NODE}/get_state", GetState.Request(),
                    timeout=30).current_state.label

    def available():
        return [t.transition.label for t in call(
            node, GetAvailableTransitions, f"{NODE}/get_available_transitions",
            GetAvailableTransitions.Request()).available_transitions]

    def change(label):
        listed = call(node, GetAvailableTransitions, f"{NODE}/get_available_transitions",
                      GetAvailableTransitions.Request()).available_transitions
        ids = [t.transition.id for t in listed if t.transition.label == label]
        if not ids:
            problems.append(f"{label}: not available in {state()}")
            return False
        req = ChangeState.Request(transition=Transition(id=ids[0]))
        return call(node, ChangeState, f"{NODE}/change_state", req, timeout=60).success

    first = [0]

    def phase(name):
        peer.spin_for(1.5)
        active = name == "active"
        sent = peer.send_frames(frames, width, height, first=first[0], period=0.3,
                                wait=10 if active else 0)
        first[0] += frames
        got = {k: sum(1 for s in v if s in sent) for k, v in peer.got.items()}
        walk.append({"state": name, "available": available(),
                     "odom_publishers": node.count_publishers(f"{NODE}/odom"), "received": got})

    walk = []
    states = call(node, GetAvailableStates, f"{NODE}/get_available_states",
                  GetAvailableStates.Request()).available_states
    if state() != "unconfigured":
        problems.append(f"starts {state()}")
    phase("unconfigured")
    refused = call(node, ChangeState, f"{NODE}/change_state",
                   ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
    if refused.success:
        problems.append("activate from unconfigured was accepted")
    for label, goal in (("configure", "inactive"), ("activate", "active"),
                        ("deactivate", "inactive"), ("activate", "active"),
                        ("shutdown", "finalized")):
        if not change(label):
            problems.append(f"{label} failed")
        if state() != goal:
            problems.append(f"after {label}: {state()}, not {goal}")
        phase(goal)
    peer.spin_for(0.5)
    steps = [(e.start_state.label, e.goal_state.label) for e in events]
    want = [("unconfigured", "configuring"), ("configuring", "inactive"),
            ("inactive", "activating"), ("activating", "active"),
            ("active", "deactivating"), ("deactivating", "inactive"),
            ("inactive", "activating"), ("activating", "active"),
            ("active", "shuttingdown"), ("shuttingdown", "finalized")]
    if steps != want:
        problems.append(f"transition events {steps}")
    for w in walk:
        outputs = [w["received"][k] for k in ("segmentation", "depth", "pose", "odom")]
        if w["state"] == "active" and min(outputs) < frames - 1:
            problems.append(f"active: {w['received']}")
        if w["state"] != "active" and max(outputs) > 0:
            problems.append(f"{w['state']}: published {w['received']}")
    return {"walk": walk, "states": len(states), "events": len(events), "problems": problems}


def main():
    mode, args = sys.argv[1], sys.argv[2:]
    if mode in ("graph", "count"):
        frames, width, height = (int(a) for a in args[:3])
        summary = {"graph": graph, "count": count}[mode](frames, width, height, args[3])
    elif mode == "lifecycle":
        summary = lifecycle(*(int(a) for a in args[:3]))
    elif mode == "sim_time":
        summary = sim_time(int(args[0]), int(args[1]))
    else:
        raise SystemExit(f"unknown mode {mode}")
    print(json.dumps(summary))
    return 1 if summary["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())
