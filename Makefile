# kangaroo_mjx: `make demo` and `make test` do all the set-up on a fresh machine
# (Python >= 3.11 and make). Everything runs on the CPU by default.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

# make train [PRESET=auto|cpu|gpu] [SETUP=default|paper|capacity|learn|learn_parametrised|learn_residual] [RUN=DIR]
#   [ITERATIONS=N]
#   [SET="SECTION.KEY=VALUE ..."] | make train RESUME=DIR [ITERATIONS=N]
PRESET     ?= auto
SETUP      ?= default
RUN        ?=
RESUME     ?=
ITERATIONS ?=
SET        ?=

# compiled XLA code kept between runs of demo, train and eval-contours (a second run skips most
# of the compile); `make bench` measures compile times and runs without it
JAX_CACHE ?= $(CURDIR)/.cache/jax
CACHED    := JAX_COMPILATION_CACHE_DIR=$${JAX_COMPILATION_CACHE_DIR:-$(JAX_CACHE)}

.PHONY: install test test-all demo bench train eval-contours lint clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python >= 3.11 is needed, found " + sys.version' 
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)

# the suite without the long integration tests (marked slow), in two worker processes (a
# test file each: its compiled fixtures stay shared), 14-18 minutes on 2 cores; test-all
# runs the slow ones too
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" -n $(TEST_WORKERS) --dist loadfile

test-all: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

demo: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(CACHED) $(PY) -m experiments.demo_walk --out results
	$(CACHED) $(PY) -m experiments.demo_planner --out results
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(CACHED) $(PY) -m experiments.demo_rl --out results

bench: $(STAMP)
	env -u JAX_COMPILATION_CACHE_DIR $(PY) -m experiments.bench --out results/bench.json
	env -u JAX_COMPILATION_CACHE_DIR $(PY) -m experiments.bench_env --out results/bench_env.json
	env -u JAX_COMPILATION_CACHE_DIR $(PY) -m experiments.bench_env --start pushed \
	  --out results/bench_env_pushed.json
	env -u JAX_COMPILATION_CACHE_DIR $(PY) -m experiments.bench_compile --out results/bench_compile.json

train: $(STAMP)
	$(CACHED) $(PY) -m kangaroo_mjx.training.train \
	  $(if $(RESUME),--resume $(RESUME),--preset $(PRESET) --setup $(SETUP) \
	    $(if $(RUN),--out $(RUN)) \
	    $(foreach s,$(SET),--set $(s))) \
	  $(if $(ITERATIONS),--iterations $(ITERATIONS))

# make eval-contours [CONTOURS_ARGS="--preset gpu"]: baseline against RL, report in results/contours
eval-contours: $(STAMP)
	$(CACHED) $(PY) -m experiments.eval_contours --out results/contours $(CONTOURS_ARGS)

lint: $(STAMP)
	$(PY) -m ruff check kangaroo_mjx tests experiments

clean:
	rm -rf $(VENV) results .pytest_cache .cache
