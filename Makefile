# dvo360: `make demo` runs the main job, `make test` runs every test. Both do all set-up first.
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

VENV := .venv
PY := $(VENV)/bin/python
# The Rust side loads onnxruntime from the wheel installed in .venv (see scripts/setup-python.sh).
export ORT_DYLIB_PATH ?= $(CURDIR)/$(VENV)/ort/libonnxruntime.so
# Names that must never appear in dvo360-core's dependency tree: it stays free of GPU, Python, CLI and
# runtime-loading crates.
CORE_DENIED := wgpu|naga|pyo3|clap|anyhow|ort|ffmpeg|image|criterion

.PHONY: help setup setup-system setup-python build demo test lint test-rust test-python check-layers bench clean

help:
	@echo "make demo   - set up, then run the main job on the built-in example"
	@echo "make test   - set up, then run every check and test"
	@echo "make bench  - run the criterion benchmarks"

setup: setup-system setup-python

setup-system:
	@bash scripts/setup-system.sh

setup-python: setup-system
	@bash scripts/setup-python.sh

build: setup
	cargo build --release -p dvo360-cli

demo: build
	@./target/release/dvo360 info
	@echo
	@echo "make demo: tracking (dvo360 track) is not available yet; this installation can only report its" >&2
	@echo "runtime with 'dvo360 info'." >&2
	@exit 1

lint: setup
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings

check-layers:
	@if cargo tree -p dvo360-core -e normal --prefix none | grep -E "^($(CORE_DENIED)) " ; then \
		echo "dvo360-core must not depend on the crates above" >&2; exit 1; \
	else echo "check-layers: dvo360-core is free of $(CORE_DENIED)"; fi

test-rust: setup
	cargo test --workspace --locked
	DVO360_BENCH_SMOKE=1 cargo test -p dvo360-benches --benches --locked

test-python: setup build
	$(PY) -m pytest -q tests/python

test: lint check-layers test-rust test-python

bench: setup
	cargo bench -p dvo360-benches

clean:
	cargo clean
