# The two entry points: `make demo` (main job) and `make test` (test suite). Both create .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test test-slow layers lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first and pinned: this is the CPU wheel; an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test]'
	rm -f $(VENV)/.installed-*
	touch $@

demo: $(STAMP)
	$(VENV)/bin/nodtamp demo --out demo_out

lint: $(STAMP)
	$(VENV)/bin/ruff check nodtamp tests

# Two worker processes (the machine's two cores), each test file on one worker so its module fixtures are built once.
test: lint
	$(PY) -m pytest -q -n 2 --dist loadfile

# The longer real checks (demo replays, full bench sections) behind the `slow` marker.
test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

# The import graph between the package's units; fails on an arrow against the layers.
layers: $(STAMP)
	$(PY) -m nodtamp.bench.layers

clean:
	rm -rf $(VENV) demo_out .pytest_cache
