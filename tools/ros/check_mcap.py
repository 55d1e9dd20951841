#!/usr/bin/env python3
"""Reads a vservo ROS 2 bag (MCAP) with PyPI `mcap` + `mcap-ros2-support`, an implementation
independent of vservo's, and checks that every message decodes to what was published.

The manifest (JSON, written by the Rust test `crates/ros/tests/mcap_python.rs`) lists, in write
order, every message's topic, type, log time (ns) and field values; integer arrays longer than 64
elements (image data) are replaced on both sides by {"len": n, "fnv1a64": hex}. The script also
checks the ROS 2 profile: header profile `ros2`, schema encoding `ros2msg`, message encoding
`cdr`, schema names `pkg/msg/Name`.

Usage: python tools/ros/check_mcap.py FILE.mcap MANIFEST.json
Exit status 0 when every message matches; 1 with the first mismatches listed otherwise.
"""

import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def fnv1a64(data):
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def plain(value):
    """A decoded ROS message as JSON-like values, long integer arrays reduced."""
    if hasattr(value, "__slots__"):
        return {k: plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, (bytes, bytearray, memoryview)):
        value = list(bytes(value))
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        items = [plain(v) for v in value]
        if len(items) > 64 and all(isinstance(v, int) and not isinstance(v, bool) for v in items):
            return {"len": len(items), "fnv1a64": fnv1a64(items)}
        return items
    return value


def same(a, b, path, errors):
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            errors.append(f"{path}: fields {sorted(a)} vs {sorted(b)}")
            return
        for k in a:
            same(a[k], b[k], f"{path}.{k}", errors)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            errors.append(f"{path}: {len(a)} vs {len(b)} elements")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{path}[{i}]", errors)
    elif isinstance(a, bool) or isinstance(b, bool):
        if bool(a) != bool(b) or not isinstance(a, (bool, int)) or not isinstance(b, (bool, int)):
            errors.append(f"{path}: {a!r} vs {b!r}")
    elif isinstance(a, float) or isinstance(b, float):
        fa, fb = float(a), float(b)
        if not (fa == fb or (math.isnan(fa) and math.isnan(fb))):
            errors.append(f"{path}: {a!r} vs {b!r}")
    elif a != b:
        errors.append(f"{path}: {a!r} vs {b!r}")


def main(path, manifest_path):
    with open(manifest_path, encoding="utf-8") as fh:
        manifest = json.load(fh)
    expected = manifest["messages"]
    errors = []
    got = 0
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != "ros2":
            errors.append(f"header profile {header.profile!r}, expected 'ros2'")
        summary = reader.get_summary()
        for schema in summary.schemas.values():
            if schema.encoding != "ros2msg" or "/msg/" not in schema.name:
                errors.append(f"schema {schema.name!r} has encoding {schema.encoding!r}")
        for channel in summary.channels.values():
            if channel.message_encoding != "cdr":
                errors.append(f"channel {channel.topic} has encoding {channel.message_encoding!r}")
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            if got >= len(expected):
                errors.append(f"message {got} on {channel.topic} is not in the manifest")
                got += 1
                continue
            e = expected[got]
            where = f"message {got} ({channel.topic} at {message.log_time} ns)"
            if (channel.topic, schema.name, message.log_time) != (e["topic"], e["type"], e["log_time"]):
                errors.append(
                    f"{where}: expected {e['topic']} {e['type']} at {e['log_time']} ns, "
                    f"got {schema.name}"
                )
            same(plain(decoded), e["value"], where, errors)
            got += 1
    if got != len(expected):
        errors.append(f"{got} messages in the file, {len(expected)} in the manifest")
    if errors:
        print(f"{path}: {len(errors)} mismatches", file=sys.stderr)
        for err in errors[:20]:
            print("  " + err, file=sys.stderr)
        return 1
    topics = sorted({m["topic"] for m in expected})
    print(f"{path}: all {got} messages on {len(topics)} topics decode to what was published")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
