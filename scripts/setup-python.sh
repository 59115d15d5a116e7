#!/usr/bin/env bash
# Creates the project's Python environment at .venv from requirements.txt and links the onnxruntime shared library
# that the onnxruntime wheel ships to a fixed path, .venv/ort/libonnxruntime.so, which the Rust side finds through
# ORT_DYLIB_PATH (set for cargo in .cargo/config.toml and for make in the Makefile). Idempotent: the install is
# skipped while requirements.txt is unchanged since the last successful run.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv
stamp="$venv/.requirements.sha256"
want=$(sha256sum requirements.txt | cut -d' ' -f1)

if [ ! -x "$venv/bin/python" ]; then
  echo "setup-python: creating $venv"
  python3 -m venv "$venv"
fi

if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup-python: installing requirements.txt into $venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements.txt
  echo "$want" > "$stamp"
else
  echo "setup-python: $venv is up to date"
fi

lib=$("$venv/bin/python" - <<'PY'
import glob, os, onnxruntime
capi = os.path.join(os.path.dirname(onnxruntime.__file__), "capi")
libs = sorted(glob.glob(os.path.join(capi, "libonnxruntime.so*")), key=len, reverse=True)
if not libs:
    raise SystemExit(f"no libonnxruntime.so* inside {capi}")
print(libs[0])
PY
)
mkdir -p "$venv/ort"
ln -sfn "$lib" "$venv/ort/libonnxruntime.so"
echo "setup-python: onnxruntime library $lib"
