# Set-up and entry points. `make test` and `make sim` work on a fresh machine.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=
# the suite on two workers, each test file on one (module fixtures built once), then the tests
# marked `alone` with the machine to themselves; WORKERS=0: all serially
WORKERS ?= 2
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: all install test sim lint typecheck bench chromium clean

all: test

$(PY):
	$(PYTHON) -m venv $(VENV)

# Re-install only when the project's metadata changes.
# uv installs the same packages as pip in about a seventh of the time (13 s against 94 s on a
# fresh venv here); pip is the fallback when uv cannot be had or fails
# MAVProxy (the --forward tests' second GCS, run as a program) without its dependencies: it pulls
# opencv-python, whose cv2 would overwrite opencv-python-headless's, and vtk (about 100 MB) for its
# map and graph modules, which the tests never load; what it needs headless is installed already
MAVPROXY := mavproxy>=1.8
$(STAMP): pyproject.toml Makefile | $(PY)
	$(PY) -m pip install --quiet uv && $(PY) -m uv pip install --quiet --python $(PY) -e '.[test]' \
	  && $(PY) -m uv pip install --quiet --python $(PY) --no-deps '$(MAVPROXY)' \
	  || { $(PY) -m pip install --quiet --upgrade pip && $(PY) -m pip install --quiet -e '.[test]' \
	       && $(PY) -m pip install --quiet --no-deps '$(MAVPROXY)'; }
	touch $(STAMP)

install: $(STAMP)

# Debian chromium for the browser tests (never `playwright install`: no browser downloads here).
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing Debian chromium for the browser tests"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq chromium >/dev/null; }

test: $(STAMP) chromium
	$(VENV)/bin/ruff check groundstation drivers web tests benchmarks
	$(VENV)/bin/mypy groundstation drivers web
ifeq ($(WORKERS),0)
	$(PY) -m pytest $(PYTEST_ARGS)
else
	$(PY) -m pytest -n $(WORKERS) --dist loadfile -m "not alone" --durations=25 $(PYTEST_ARGS)
	$(PY) -m pytest -m alone --durations=11 $(PYTEST_ARGS)
endif

sim: $(STAMP)
	$(VENV)/bin/groundstation sim --scenario paper-experiment

lint: $(STAMP)
	$(VENV)/bin/ruff check groundstation drivers web tests benchmarks

typecheck: $(STAMP)
	$(VENV)/bin/mypy groundstation drivers web

bench: $(STAMP)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
