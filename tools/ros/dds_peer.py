#!/usr/bin/env python3
"""A real DDS peer for vservo-ros: Eclipse Cyclone DDS (PyPI `cyclonedds`, the DDS that ROS 2
ships by default; its wheel bundles the C library), speaking ROS 2's DDS mapping by hand.

It publishes `rt/joint_states` (sensor_msgs/JointState, reliable) and `rt/camera/hand/image_raw`
(sensor_msgs/Image, 640x480 rgb8, about 0.9 MB, so DDS fragments every sample; best effort) with
values fixed by a formula of the index, and subscribes to `rt/forward_velocity_controller/commands`
(std_msgs/Float64MultiArray, reliable), checking every received command field by field against
the formula the Rust side publishes. Encoding: plain CDR (XCDR1), as rmw_cyclonedds uses.

The formulas (the Rust test `crates/ros/tests/dds_interop.rs` uses the same):
  joint state i: stamp (i, 1000 i), frame "peer", names joint_1..6,
                 position[j] = i * 0.001 + j * 0.25, velocity[j] = -j * 0.5, effort empty
  image i:       stamp (i, 0), frame "peer_camera", data[k] = (7 k + i) mod 256
  command i:     data[j] = i + 0.5 j (6 values), empty layout

Prints one JSON line on stdout: {"commands": n_received, "command_errors": [...],
"joint_states_sent": n, "images_sent": m}. Exit status 0 if every command in 0..N arrived once
and equal, 1 otherwise.

Usage: python tools/ros/dds_peer.py --domain 42 --count 300 --images 20
"""

import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time_
    frame_id: str


@dataclass
class JointState_(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header_
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Image_(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header_
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class MultiArrayDimension_(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str
    size: uint32
    stride: uint32


@dataclass
class MultiArrayLayout_(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: sequence[MultiArrayDimension_]
    data_offset: uint32


@dataclass
class Float64MultiArray_(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout_
    data: sequence[float64]


def qos(reliable, depth):
    r = Policy.Reliability.Reliable(duration(seconds=1)) if reliable else Policy.Reliability.BestEffort
    return Qos(
        r,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def joint_state(i):
    return JointState_(
        header=Header_(stamp=Time_(sec=i, nanosec=1000 * i), frame_id="peer"),
        name=[f"joint_{j + 1}" for j in range(6)],
        position=[i * 0.001 + j * 0.25 for j in range(6)],
        velocity=[-j * 0.5 for j in range(6)],
        effort=[],
    )


def image(i, w=640, h=480):
    k = np.arange(w * h * 3, dtype=np.int64)
    data = ((7 * k + i) % 256).astype(np.uint8)
    return Image_(
        header=Header_(stamp=Time_(sec=i, nanosec=0), frame_id="peer_camera"),
        height=h,
        width=w,
        encoding="rgb8",
        is_bigendian=0,
        step=3 * w,
        data=data.tobytes(),
    )


def wait_matched(writer, reader, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        w = writer.get_publication_matched_status().current_count
        r = reader.get_subscription_matched_status().current_count
        if w > 0 and r > 0:
            return True
        time.sleep(0.05)
    return False


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, default=42)
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args()

    dp = DomainParticipant(a.domain)
    depth = max(a.count, 10)
    js_w = DataWriter(dp, Topic(dp, "rt/joint_states", JointState_), qos=qos(True, depth))
    img_w = DataWriter(dp, Topic(dp, "rt/camera/hand/image_raw", Image_), qos=qos(False, 2))
    cmd_r = DataReader(
        dp, Topic(dp, "rt/forward_velocity_controller/commands", Float64MultiArray_), qos=qos(True, depth)
    )
    if not wait_matched(js_w, cmd_r, a.timeout):
        print(json.dumps({"error": "no vservo peer matched within the timeout"}))
        return 1
    # Let the image reader match too (same participant on the other side).
    time.sleep(0.5)

    received = {}
    errors = []

    def drain():
        for s in cmd_r.take(N=1000):
            if not isinstance(s, Float64MultiArray_):
                continue
            i = int(round(s.data[0])) if len(s.data) else -1
            expected = [i + 0.5 * j for j in range(6)]
            if list(s.data) != expected or len(s.layout.dim) != 0 or s.layout.data_offset != 0:
                errors.append(f"command {i}: {list(s.data)} layout {s.layout}")
            if i in received:
                errors.append(f"command {i} received twice")
            received[i] = True

    sent_images = 0
    every = max(1, a.count // max(1, a.images))
    for i in range(a.count):
        js_w.write(joint_state(i))
        if i % every == 0 and sent_images < a.images:
            img_w.write(image(i))
            sent_images += 1
        drain()
        time.sleep(0.004)
    end = time.monotonic() + a.timeout
    while len(received) < a.count and time.monotonic() < end:
        drain()
        time.sleep(0.02)
    js_w.wait_for_acks(duration(seconds=5))
    missing = [i for i in range(a.count) if i not in received]
    if missing:
        errors.append(f"{len(missing)} commands missing, first {missing[:5]}")
    print(
        json.dumps(
            {
                "commands": len(received),
                "command_errors": errors[:20],
                "joint_states_sent": a.count,
                "images_sent": sent_images,
            }
        ),
        flush=True,
    )
    # Stay a moment so the last reliable samples are acknowledged before the participant leaves.
    time.sleep(1.0)
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
