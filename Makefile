# cpdyn: one command to set up, one to test. See README.md.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
export PATH := $(CURDIR)/$(BIN):$(PATH)

.PHONY: setup browser test test-fast lint repro verify-data bench sample clean-reports

## setup: create .venv, install pinned requirements and cpdyn, fetch the bundled sample (offline), build the LSTM's C cell
setup:
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements.txt
	$(BIN)/python -m pip install -q --no-deps -e .
	$(BIN)/dvc pull --quiet data.dvc
	$(BIN)/python -m cpdyn.report.plots_html .dvc/plots/offline.html
	$(BIN)/python -m cpdyn.dynamics.lstm_kernel
	@echo "cpdyn is set up: run 'source $(BIN)/activate' then 'dvc repro', or 'make repro'"

## browser: Debian's headless Chromium, for the test that opens every report page (needs root or sudo)
browser:
	command -v chromium >/dev/null || (apt-get update -qq && apt-get install -y -qq chromium) || (sudo apt-get update -qq && sudo apt-get install -y -qq chromium)

## test: the whole test suite (unit tests and the end-to-end dvc repro on a tiny profile) in two pytest-xdist
## workers, one test file each at a time, the end-to-end files first in the order tests/conftest.py gives them
## (the tiny run and its file on one, the killed run and the copy's file on the other); the slowest tests are
## listed at the end
test:
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder --durations=12

## test-fast: the unit tests only (no test marked slow), a few minutes
test-fast:
	$(BIN)/python -m pytest -q -m "not slow" -n 2 --dist loadfile --no-loadscope-reorder

## lint: ruff's lint and format checks (line length 120, pyproject.toml); 'ruff format .' fixes the format
lint:
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

repro:
	dvc repro

## verify-data: hash every file of data/ against data.dvc (DVC's md5 of each), naming any that differ
verify-data:
	$(BIN)/cpdyn verify-data data.dvc

## bench: print the capture path's, the study's and the streaming predictor's figures (about 15 min)
bench:
	$(BIN)/python benchmarks/bench_capture_path.py
	$(BIN)/python benchmarks/bench_fall.py
	$(BIN)/python benchmarks/bench_study.py --pipeline
	$(BIN)/python benchmarks/bench_stream.py
	$(BIN)/python benchmarks/bench_queue.py
