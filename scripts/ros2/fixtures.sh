#!/usr/bin/env bash
# Regenerates firmware_agent/tests/fixtures/ros2_jazzy.json: the independent
# type hashes and CDR bytes the ROS 2 bridge is checked against
# (firmware_agent/tests/ros2_wire.rs). Installs the pinned rosbags into a
# throwaway virtual environment (nothing on the machine is changed), runs
# scripts/ros2/oracle.py and writes the fixture. The Rust test reads the
# committed file, so running this is only needed when the bridge's types
# change.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${ROS2_ORACLE_VENV:-$(mktemp -d)/venv}"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet "rosbags==0.11.9" "xxhash==3.5.0"
"$venv/bin/python" "$here/oracle.py" > "$root/firmware_agent/tests/fixtures/ros2_jazzy.json.new"
mv "$root/firmware_agent/tests/fixtures/ros2_jazzy.json.new" "$root/firmware_agent/tests/fixtures/ros2_jazzy.json"
echo "wrote firmware_agent/tests/fixtures/ros2_jazzy.json"
