#!/usr/bin/env bash
# The Python environment of the independent-reader tests
# (tests/tests/foxglove.rs): the `mcap` package (the MCAP project's own
# reader), `websockets` (a Foxglove WebSocket client) and `protobuf` (to
# decode the scene with the schema the server advertises). Pinned versions
# (tests/python/requirements.txt), in a virtual environment outside the
# clone. Prints the environment's python on its last line. Idempotent: a
# second call with the same requirements installs nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
env_dir="${MAGEC_PYTHON_ENV:-$HOME/.cache/magec-rs/python}"
# One set-up at a time (test binaries run in parallel): the others wait.
mkdir -p "$(dirname "$env_dir")"
exec 9>"$env_dir.lock"
flock 9
req=tests/python/requirements.txt
python="${PYTHON:-python3}"
command -v "$python" >/dev/null || { echo "python-env.sh: $python not found (CPython 3.9 or later is needed)" >&2; exit 1; }
if [ ! -x "$env_dir/bin/python" ]; then
    "$python" -m venv "$env_dir" >&2
fi
stamp="$env_dir/.requirements"
if ! cmp -s "$req" "$stamp"; then
    "$env_dir/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
    cp "$req" "$stamp"
fi
echo "$env_dir/bin/python"
