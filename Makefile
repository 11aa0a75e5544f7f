# The two set-up commands of the README (`make serve`, `make test`) create .venv themselves.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.thermopt-installed

.PHONY: serve test test-slow test-e2e test-all lint bench image-test clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,bench]'
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow || [ $$? -eq 5 ]

# Browser and packaging tests: Debian's Chromium (/usr/bin/chromium) driven by Playwright, a built wheel.
test-e2e: $(STAMP)
	$(PY) -m pytest -q -m e2e || [ $$? -eq 5 ]

test-all: $(STAMP)
	$(PY) -m pytest -q -m ''

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

# The container image: built from ./Dockerfile with podman and checked end to end (docs/deploy.md).
# Root, podman, runc and debootstrap needed (.ci/run installs them); the base and the wheels are
# cached under THERMOPT_IMAGE_CACHE (default /var/cache/thermopt-image).
image-test: $(STAMP)
	PYTHON=$(PY) tests/image/image-test.sh

# The dashboard on http://127.0.0.1:8000 (THERMOPT_HOST / THERMOPT_PORT); first start seeds ./data
# and queues a demo optimisation (THERMOPT_DEMO_JOB=false to skip it).
serve: $(STAMP)
	THERMOPT_DEMO_JOB=$${THERMOPT_DEMO_JOB:-true} $(VENV)/bin/thermopt serve

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
