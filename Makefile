# Set-up and the project's main jobs. Every target installs what it needs
# first (system packages through apt-get, Python packages into .venv), so a
# bare machine needs nothing but `make demo` or `make test`.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export PYOPENGL_PLATFORM ?= egl
# One BLAS/OpenMP thread per process: joblib supplies the parallelism.
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: all setup system-deps demo lint test test-py310 mutate model eval bench clean-venv

all: demo

# Debian packages for headless EGL rendering (Mesa's software rasterizer).
system-deps:
	@if ! ldconfig -p | grep -q 'libEGL.so.1' || ! ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then \
		echo "installing libegl1 libgl1-mesa-dri libegl-mesa0 (EGL for offscreen rendering)"; \
		if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libegl1 libgl1-mesa-dri libegl-mesa0 >/dev/null; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

setup: system-deps $(STAMP)

DEMO := out/demo
demo: setup
	$(BIN)/synth record --config configs/record/demo.toml --out $(DEMO)/recording
	$(BIN)/runtime track $(DEMO)/recording --out $(DEMO)/track --video
	@echo "demo: recording in $(DEMO)/recording, skeletons in $(DEMO)/track/skeletons.jsonl, video in $(DEMO)/track/"

# Packages held to the [tool.ruff] rules of pyproject.toml (runtime/ and depthskel/
# join when their remaining findings are fixed: then this becomes `.`).
LINT_PATHS ?= .
lint: setup
	$(BIN)/ruff check $(LINT_PATHS)

# Doctests of the small pure functions: modules that import no EGL/pyrender at
# import time (pytest imports every module it collects).
DOCTEST_MODULES := depthskel/errors.py depthskel/config.py forest/model.py forest/features.py forest/evaluate.py forest/smoothing.py forest/built_views.py \
	synth/body.py synth/generate.py synth/bvh.py \
	depthskel/camera.py depthskel/rig.py runtime/virtual.py runtime/votes.py runtime/skeleton.py runtime/evaluation/fidelity.py \
	runtime/frontalize.py depthskel/joints.py runtime/cloud.py runtime/fuse.py
test: setup lint
	$(PY) -m pytest tests
	$(PY) -m pytest --doctest-modules $(DOCTEST_MODULES)

# The suite on Python 3.10 (the oldest requires-python allows), in its own venv.
PYTHON310 ?= $(firstword $(wildcard /root/.pyenv/versions/3.10*/bin/python) $(shell command -v python3.10))
VENV310   := .venv310
test-py310: system-deps
	@test -n "$(PYTHON310)" || { echo "test-py310: no Python 3.10 found; set PYTHON310=/path/to/python3.10"; exit 1; }
	@test -x $(VENV310)/bin/python || $(PYTHON310) -m venv $(VENV310)
	$(VENV310)/bin/python -m pip install -q -e '.[dev]'
	$(VENV310)/bin/python -m pytest tests

model: setup
	$(BIN)/forest make-model --config configs/forest/default.toml --work data/model --out models/forest.onnx

eval: setup
	$(BIN)/runtime eval-suite --out reports/eval

bench: setup
	$(PY) benchmarks/bench_synth.py
	$(PY) benchmarks/bench_body.py
	$(PY) benchmarks/bench_forest.py
	$(PY) benchmarks/bench_runtime.py
	$(PY) benchmarks/bench_virtual.py

clean-venv:
	rm -rf $(VENV)

# Mutation testing of the pipeline's pure modules and the forest features
# ([tool.mutmut] in pyproject.toml says which); one worker, about 25 min here.
mutate: setup
	$(BIN)/mutmut run --max-children 1
	$(BIN)/mutmut results
