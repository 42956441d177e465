# cpdyn: one command to set up, one to test. See README.md.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
export PATH := $(CURDIR)/$(BIN):$(PATH)

.PHONY: setup test repro bench sample clean-reports

## setup: create .venv, install pinned requirements and cpdyn, fetch the bundled sample (offline)
setup:
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements.txt
	$(BIN)/python -m pip install -q --no-deps -e .
	$(BIN)/dvc pull --quiet data.dvc
	@echo "cpdyn is set up: run 'source $(BIN)/activate' then 'dvc repro', or 'make repro'"

## test: the test suite (unit tests and one end-to-end dvc repro on a tiny profile)
test:
	$(BIN)/python -m pytest -q

repro:
	dvc repro

## bench: print generator, import and segmentation throughput
bench:
	$(BIN)/python benchmarks/bench_capture_path.py
