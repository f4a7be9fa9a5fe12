# poseforge — the two commands a newcomer needs are `make demo` and `make test`.
PY      ?= python3.11
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
LOCK    := constraints.txt
DEMO    ?= build/demo

.PHONY: setup lock test lint demo bench addon wheel-check clean

# Every install takes its versions from constraints.txt (the whole resolved environment,
# build back end included), so a new machine gets exactly what CI got; `make lock` renews it.
PIP_LOCKED := -m pip install -q -c $(LOCK) --build-constraint $(LOCK)

$(STAMP): pyproject.toml $(LOCK)
	@command -v $(PY) >/dev/null 2>&1 || { echo "make: $(PY) not found (poseforge needs Python 3.11 for the bpy 5.0.1 wheel)"; exit 1; }
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q -c $(LOCK) pip setuptools
	$(VPY) $(PIP_LOCKED) -e '.[test]'
	@touch $(STAMP)

setup: $(STAMP)

# Re-resolve the environment from pyproject.toml alone (newest versions its ranges admit)
# in a scratch venv and write every installed version to constraints.txt; review the
# diff, run `make test`, commit both.
lock:
	rm -rf build/lock-venv
	$(PY) -m venv build/lock-venv
	build/lock-venv/bin/python -m pip install -q --upgrade pip setuptools
	build/lock-venv/bin/python -m pip install -q -e '.[test,cluster,blender]'
	{ echo "# poseforge's resolved environment (Python 3.11), written by 'make lock': every install"; \
	  echo "# (make setup, .ci/run, the wheel check) takes its versions from here."; \
	  build/lock-venv/bin/python -m pip freeze --all --exclude-editable | LC_ALL=C sort -f; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf build/lock-venv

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
