# kangaroo_mjx: `make demo` and `make test` do all the set-up on a fresh machine
# (Python >= 3.11 and make). Everything runs on the CPU by default.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: install test demo bench lint clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python >= 3.11 is needed, found " + sys.version' 
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) experiments/demo_walk.py --out results
	$(PY) experiments/demo_planner.py --out results

bench: $(STAMP)
	$(PY) experiments/bench.py --out results/bench.json
	$(PY) experiments/bench_env.py --out results/bench_env.json

lint: $(STAMP)
	$(PY) -m ruff check kangaroo_mjx tests experiments

clean:
	rm -rf $(VENV) results .pytest_cache
