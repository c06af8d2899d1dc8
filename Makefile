# Only python3 is assumed. Every target that needs the environment depends on $(STAMP), which
# (re)builds .venv from environment.lock whenever the lock or pyproject.toml changed (by content).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.formation_lib-env

.PHONY: all figures studies designs notebooks test test-fast test-browser lint lab run lock bench venv clean-venv FORCE

all: test

# The stamp (scripts/check_env.py) holds the sha256 of the lock, of pyproject.toml and of the
# installed name==version list, and a digest of every lock entry; every make call re-checks it
# (~0.1 s). A mismatch reinstalls, with --force-reinstall, exactly the entries that changed or
# are not installed at their pin, so pip downloads them and verifies the lock's hashes (it never
# checks the hashes of what is already installed), then re-verifies the pins and re-stamps.
$(STAMP): FORCE
	@if [ -x $(PY) ] && $(PY) scripts/check_env.py check --stamp $@; then exit 0; fi; \
	echo "== setting up $(VENV) from environment.lock"; \
	[ -x $(PY) ] || $(PYTHON) -m venv $(VENV) || exit 1; \
	$(PY) scripts/check_env.py plan --stamp $@ --out $(VENV)/.formation_lib-install.txt || exit 1; \
	if [ -s $(VENV)/.formation_lib-install.txt ]; then \
	  $(PY) -m pip install --quiet --require-hashes --no-deps --force-reinstall \
	    -r $(VENV)/.formation_lib-install.txt || exit 1; fi; \
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e . || exit 1; \
	$(PY) scripts/check_env.py stamp --stamp $@

venv: $(STAMP)

# Every notebook and parameter set of scripts/figures_batch.py, staged in build/; figures/ and
# REPRODUCTION.md are replaced together only when every run succeeded (Ctrl-C changes nothing).
figures: $(STAMP)
	$(PY) scripts/figures_batch.py

# The beyond-the-paper studies that take minutes (100 x 100 basin maps); figures into figures/.
studies: $(STAMP)
	$(PY) scripts/figures_batch.py --batch studies --no-report

# Solve the default certified designs once and store them, rounded and re-checked, as data
# (formation_lib/control/designs/*.json, read by every default run instead of a solve); run after
# a change to the LMIs, the default spec or the solver, then commit and `make figures notebooks`.
designs: $(STAMP)
	$(PY) scripts/make_designs.py

# Re-execute the committed notebooks in place with their default parameters (refreshes the
# outputs that nbval compares); timing metadata is stripped so the files are reproducible.
notebooks: $(STAMP)
	FORMATION_LIB_COMPILE_NOTICE=0 $(PY) scripts/execute_notebooks.py

