#!/usr/bin/env bash
# GPU check for a machine with a real GPU (run from the repository root): the dvo360-gpu tests, then the
# GPU-vs-CPU bundle-adjustment benches, printed as one table. Needs a Rust toolchain and the Vulkan loader;
# where the loader is missing, unpack libvulkan1 first (see the device notes). Takes a few minutes.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! ldconfig -p | grep -q libvulkan.so.1; then
  echo "gpu-device-check: no Vulkan loader (libvulkan.so.1) on this machine" >&2
  exit 1
fi
for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/share/vulkan/icd.d/nvidia_icd.json; do
  if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$icd" ]; then export VK_DRIVER_FILES="$icd"; fi
done

cargo test --release -p dvo360-gpu -- --nocapture 2>&1 | grep -E "GPU tests on|SKIPPED|test result|FAILED|panicked"
cargo bench -p dvo360-benches --bench ba_gpu -- --noplot 2>&1 | tee /tmp/dvo360-ba-gpu.txt \
  | grep -E "^adapter|time:|^ba_" || true

echo
echo "| bench | edges | median |"
echo "|---|---|---|"
awk '/^ba_/ { name = $1 } /time:/ { sub(/.*\[/, ""); split($0, t, " "); print "| " name " | | " t[3] " " t[4] " |" }' \
  /tmp/dvo360-ba-gpu.txt
