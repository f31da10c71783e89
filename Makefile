# Parallax: `make` compiles every spec in specs/ into out/<name>/; `make test` installs and tests.
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DELETE_ON_ERROR:
.DEFAULT_GOAL := all
MAKEFLAGS += --warn-undefined-variables --no-builtin-rules

VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
APT_PROGRAMS := povray:povray openscad:openscad prusa-slicer:prusa-slicer xvfb-run:xvfb xauth:xauth chromium:chromium java:default-jre-headless CuraEngine:cura-engine
# Debian files that are not programs: three.js, which every report's 3D viewer copies (compiler/viewer.py)
APT_FILES := /usr/share/javascript/three/three.min.js:libjs-three
SPECS := $(wildcard specs/*.yaml)
BUILT := $(patsubst specs/%.yaml,out/.stamps/%,$(SPECS))
PYTEST_ARGS ?=
# pytest processes (pytest-xdist): one per core; TEST_JOBS=0 runs in this process
TEST_JOBS ?= auto

.PHONY: all setup docs test test-fast bench bench-render bench-scale bench-mesh bench-build experiments lint sz clean help

all: $(BUILT) ## compile every specs/*.yaml into out/<name>/ (only what changed)

# Every spec is checked, and design names unique across specs/, before any build (issue 25):
# a mistake in one spec stops make before anything is published.
CHECKED := out/.stamps/.checked
$(CHECKED): $(SPECS) $(STAMP)
	$(PY) -m compiler check -q $(SPECS)
	@mkdir -p $(@D) && touch $@

# The compiler writes the depfile (spec, images, templates) and the stamp only after a
# successful build, creating their folders; bad input leaves out/ untouched.
out/.stamps/%: specs/%.yaml $(STAMP) | $(CHECKED)
	$(PY) -m compiler build $< --out out --depfile out/.deps/$*.mk --stamp $@

-include $(wildcard out/.deps/*.mk)

setup: $(STAMP) ## create .venv, install the package with test extras and the Debian programs, compile the kernels
	@$(APT_INSTALL)
	$(PY) tools/warm_kernels.py

# apt-get install whatever of APT_PROGRAMS / APT_FILES is missing (as root; else say what)
APT_INSTALL = missing=""; for pair in $(APT_PROGRAMS); do prog=$${pair%%:*}; pkg=$${pair\#\#*:}; \
	  command -v $$prog >/dev/null 2>&1 || missing="$$missing $$pkg"; done; \
	for pair in $(APT_FILES); do file=$${pair%%:*}; pkg=$${pair\#\#*:}; \
	  test -e $$file || missing="$$missing $$pkg"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else echo "missing Debian packages:$$missing (run as root or install them)"; fi; fi

$(STAMP): pyproject.toml
	@$(APT_INSTALL)
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,step]'
	$(PY) tools/warm_kernels.py
	@touch $@

test: setup ## run the whole test suite (installs what it needs first)
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist worksteal $(PYTEST_ARGS)

test-fast: setup ## fast tests only (no external programs, no slow builds)
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist worksteal -m "not slow and not povray and not openscad and not prusaslicer and not curaengine and not step and not chromium"

bench: bench-render bench-scale bench-mesh ## all benchmarks (about 45 minutes; bench-build last, alone)
	$(MAKE) --no-print-directory bench-build

bench-render: setup ## renderer vs JAX -> bench/results.json and bench/results.md
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) bench/bench_render.py --out bench/results.json

bench-build: setup ## whole builds (example specs, 64^2 and 128^2 four-view photos): time + memory per stage -> a section of bench/results.md, bench/results.json
	$(PY) bench/bench_build.py --out bench/results.json

bench-scale: setup ## tiled optimisation vs grid size and workers -> bench/scale.json, docs/scale.md
	$(PY) bench/bench_scale.py --out bench/scale.json --md docs/scale.md

bench-mesh: setup ## 3MF + STL writers, whole vs streamed, vs grid size -> bench/mesh.json, docs/outputs-mesh.md
	$(PY) bench/bench_mesh.py --out bench/mesh.json --md docs/outputs-mesh.md

experiments: setup ## reproduce the paper's studies -> docs/results.md
	$(PY) tools/experiments.py --out docs/results.md

docs: setup ## README / docs/viewing.md tables from out/*/metrics.json (via docs/data/examples.json)
	$(PY) tools/docs_tables.py --out out

lint: setup ## ruff
	$(PY) -m ruff check compiler tests bench tools

sz: ## lines per module (split above ~600)
	@find compiler -name '*.py' | xargs wc -l | sort -n | tail -n 15

clean: ## remove build outputs
	rm -rf out

help: ## list targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | sort
