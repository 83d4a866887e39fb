# rhnc: `make demo`, `make test` and `make test-all` set everything up on a fresh machine with Python >= 3.11:
# the Python packages in .venv from PyPI, and the system programs the tests run from Debian's packages (installed
# with apt-get when make runs as root, otherwise make stops at once printing the one command to run).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# The tests run in parallel, one worker per core; a file's tests stay on one worker (they share its fixtures).
PYTEST := $(BIN)/python -m pytest -n auto --dist loadfile
# program:Debian package. gcc and make build the generated C, g++ the TinyMPC peer, Chromium runs the page; the two
# shared libraries (a name with .so, looked up by ldconfig or among Mesa's DRI drivers) are EGL and Mesa's software
# rasteriser, for MuJoCo's off-screen rendering of the camera images (rhnc.vision).
TEST_PROGRAMS := gcc:gcc g++:g++ make:make chromium:chromium libEGL.so.1:libegl1 swrast_dri.so:libgl1-mesa-dri

.PHONY: demo test test-slow test-all lint bench install system-test clean

# $(call need,program:package ...): install the packages of the missing programs, or stop saying how.
define need
	@missing=""; for pair in $(1); do \
	  name="$${pair%%:*}"; \
	  case "$$name" in \
	    *.so*) { { ldconfig -p || /sbin/ldconfig -p; } 2>/dev/null | grep -q "[[:space:]]$$name " \
	             || ls /usr/lib/*/dri/"$$name" >/dev/null 2>&1; } || missing="$$missing $${pair#*:}";; \
	    *) command -v "$$name" >/dev/null 2>&1 || missing="$$missing $${pair#*:}";; \
	  esac; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "make: installing the system packages$$missing (apt-get)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq$$missing >/dev/null || exit 1; \
	  else \
	    echo "make: missing system packages:$$missing. Run:" >&2; \
	    echo "    sudo apt-get update && sudo apt-get install -y$$missing" >&2; \
	    exit 1; \
	  fi; \
	fi
endef

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null || { \
	  echo "make: rhnc needs Python >= 3.11 ($(PYTHON): $$($(PYTHON) --version 2>&1)). Run: make PYTHON=python3.11 $(MAKECMDGOALS)" >&2; exit 1; }
	@$(PYTHON) -c 'import ensurepip' 2>/dev/null || { \
	  pkg=python3-venv; \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$pkg >/dev/null || exit 1; \
	  else echo "make: $(PYTHON) cannot make a virtual environment. Run:" >&2; \
	    echo "    sudo apt-get update && sudo apt-get install -y $$pkg" >&2; exit 1; fi; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all]'
	touch $(STAMP)

# The page's script: three.js and urdf-loader from npm (package-lock.json), bundled by esbuild into the package.
BUNDLE := src/rhnc/web/static/app.bundle.js
$(BUNDLE): package.json package-lock.json src/rhnc/web/app.js src/rhnc/web/plot.js
	$(call need,node:nodejs npm:npm)
	npm ci --no-audit --no-fund --silent
	npm run --silent build

install: $(STAMP) $(BUNDLE)

system-test:
	$(call need,$(TEST_PROGRAMS))

demo: $(STAMP)
	$(BIN)/rhnc demo -o out/demo

# Lint, format check and type check.
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/mypy

# The suite without the tests marked slow.
test: lint system-test $(BUNDLE)
	$(PYTEST) -m "not slow"

# Only the slow tier: the embedded MPC peers built from source (cached in ~/.cache/rhnc/peers), long trainings.
test-slow: $(STAMP) system-test $(BUNDLE)
	$(PYTEST) -m slow

# Every test, both tiers in one run (what CI runs).
test-all: lint system-test $(BUNDLE)
	$(PYTEST)

bench: $(STAMP) $(BUNDLE)
	for b in foundation minjerk icub nmpc scaling deploy faults peers track robots browser sweep joint_train joint; do $(BIN)/python benchmarks/bench_$$b.py || exit 1; done

clean:
	rm -rf out build *.egg-info src/*.egg-info .pytest_cache node_modules src/rhnc/web/static
