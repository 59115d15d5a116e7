#!/usr/bin/env bash
# Per-frame time, module breakdown and peak memory of `dvo360 track` on rendered sequences (room scene, seed 31),
# both shipped models, `--ba cpu`. Prints one markdown table: each cell is the median over RUNS runs of the same
# case (per column: frames/s, milliseconds per frame of each module from --stats, peak resident memory from
# --stats, which reads the kernel's VmHWM; the feature buffer's bytes; ATE as % of the path length).
#
# Usage: scripts/bench-track.sh [FRAMES] (default 60). Settings from the environment:
#   RUNS    runs per case (default 3)
#   MODELS  model folders (default "models/das128 models/classic")
#   CASES   "SIZE:CONFIG" pairs (default "512x256:fast 512x256:default 1024x512:default 1920x960:default")
#   SET     extra `--set FIELD=VALUE` overrides for every run, e.g. SET="feature_precision=f32"
#   BIN     the dvo360 binary (default target/release/dvo360, built if missing)
set -euo pipefail
cd "$(dirname "$0")/.."
frames="${1:-60}"
runs="${RUNS:-3}"
read -r -a models <<< "${MODELS:-models/das128 models/classic}"
read -r -a cases <<< "${CASES:-512x256:fast 512x256:default 1024x512:default 1920x960:default}"
read -r -a sets <<< "${SET:-}"
bin="${BIN:-target/release/dvo360}"
py=.venv/bin/python
work="${TMPDIR:-/tmp}/dvo360-bench-track"
mkdir -p "$work"
[ -x "$bin" ] || cargo build --release -p dvo360-cli
overrides=()
for s in "${sets[@]}"; do overrides+=(--set "$s"); done
out="$work/run-$$"
rm -rf "$out"
mkdir -p "$out"
for case in "${cases[@]}"; do
    size="${case%%:*}"
    seq="$work/$size-$frames"
    if [ ! -f "$seq/groundtruth.tum" ]; then
        rm -rf "${seq:?}"
        "$bin" synth "$seq" --scene room --frames "$frames" --size "$size" --seed 31 > /dev/null
    fi
done
for model in "${models[@]}"; do
    for case in "${cases[@]}"; do
        size="${case%%:*}"
        config="${case#*:}"
        seq="$work/$size-$frames"
        for run in $(seq 1 "$runs"); do
            name="$(basename "$model")-$size-$config-$run"
            "$bin" track "$seq/frames" --max-size none --config "$config" --model "$model" "${overrides[@]}" --ba cpu --quiet \
                --gt "$seq/groundtruth.tum" --out "$out/$name.tum" --stats "$out/$name.json" > /dev/null 2>&1
        done
    done
done
"$py" - "$work" "$out" "$frames" "$runs" "${#models[@]}" "${models[@]}" "${cases[@]}" <<'PY'
import json, statistics, sys
import numpy as np

work, out, frames, runs, n_models = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
models = sys.argv[6:6 + n_models]
cases = sys.argv[6 + n_models:]
cols = ["encoder", "patchify", "correlation", "update", "ba", "bookkeeping", "read"]
print(f"| model | input | config | frames/s | total ms/frame | " + " | ".join(cols)
      + " | peak RSS [GB] | feature buffer [GB] | max edges | ATE % of path |")
print("|" + "---|" * (len(cols) + 9))
med = statistics.median
for model in models:
    name = model.rstrip("/").split("/")[-1]
    for case in cases:
        size, config = case.split(":")
        stats = [json.load(open(f"{out}/{name}-{size}-{config}-{r}.json")) for r in range(1, runs + 1)]
        gt = np.loadtxt(f"{work}/{size}-{frames}/groundtruth.tum")[:, 1:4]
        length = np.linalg.norm(np.diff(gt, axis=0), axis=1).sum()
        t = {c: med(s["timing_ms_per_frame"].get(c, 0.0) for s in stats) for c in cols}
        total = med(1000.0 * s["wall_s"] / s["frames"] for s in stats)
        fps = med(s["frames_per_s"] for s in stats)
        rss = med((s.get("peak_memory_bytes") or 0) / 1e9 for s in stats)
        buf = med(s["feature_buffer_bytes"] / 1e9 for s in stats)
        edges = med(s["max_edges"] for s in stats)
        ate = med(100 * s["evaluation"]["ate"]["rmse"] / length for s in stats)
        cells = " | ".join(f"{t[c]:.1f}" for c in cols)
        print(f"| {name} | {size} | {config} | {fps:.2f} | {total:.1f} | {cells} | {rss:.2f} | {buf:.2f} "
              f"| {edges:.0f} | {ate:.2f} |")
PY
