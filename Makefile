# dvo360: `make demo` runs the main job, `make test` runs every test. Both do all set-up first.
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

VENV := .venv
PY := $(VENV)/bin/python
# The Rust side loads onnxruntime from the wheel installed in .venv (see scripts/setup-python.sh).
export ORT_DYLIB_PATH ?= $(CURDIR)/$(VENV)/ort/libonnxruntime.so
# Names that must never appear in the dependency trees of dvo360-core and of dvo360-synth (the renderer on top
# of it): they stay free of GPU, Python, CLI and runtime-loading crates.
CORE_DENIED := wgpu|naga|pyo3|clap|anyhow|ort|ffmpeg|image|criterion
LAYERED_CRATES := dvo360-core dvo360-synth

.PHONY: help setup setup-system setup-python build demo test lint lint-python test-rust test-python check-layers bench train \
	train-again clean

help:
	@echo "make demo   - set up, then run the main job on the built-in example"
	@echo "make test   - set up, then run every check and test"
	@echo "make bench  - run the criterion benchmarks"
	@echo "make train  - continue training the learned model for TRAIN_MINUTES (default 60), then export it"
	@echo "make train-again - train the shipped model's every stage again from random weights (resumable)"

setup: setup-system setup-python

setup-system:
	@bash scripts/setup-system.sh

setup-python: setup-system
	@bash scripts/setup-python.sh

build: setup
	cargo build --release -p dvo360-cli

# The built-in example: a rendered 200-frame walk through the room scene (512x256, easy motion, seed 7), tracked
# with the default model and the fast configuration, then evaluated against its ground truth.
DEMO_OUT := demo-out
DEMO_SEQ := $(DEMO_OUT)/sequence

demo: build
	@mkdir -p $(DEMO_OUT)
	./target/release/dvo360 synth $(DEMO_SEQ) --scene room --motion easy --frames 200 --size 512x256 --seed 7
	./target/release/dvo360 track $(DEMO_SEQ)/frames --config fast --gt $(DEMO_SEQ)/groundtruth.tum \
		--out $(DEMO_OUT)/trajectory.tum --plot $(DEMO_OUT)/trajectory.png --stats $(DEMO_OUT)/stats.json \
		--ply $(DEMO_OUT)/points.ply
	./target/release/dvo360 eval $(DEMO_SEQ)/groundtruth.tum $(DEMO_OUT)/trajectory.tum
	@echo "demo: trajectory, plot, points and statistics are in $(DEMO_OUT)/"

# Training of the learned model (export/train/README.md): continues the committed run of its last stage for
# TRAIN_MINUTES of wall time (checkpointing every 8 minutes), then exports it to models/$(TRAIN_NAME) with its
# model card and its 8-bit graphs. The stages before it (export/runs/das128, graph; das128m, matching; das128g,
# das128h and das128i, graph on 7- to 11-frame clips of the first world) are in the card.
TRAIN_NAME := das128
TRAIN_RUN := export/runs/das128o
TRAIN_MINUTES ?= 60
TRAIN_DEVICE ?= cpu
TRAIN_ARGS := --init-from export/runs/das128i/checkpoint.pt --steps 2000 --dim 128 --stage graph --patches 32 \
	--frames 11 --init-frames 7 --update-steps 7 --structure-only 0 --lr 5e-5 --world broad --fast-share 0.4 --seed 9

train: setup
	$(PY) -m export.train --out $(TRAIN_RUN) $(TRAIN_ARGS) --device $(TRAIN_DEVICE) --checkpoint-minutes 8 \
		--max-minutes $(TRAIN_MINUTES)
	$(PY) -m export.train.export $(TRAIN_RUN) models/$(TRAIN_NAME)
	$(PY) -m export.quantize models/$(TRAIN_NAME)

# The shipped model's training again from random weights: every stage of $(TRAIN_RUN)'s chain, each with its own
# settings up to the step it reached, under TRAIN_AGAIN, then exported to $(TRAIN_AGAIN)/model. Resumable: each
# call trains for at most TRAIN_MINUTES (the whole chain took 7.4 h on the 2-core CPU).
TRAIN_AGAIN ?= train-again

train-again: setup
	$(PY) -m export.train.reproduce $(TRAIN_RUN) $(TRAIN_AGAIN) --device $(TRAIN_DEVICE) --checkpoint-minutes 8 \
		--max-minutes $(TRAIN_MINUTES)

lint: setup
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings

# ruff with the settings of export/pyproject.toml: lint and format check of the Python code.
RUFF := $(VENV)/bin/ruff --config export/pyproject.toml
PY_SOURCES := export tests/python crates/dvo360-py/python

lint-python: setup-python
	$(RUFF) check $(PY_SOURCES)
	$(RUFF) format --check $(PY_SOURCES)

check-layers:
	@for crate in $(LAYERED_CRATES); do \
		deps=$$(cargo tree -p $$crate -e normal --prefix none) || exit 1; \
		if grep -E "^($(CORE_DENIED)) " <<< "$$deps"; then \
			echo "check-layers: $$crate must not depend on the crates above" >&2; exit 1; \
		fi; \
		echo "check-layers: $$crate is free of $(CORE_DENIED)"; \
	done

# The benchmarks' smoke run names --workspace so that they build with the workspace's feature set and reuse the
# test build before it (with -p dvo360-benches every dependency was compiled a second time).
test-rust: setup
	cargo test --workspace --locked
	DVO360_BENCH_SMOKE=1 cargo test --workspace --benches --locked

test-python: setup build
	$(PY) -m pytest -q --durations=10 tests/python

test: lint lint-python check-layers test-rust test-python

bench: setup
	cargo bench -p dvo360-benches

clean:
	cargo clean