# The unit tests and nbval (over copies of the committed notebooks in a temporary folder, so the
# re-executed notebooks write their figures there, not into figures/) in ONE pytest session on
# $(TEST_JOBS) workers (pytest-xdist): one start-up instead of two, and the notebooks' cells
# pack with the unit tests instead of running after them with a worker idle at the end.
# --dist loadgroup: a work unit per test file unless its tests name their own group, one group
# per notebook (its cells stay on one worker, in order), the longest units first
# (tests/conftest.py: FIRST, measured); --no-loadscope-reorder keeps that order (xdist would
# sort the units by their number of tests). tests/conftest.py keeps MPLBACKEND=Agg (set here for
# the tests) away from nbval's kernels: the committed outputs hold the inline backend's images;
# and it gives each worker one nbval kernel for all its notebooks, reset to a new kernel's state
# between them (~5 s of CPU less per notebook).
# pytest exits 5 when it collected no test, and conftest makes "--nbval collected no notebook
# cell" an error: both are failures here, said out loud. nbval's plugin imports nbformat before
# any conftest.py runs, and that import builds jsonschema's IRI grammar (~2.7 s of CPU in each of
# the three processes): -p tests._skip_iri_plugin, imported before the other plugins, skips it
# (formation_lib.runner.skip_iri_grammar, as the notebook runs do).
# Before the fan-out, one process compiles the simulation kernels into numba's disk cache (~85 s
# of CPU on a cold cache, as on CI's clean clone; ~4 s to load them when warm): otherwise both
# workers, and every notebook kernel started meanwhile, compile the same kernels at once.
# FORMATION_LIB_CACHE_DIR (formation_lib.diskcache) is one fresh folder for the whole target, so
# each slow deterministic solve (the paper-literal verdict, a PDC design) runs once per
# `make test`, not once per worker and notebook kernel.
# PORTABLE=1 runs nbval as a second session after the unit tests, under the portable dispatch
# profile of scripts/check_portability.py (numpy without its widest SIMD paths, numba for a
# generic CPU, a fresh numba cache, its own FORMATION_LIB_CACHE_DIR): the notebooks' committed
# outputs must not depend on the CPU either. (tests/test_portability.py, in every `make test`,
# re-runs part of the figures batch so.)
TEST_JOBS ?= 2
PORTABLE ?=
IS_PORTABLE := $(filter 1 yes true,$(PORTABLE))
WARM_UP := from formation_lib import circle, simulate; from formation_lib.sim import engine; \
  simulate(circle(), t_final=0.01); engine.KERNEL = "vector"; \
  simulate(circle(radius=[1.0, 2.0]), t_final=0.01)
