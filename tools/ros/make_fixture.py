#!/usr/bin/env python3
"""CDR and .msg reference fixtures for vservo-ros, from PyPI `rosbags` (an independent pure-Python
implementation of ROS 2's CDR and message definitions).

For every message type vservo-ros defines, writes its `ros2msg` definition as rosbags generates it
(`Typestore.generate_msgdef`) and a few sample messages with their CDR bytes
(`Typestore.serialize_cdr`, little-endian with the 4-byte encapsulation header). Samples are
generated from the field definitions with values that vary string and sequence lengths, so
alignment padding before 4- and 8-byte fields is exercised in every position; floats are dyadic
so that JSON carries them exactly. vision_msgs (not in rosbags' stores) is registered from its
4.1 .msg files (ros-perception/vision_msgs, branch ros2), comments removed.

Also records the paper camera's ROS calibration computed here from first principles (fx =
320 / tan(1.04 / 2), principal point at the pixel-centre convention 319.5, 239.5).

Usage: tools/ros/make_fixture.sh (creates tools/.venv-ros) or
       python tools/ros/make_fixture.py crates/ros/tests/fixtures/rosbags_cdr.json
"""

import json
from importlib.metadata import version
import math
import sys

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

VISION_MSGS = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nstring id\n"
    ),
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nDetection2D[] detections\n",
}

TYPES = [
    "builtin_interfaces/msg/Time",
    "builtin_interfaces/msg/Duration",
    "std_msgs/msg/Header",
    "std_msgs/msg/MultiArrayDimension",
    "std_msgs/msg/MultiArrayLayout",
    "std_msgs/msg/Float64MultiArray",
    "geometry_msgs/msg/Vector3",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovariance",
    "geometry_msgs/msg/Transform",
    "geometry_msgs/msg/TransformStamped",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "sensor_msgs/msg/RegionOfInterest",
    "sensor_msgs/msg/JointState",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "tf2_msgs/msg/TFMessage",
    "vision_msgs/msg/Point2D",
    "vision_msgs/msg/Pose2D",
    "vision_msgs/msg/BoundingBox2D",
    "vision_msgs/msg/ObjectHypothesis",
    "vision_msgs/msg/ObjectHypothesisWithPose",
    "vision_msgs/msg/Detection2D",
    "vision_msgs/msg/Detection2DArray",
    "trajectory_msgs/msg/JointTrajectoryPoint",
    "trajectory_msgs/msg/JointTrajectory",
]

INT_RANGES = {
    "uint8": (0, 255),
    "int8": (-128, 127),
    "uint16": (0, 65535),
    "int16": (-32768, 32767),
    "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1),
    "int64": (-(2**63), 2**63 - 1),
}
NP = {
    "uint8": np.uint8,
    "int8": np.int8,
    "uint16": np.uint16,
    "int16": np.int16,
    "uint32": np.uint32,
    "int32": np.int32,
    "uint64": np.uint64,
    "int64": np.int64,
    "float32": np.float32,
    "float64": np.float64,
    "bool": np.bool_,
}


def typestore():
    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


class Gen:
    """Deterministic values; `seed` shifts every counter so samples differ in lengths."""

    def __init__(self, seed):
        self.n = seed

    def tick(self):
        self.n += 1
        return self.n

    def base(self, typ):
        k = self.tick()
        if typ == "bool":
            return k % 2 == 1
        if typ == "string":
            return "abcdefghij"[: k % 7]
        if typ in ("float64", "float32"):
            return (k * 0.375 - 7.0) * (2.0 ** (k % 5 - 2))
        lo, hi = INT_RANGES[typ]
        if typ == "int32" and k % 3 == 0:
            return -(k * 1000003) % 2**31
        return lo + (k * 2654435761) % (hi - lo + 1) if k % 4 else hi

    def seq_len(self):
        return self.tick() % 4


def build(ts, typename, gen, zero):
    """A (rosbags message, JSON value) pair of `typename`."""
    cls = ts.types[typename]
    _, fields = ts.fielddefs[typename]
    args, value = {}, {}
    for name, (node, desc) in fields:
        if node == Nodetype.BASE:
            typ = desc[0]
            v = default(typ) if zero else gen.base(typ)
            args[name], value[name] = v, v
        elif node == Nodetype.NAME:
            args[name], value[name] = build(ts, desc, gen, zero)
        else:
            (sub_node, sub_desc), n = desc
            count = n if node == Nodetype.ARRAY else (0 if zero else gen.seq_len())
            if sub_node == Nodetype.BASE:
                typ = sub_desc[0]
                items = [default(typ) if zero else gen.base(typ) for _ in range(count)]
                value[name] = items
                args[name] = items if typ == "string" else np.array(items, dtype=NP[typ])
            else:
                pairs = [build(ts, sub_desc, gen, zero) for _ in range(count)]
                args[name] = [p[0] for p in pairs]
                value[name] = [p[1] for p in pairs]
    return cls(**args), value


def default(typ):
    if typ == "bool":
        return False
    if typ == "string":
        return ""
    if typ.startswith("float"):
        return 0.0
    return 0


def main(out):
    ts = typestore()
    humble = get_typestore(Stores.ROS2_HUMBLE)
    entries = []
    for typename in TYPES:
        definition, _ = ts.generate_msgdef(typename, ros_version=2)
        if not typename.startswith("vision_msgs/") and typename in humble.fielddefs:
            same = humble.fielddefs[typename] == ts.fielddefs[typename]
            assert same, f"{typename} differs between Humble and Jazzy"
        samples = []
        for seed, zero in [(0, True), (1, False), (5, False), (10, False)]:
            msg, value = build(ts, typename, Gen(seed), zero)
            cdr = bytes(ts.serialize_cdr(msg, typename))
            back = ts.deserialize_cdr(cdr, typename)
            assert bytes(ts.serialize_cdr(back, typename)) == cdr
            samples.append({"value": value, "cdr_hex": cdr.hex()})
        entries.append({"name": typename, "definition": definition, "samples": samples})
    f = 320.0 / math.tan(1.04 / 2.0)
    fixture = {
        "generator": "tools/ros/make_fixture.py",
        "rosbags_version": version("rosbags"),
        "store": "ros2_jazzy (+ vision_msgs 4.1)",
        "types": entries,
        "paper_camera_info": {
            "k": [f, 0.0, 319.5, 0.0, f, 239.5, 0.0, 0.0, 1.0],
            "p": [f, 0.0, 319.5, 0.0, 0.0, f, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0],
            "d": [0.0] * 5,
            "width": 640,
            "height": 480,
        },
    }
    with open(out, "w", encoding="utf-8") as fh:
        json.dump(fixture, fh, indent=1)
        fh.write("\n")
    print(f"wrote {out}: {len(entries)} types, {sum(len(e['samples']) for e in entries)} samples")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "crates/ros/tests/fixtures/rosbags_cdr.json")
