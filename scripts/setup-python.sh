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

# The Python bindings, `import dvo360_rs`: maturin builds them in the workspace's target/ (release profile, so the
# dependencies are those of the CLI's release build) and the wheel is installed into .venv. Skipped while the Rust
# sources, the manifests and the Python package are unchanged since the last install and the module imports.
bindings_stamp="$venv/.dvo360_rs.sha256"
bindings_want=$(find Cargo.toml Cargo.lock crates shaders -type f \
    \( -name '*.rs' -o -name '*.toml' -o -name '*.lock' -o -name '*.wgsl' -o -name '*.py' -o -name '*.pyi' \
       -o -name 'py.typed' \) -not -path '*/tests/*' -not -path '*/benches/*' -print0 \
  | LC_ALL=C sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)
if [ "$(cat "$bindings_stamp" 2>/dev/null)" = "$bindings_want" ] && "$venv/bin/python" -c "import dvo360_rs" 2>/dev/null; then
  echo "setup-python: dvo360_rs is up to date"
else
  echo "setup-python: building the Python bindings (dvo360_rs) with maturin"
  rm -f target/wheels/dvo360_rs-*.whl
  VIRTUAL_ENV="$PWD/$venv" "$venv/bin/maturin" build --release --quiet -m crates/dvo360-py/Cargo.toml \
    -o target/wheels --auditwheel skip --compatibility linux
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps --force-reinstall \
    target/wheels/dvo360_rs-*.whl
  echo "$bindings_want" > "$bindings_stamp"
fi