# the sanitize file by its absolute path: nbval opens it when a notebook starts, and a unit test
# run before on the same worker may have left it in another working folder
NBVAL_ARGS := -p tests._skip_iri_plugin --nbval \
  --nbval-sanitize-with "$(CURDIR)/tests/nbval_sanitize.cfg" "$$tmp"/notebooks/*.ipynb
test: $(STAMP)
	@$(PY) -m ruff check formation_lib tests benchmarks scripts notebooks || exit 1
	@$(VENV)/bin/lint-imports --no-cache || exit 1
	@tmp="$$(mktemp -d)"; trap 'rm -rf "$$tmp"' EXIT; mkdir "$$tmp/cache" "$$tmp/nbval-cache"; \
	export FORMATION_LIB_CACHE_DIR="$$tmp/cache"; \
	FORMATION_LIB_COMPILE_NOTICE=0 $(PY) -c '$(WARM_UP)' || exit 1; \
	mkdir -p "$$tmp/notebooks"; cp notebooks/*.ipynb "$$tmp/notebooks/"; \
	MPLBACKEND=Agg $(PY) -m pytest -n $(TEST_JOBS) \
	  --dist loadgroup --no-loadscope-reorder tests $(if $(IS_PORTABLE),-p no:nbval,$(NBVAL_ARGS)); \
	rc=$$?; if [ $$rc -eq 5 ]; then echo "ERROR: pytest collected no tests (exit 5)"; exit 1; fi; \
	[ $$rc -eq 0 ] || exit $$rc; \
	$(if $(IS_PORTABLE),FORMATION_LIB_CACHE_DIR="$$tmp/nbval-cache" FORMATION_LIB_COMPILE_NOTICE=0 \
	  $(PY) scripts/check_portability.py --exec \
	  $(PY) -m pytest -n $(TEST_JOBS) --dist loadfile -p no:cacheprovider -c pyproject.toml \
	  --rootdir "$$tmp" $(NBVAL_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "ERROR: nbval collected no notebook cells (exit 5)"; exit 1; fi; \
	exit $$rc,exit 0)

test-fast: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest -m "not notebook and not slow"

lint: $(STAMP)
	$(PY) -m ruff check formation_lib tests benchmarks scripts notebooks
	$(VENV)/bin/lint-imports --no-cache

# Jupyter with the project's own configuration (jupyter/: IPC kernels, no news or update
# toasts, widget state saved) and every file it writes under build/: nothing in the home folder.
JUPYTER_ENV := JUPYTER_CONFIG_DIR=$(CURDIR)/jupyter JUPYTER_DATA_DIR=$(CURDIR)/build/jupyter/data \
  JUPYTER_RUNTIME_DIR=$(CURDIR)/build/jupyter/runtime \
  JUPYTERLAB_SETTINGS_DIR=$(CURDIR)/build/jupyter/lab/user-settings \
  JUPYTERLAB_WORKSPACES_DIR=$(CURDIR)/build/jupyter/lab/workspaces \
  IPYTHONDIR=$(CURDIR)/build/ipython MPLCONFIGDIR=$(CURDIR)/build/matplotlib

# JupyterLab at the repository root (README, REPRODUCTION.md and figures/ in reach), opened on
# notebooks/.
# The committed notebooks are trusted (signatures in build/jupyter/data, the notebooks untouched)
# so that their saved widget state renders as widgets, not as text, before anything runs.
lab: $(STAMP)
	@$(JUPYTER_ENV) $(VENV)/bin/jupyter trust notebooks/*.ipynb >/dev/null 2>&1
	$(JUPYTER_ENV) $(VENV)/bin/jupyter lab --ServerApp.root_dir=$(CURDIR) \
	  --LabApp.default_url=/lab/tree/notebooks $$( [ "$$(id -u)" = 0 ] && echo --allow-root )

# A notebook with your own parameters into runs/<run_name>/ (gitignored), e.g.
#   make run NB=single_robot ARGS='--set radius=3 --set "initial_error=[0, -0.3, 0.2]"'
#   make run ARGS=--list
run: $(STAMP)
	@if [ -n "$(NB)" ]; then $(PY) -m formation_lib run $(NB) $(ARGS); \
	else $(PY) -m formation_lib $(or $(ARGS),--list); fi

# JupyterLab in headless Chromium (chromium and chromium-driver from the distribution; .ci/run
# installs them): explore.ipynb's widgets, single_robot.ipynb runs clean, git status unchanged;
# and the docs site built by `make docs` (gallery images, search, a notebook page, API links).
test-browser: $(STAMP)
	FORMATION_LIB_BROWSER=1 MPLBACKEND=Agg $(PY) -m pytest tests/browser -p no:cacheprovider -q

# The documentation site (docs/, Sphinx with the pydata theme, numpydoc, myst-nb) into
# build/docs/html/: static files that open from file://, search included. Warnings are errors
# and every cross-reference must resolve (nitpicky); the notebooks are rendered with their
# committed outputs, never executed. Offline: nothing is fetched while building.
# DOCS_JOBS: parallel read and write (auto: one per core).
DOCS_OUT := build/docs
DOCS_JOBS ?= auto
.PHONY: docs
docs: $(STAMP)
	MPLBACKEND=Agg FORMATION_LIB_COMPILE_NOTICE=0 $(PY) -m sphinx -b html -W --keep-going -n -q \
	  -j $(DOCS_JOBS) -d $(DOCS_OUT)/doctrees docs $(DOCS_OUT)/html
	@echo "== the site: file://$(CURDIR)/$(DOCS_OUT)/html/index.html"

bench: $(STAMP)
	$(PY) benchmarks/run.py

# Regenerates environment.lock from pyproject.toml (every package, transitive ones included, with
# hashes, for every platform). Uses the uv pinned in the current lock when .venv exists.
lock:
	@if [ -x $(VENV)/bin/uv ]; then UV=$(VENV)/bin/uv; else \
	  $(PYTHON) -m venv /tmp/formation_lib-uv && /tmp/formation_lib-uv/bin/pip install --quiet uv && UV=/tmp/formation_lib-uv/bin/uv; fi; \
	$$UV pip compile --quiet pyproject.toml --extra notebooks --extra sweep --extra docs --extra dev --generate-hashes --universal \
	  --python-version 3.11 --no-header -o environment.lock

clean-venv:
	rm -rf $(VENV)
