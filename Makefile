# Two commands for a fresh machine with Python 3.11 and make:
#   make demo   set up .venv and run the main job on the built-in mock bench
#   make test   set up .venv and run the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test bench vectors clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/hil acquire --out runs/demo --overwrite

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python bench/protocol_throughput.py
	$(BIN)/python bench/acquire_throughput.py
	$(BIN)/python bench/can_output.py

vectors: $(STAMP)
	$(BIN)/python -m firmware_protocol.testvectors --write

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
