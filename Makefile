# poseforge — the two commands a newcomer needs are `make demo` and `make test`.
PY      ?= python3.11
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
DEMO    ?= build/demo

.PHONY: setup test lint demo bench addon wheel-check clean

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "make: $(PY) not found (poseforge needs Python 3.11 for the bpy 5.0.1 wheel)"; exit 1; }
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(VPY) -m ruff check .
	$(VPY) -m mypy
	$(VPY) -m pytest -q -ra tests

# ruff on the tree, mypy on pipeline/ (both configured in pyproject.toml)
lint: $(STAMP)
	$(VPY) -m ruff check .
	$(VPY) -m mypy

demo: $(STAMP)
	$(VPY) -m pipeline.demo --out $(DEMO)

bench: $(STAMP)
	$(VPY) bench/run_all.py

addon: $(STAMP)
	$(VPY) -m blender_addon.build_extension --out build/addon

# the wheel, installed in a fresh venv, runs ingest -> render -> validate -> eval outside the tree
wheel-check: $(STAMP)
	PY=$(PY) bash .ci/wheel_check.sh

clean:
	rm -rf build .pytest_cache
