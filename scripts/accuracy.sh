#!/usr/bin/env bash
# Accuracy of `dvo360 track` on rendered sequences that no test uses (seeds 101-106): every scene with the easy
# and the hard motion, 512x256, 200 frames, the given model (default: the shipped default) and configuration.
# Prints a markdown table. Usage: scripts/accuracy.sh [CONFIG] [MODEL_DIR] (defaults: fast, the default model);
# CONFIG is a preset or a TOML file, as `dvo360 track --config` takes it.
set -euo pipefail
cd "$(dirname "$0")/.."
config="${1:-fast}"
tag="$(basename "$config")"
model=()
[ -n "${2:-}" ] && model=(--model "$2")
bin=target/release/dvo360
work="${TMPDIR:-/tmp}/dvo360-accuracy"
mkdir -p "$work"
[ -x "$bin" ] || cargo build --release -p dvo360-cli
echo "| scene | motion | seed | frames posed | path [m] | ATE rmse [m] | ATE % of path | RPE [m/frame] | RPE [deg/frame] |"
echo "|---|---|---|---|---|---|---|---|---|"
seed=101
for scene in room street forest; do
    for motion in easy hard; do
        seq="$work/$scene-$motion-$seed"
        [ -f "$seq/groundtruth.tum" ] || "$bin" synth "$seq" --scene "$scene" --motion "$motion" --frames 200 \
            --size 512x256 --seed "$seed" > /dev/null
        "$bin" track "$seq/frames" --config "$config" "${model[@]}" --ba cpu --quiet --gt "$seq/groundtruth.tum" \
            --out "$seq/est-$tag.tum" --stats "$seq/stats-$tag.json" > /dev/null 2>&1 || true
        .venv/bin/python - "$seq" "$tag" "$scene" "$motion" "$seed" <<'PY'
import json, sys
import numpy as np
seq, config, scene, motion, seed = sys.argv[1:]
gt = np.loadtxt(f"{seq}/groundtruth.tum")
length = np.linalg.norm(np.diff(gt[:, 1:4], axis=0), axis=1).sum()
try:
    s = json.load(open(f"{seq}/stats-{config}.json"))
    est = np.loadtxt(f"{seq}/est-{config}.tum", ndmin=2)
    e = s["evaluation"]
    print(f"| {scene} | {motion} | {seed} | {len(est)}/{len(gt)} | {length:.2f} | {e['ate']['rmse']:.3f} "
          f"| {100 * e['ate']['rmse'] / length:.2f} | {e['rpe']['translation']['rmse']:.4f} "
          f"| {e['rpe']['rotation_deg']['rmse']:.3f} |")
except (OSError, KeyError, TypeError):
    print(f"| {scene} | {motion} | {seed} | failed | {length:.2f} | | | | |")
PY
        seed=$((seed + 1))
    done
done
