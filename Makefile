# Two entry points (see README): `make run` sets up and runs the main job; `make test` sets up and
# runs the tests. Both create the virtual environment on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Parallel test workers; CI machines have 2 cores.
WORKERS ?= 2

.PHONY: setup run test lint format clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test,notebooks,experts,datasets,distributed]"
	touch $(STAMP)

# The main job: the uncertainty-versus-reward study's default profile (sliding block and Furuta,
# every family the profile names, three seeds) on two worker processes, ending in its HTML
# report; rerunning it resumes the run and only rewrites the report. The quickstart is an example
# now: $(PY) -m studies.quickstart.
RUN_DIR ?= reports/runs/uncertainty_reward-default
run: setup
	OMP_NUM_THREADS=1 $(PY) -m studies run uncertainty_reward --profile default --workers 2 --out $(RUN_DIR)

test: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	# One BLAS/OpenMP thread per test worker: more oversubscribes the cores (measured several
	# times slower for small fits).
	OMP_NUM_THREADS=1 $(PY) -m pytest -n $(WORKERS)

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
