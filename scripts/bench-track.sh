#!/usr/bin/env bash
# Per-frame time of `dvo360 track` with the module breakdown, on rendered sequences:
# 512x256 with the fast configuration, 1920x960 with the default and the fast configurations.
# Prints a markdown table (milliseconds per frame, medians are not available per module: these are means over
# the run, from the --stats JSON). Usage: scripts/bench-track.sh [FRAMES] [MODEL_DIR] (defaults: 120, the default
# model).
set -euo pipefail
cd "$(dirname "$0")/.."
frames="${1:-120}"
model=()
[ -n "${2:-}" ] && model=(--model "$2")
bin=target/release/dvo360
py=.venv/bin/python
work="${TMPDIR:-/tmp}/dvo360-bench-track"
mkdir -p "$work"
[ -x "$bin" ] || cargo build --release -p dvo360-cli
for size in 512x256 1920x960; do
    if [ ! -f "$work/$size/groundtruth.tum" ] || [ "$(wc -l < "$work/$size/groundtruth.tum")" -ne "$frames" ]; then
        rm -rf "${work:?}/$size"
        "$bin" synth "$work/$size" --scene room --frames "$frames" --size "$size" --seed 31 > /dev/null
    fi
done
runs=("512x256 fast" "1920x960 default" "1920x960 fast")
for run in "${runs[@]}"; do
    read -r size config <<< "$run"
    "$bin" track "$work/$size/frames" --config "$config" "${model[@]}" --ba cpu --quiet \
        --gt "$work/$size/groundtruth.tum" --out "$work/$size-$config.tum" --stats "$work/$size-$config.json" \
        > /dev/null 2>&1
done
"$py" - "$work" "${runs[@]}" <<'PY'
import json, sys
work, runs = sys.argv[1], sys.argv[2:]
cols = ["encoder", "patchify", "correlation", "update", "ba", "bookkeeping", "read"]
print("| input | config | frames | " + " | ".join(cols) + " | total ms/frame | frames/s | max edges | ATE % of path |")
print("|" + "---|" * (len(cols) + 7))
for run in runs:
    size, config = run.split()
    s = json.load(open(f"{work}/{size}-{config}.json"))
    t = s["timing_ms_per_frame"]
    total = 1000.0 * s["wall_s"] / s["frames"]
    e = s["evaluation"]
    import numpy as np
    gt = np.loadtxt(f"{work}/{size}/groundtruth.tum")[:, 1:4]
    length = np.linalg.norm(np.diff(gt, axis=0), axis=1).sum()
    cells = " | ".join(f"{t[c]:.1f}" for c in cols)
    print(f"| {size} | {config} | {s['frames']} | {cells} | {total:.1f} | {s['frames_per_s']:.2f} | {s['max_edges']} "
          f"| {100 * e['ate']['rmse'] / length:.2f} |")
PY
