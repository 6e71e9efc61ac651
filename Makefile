# make test      : set up .venv from requirements.lock (when missing or out of date), ruff, mypy and the whole suite
# make test-fast : the unit tests only (under a minute), for the inner loop
# make demo      : set up .venv and fly the demo; results under runs/demo/
# make lock      : refresh requirements.lock (pip-tools' pip-compile; UPGRADE=1 moves the free pins to their newest)
PY ?= python3
VENV ?= .venv
STAMP := $(VENV)/.installed
LOCK := requirements.lock
LOCKENV := .lockenv
PIP_TOOLS := pip-tools==7.7.0

.PHONY: test test-fast demo bench lint lock clean

# The lock is made for one interpreter: say so in one line rather than fail on a hash.
PY_OK := import sys, platform; ok = sys.version_info[:2] == (3, 11) and platform.machine() == "x86_64"; \
  sys.exit(0 if ok else f"make: $(LOCK) is made for CPython 3.11 on x86_64, {sys.executable} is " \
  f"{platform.python_version()} on {platform.machine()}: name another with PY=..., or make a lock for it (make lock PY=...)")

# Every installed distribution comes from the lock, hash-checked (pip and setuptools included); the
# project itself goes in editable, without dependencies and built by the locked setuptools. A lock
# that changed gets a new .venv, so nothing from an older lock stays behind.
# TORCH_INDEX: an index that holds torch's CPU build where pip's own does not (see README).
TORCH_INDEX ?=
$(STAMP): $(LOCK) setup.cfg pyproject.toml
	@$(PY) -c '$(PY_OK)'
	rm -rf $(VENV)
	$(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --require-hashes --no-deps $(if $(TORCH_INDEX),--extra-index-url $(TORCH_INDEX)) \
	  -r $(LOCK)
	$(VENV)/bin/python -m pip check
	$(VENV)/bin/python -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

test: $(STAMP)
	$(VENV)/bin/ruff check bulletrace tools tests examples
	$(VENV)/bin/mypy bulletrace
	$(VENV)/bin/python -m pytest -q -n 2

test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m unit

demo: $(STAMP)
	$(VENV)/bin/bulletrace demo

bench: $(STAMP)
	$(VENV)/bin/bulletrace bench

lint: $(STAMP)
	$(VENV)/bin/ruff check bulletrace tools tests examples
	$(VENV)/bin/mypy bulletrace

# Re-resolves setup.cfg's `.[dev]` + lock.in under constraints.txt in a throwaway venv; keeps the
# lock's header (its leading comment lines).
lock:
	@$(PY) -c '$(PY_OK)'
	rm -rf $(LOCKENV)
	$(PY) -m venv $(LOCKENV)
	$(LOCKENV)/bin/python -m pip install -q $(PIP_TOOLS)
	cp $(LOCK) $(LOCKENV)/new.lock
	$(LOCKENV)/bin/pip-compile -q --no-header $(if $(UPGRADE),--upgrade) --generate-hashes --allow-unsafe \
	  --extra dev --strip-extras --no-emit-index-url --no-emit-find-links --constraint constraints.txt \
	  --output-file $(LOCKENV)/new.lock lock.in setup.cfg
	sed '/^[^#]/,$$d' $(LOCK) > $(LOCKENV)/header
	cat $(LOCKENV)/header $(LOCKENV)/new.lock > $(LOCK).tmp && mv $(LOCK).tmp $(LOCK)
	rm -rf $(LOCKENV)

clean:
	rm -rf runs/demo .pytest_cache build *.egg-info
