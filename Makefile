# FFMG for Blender — set-up, tests, packaging and the demo.
#   make demo    the paper's experiment with the default (tension) foil, headless, into out/
#   make test    lint, core tests, Blender tests from source and from the installed zip
#   make dist    per-platform extension zips in dist/
#   make test-ui Debian's Blender 4.3 in a real window (Xvfb), driven by simulated events (root)
# Both create .venv (Python 3.11 with the bpy module, the extension importable as ffmg) when it is missing.

PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PLATFORM_ZIP = $(firstword $(wildcard dist/ffmg-*-linux_x64.zip))

.PHONY: all venv test test-matrix lint test-core test-blender test-installed test-blender-real test-ui dist dist-linux demo bench bench-peer clean

all: test

$(STAMP): requirements-dev.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	$(PY) scripts/venv_link.py
	@touch $@

venv: $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test-core: $(STAMP)
	$(PY) -m pytest -q tests/core

test-blender: $(STAMP)
	$(PY) -m pytest -q tests/blender

dist-linux: $(STAMP)
	$(PY) scripts/build_dist.py --platform linux-x64

# The same Blender tests against the built zip, installed by Blender under a private HOME.
test-installed: dist-linux
	@home=$$(mktemp -d) && \
	HOME=$$home BLENDER_USER_RESOURCES=$$home/blender FFMG_TEST_MODE=installed \
	FFMG_ZIP=$(abspath $(PLATFORM_ZIP)) $(PY) -m pytest -q tests/blender; \
	status=$$?; rm -rf $$home; exit $$status

# The same Blender tests in a real Blender binary: Debian trixie's Blender 4.3 (Python 3.13,
# numpy 2) in a debootstrap root cached in /var/cache/ffmg (root needed; fails, never skips).
# Extra pytest arguments: make test-blender-real PYTEST_ARGS='-k mirror'.
test-blender-real: dist-linux
	scripts/real_blender.sh $(abspath $(PLATFORM_ZIP)) $(PYTEST_ARGS)

# The first hour of a user in a real window: Debian's Blender 4.3 under Xvfb, driven by simulated
# events (clicks in the FFMG sidebar, Esc, Ctrl+Z, Render Video); screenshots and results in out/ui.
test-ui: dist-linux
	scripts/ui_blender.sh $(abspath $(PLATFORM_ZIP)) out/ui

test: lint test-core test-blender test-installed

# Blender 4.2 LTS and 5.0 (bpy wheels), 5.3 (Python 3.13, the installed zip) and the core on
# numpy 2; environments cached in ~/.cache.
test-matrix: dist-linux
	scripts/test_matrix.sh $(abspath $(PLATFORM_ZIP))

dist: $(STAMP)
	$(PY) scripts/build_dist.py

demo: $(STAMP)
	$(PY) scripts/demo.py --out out

bench: $(STAMP) bench-peer
	$(PY) bench/run.py
	$(PEER_PY) bench/bench_peer.py --markdown bench/RESULTS.md

# The exact trace against Optiland's (it wants numpy 2, the bpy wheel numpy 1): a venv of its own,
# holding the peer and what the core needs (numpy, scipy), so both trace in one process.
PEER_VENV := bench/.venv-peer
PEER_PY := $(PEER_VENV)/bin/python
$(PEER_VENV)/.installed: bench/requirements-peer.txt
	@test -x $(PEER_PY) || $(PYTHON) -m venv $(PEER_VENV)
	$(PEER_PY) -m pip install --quiet -r bench/requirements-peer.txt
	@touch $@

bench-peer: $(PEER_VENV)/.installed

clean:
	rm -rf build dist out .pytest_cache .ruff_cache
