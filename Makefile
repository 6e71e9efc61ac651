# make test  : set up .venv (when missing or out of date), ruff, mypy and the whole test suite
# make test-fast : the unit tests only (under a minute), for the inner loop
# make demo  : set up .venv and fly the demo; results under runs/demo/
PY ?= python3
VENV ?= .venv
STAMP := $(VENV)/.installed

.PHONY: test test-fast demo bench lint clean

# constraints.txt pins the tested versions of what results depend on (see that file);
# changing it reinstalls, and tests/test_environment.py checks the installed versions.
$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(VENV)/bin/python || $(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

test: $(STAMP)
	$(VENV)/bin/ruff check bulletrace tools tests examples
	$(VENV)/bin/mypy bulletrace
	$(VENV)/bin/python -m pytest -q -n 2

test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m unit

demo: $(STAMP)
	$(VENV)/bin/python tools/demo.py

bench: $(STAMP)
	$(VENV)/bin/python tools/bench.py

lint: $(STAMP)
	$(VENV)/bin/ruff check bulletrace tools tests
	$(VENV)/bin/mypy bulletrace

clean:
	rm -rf runs/demo .pytest_cache build *.egg-info
