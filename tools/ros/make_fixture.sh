#!/usr/bin/env bash
# Build the light venv tools/.venv-ros (rosbags, mcap, mcap-ros2-support, cyclonedds) and write the
# CDR / .msg parity fixture crates/ros/tests/fixtures/rosbags_cdr.json from rosbags.
# Usage: bash tools/ros/make_fixture.sh
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="${VSERVO_ROS_VENV:-$REPO/tools/.venv-ros}"
PY="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet -r "$HERE/requirements.txt"

cd "$REPO"
"$VENV/bin/python" "$HERE/make_fixture.py" crates/ros/tests/fixtures/rosbags_cdr.json
