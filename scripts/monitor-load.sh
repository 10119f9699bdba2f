#!/usr/bin/env bash
# Does watching a fleet slow it? The same 16-agent MAGEC SIL run without a
# live view, with `hil-sim sil --monitor` and a Foxglove client subscribed
# to everything, and with a separate `hil-sim monitor` and a client,
# alternated ROUNDS times; prints one JSON line per run (speed-up, frames/s,
# one-way latency, the agents' CPU per simulated second and peak RSS).
# Usage: scripts/monitor-load.sh BIN_DIR [ROUNDS] > docs/results/monitor-load/runs.jsonl
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${1:?the directory of hil-sim and firmware-agent}"
rounds="${2:-2}"
python="$(scripts/python-env.sh | tail -1)"
scenario=(--strategy magec --agents 16 --duration 300 --attrition 150 --seed 0 --speedup 20)
summary() {
    "$python" -c '
import json, sys
mode = sys.argv[1]
d = json.load(sys.stdin)
a = [r for r in d["agents_report"] if r.get("cpu_per_sim_s") is not None]
print(json.dumps({
    "mode": mode,
    "speedup_achieved": round(d["speedup_achieved"], 2),
    "frames_per_s": round(d["frames_per_s"]),
    "latency_median_us": d["latency"]["median_us"],
    "latency_p99_us": d["latency"]["p99_us"],
    "agent_cpu_per_sim_s_mean": round(sum(r["cpu_per_sim_s"] for r in a) / len(a), 5),
    "agent_peak_rss_mb_max": round(max(r["peak_rss_bytes"] for r in a) / 1e6, 1),
    "avg_idleness_s": round(d["avg_idleness_s"], 2),
    "view_refused_frames": d["view_refused_frames"],
}))' "$1"
}
# A Foxglove client that subscribes and never finishes (no scene has 0 nodes).
client() {
    "$python" tests/python/watch_fleet.py "ws://127.0.0.1:$1" 0 0 "$2" > "$3" || true
}
for r in $(seq "$rounds"); do
    port=$((33000 + 100 * r))
    dir=$(mktemp -d)
    "$bin/hil-sim" sil "${scenario[@]}" --base-port "$port" --agent-bin "$bin/firmware-agent" --run-dir "$dir/a" --json | summary none
    client $((port + 60)) 40 "$dir/client-b.json" &
    "$bin/hil-sim" sil "${scenario[@]}" --base-port "$((port + 20))" --agent-bin "$bin/firmware-agent" --run-dir "$dir/b" --monitor "127.0.0.1:$((port + 60))" --json | summary sil-monitor+client
    wait
    ( while [ ! -f "$dir/c/agent-0.json" ]; do sleep 0.05; done
      "$bin/hil-sim" monitor --config "$dir/c/agent-0.json" --address "127.0.0.1:$((port + 70))" --duration-s 40 > "$dir/monitor-c.json" 2>/dev/null ) &
    client $((port + 70)) 40 "$dir/client-c.json" &
    "$bin/hil-sim" sil "${scenario[@]}" --base-port "$((port + 40))" --agent-bin "$bin/firmware-agent" --run-dir "$dir/c" --json | summary hil-sim-monitor+client
    wait
    for f in client-b client-c; do
        "$python" -c 'import json,sys; d=json.load(open(sys.argv[1])); print(json.dumps({"client": sys.argv[2], "scenes": d["scenes"], "robots_docs": d["robots_docs"], "events": len(d["events"])}))' "$dir/$f.json" "$f"
    done
    rm -rf "$dir"
done
