# Two entry points (see README): `make demo` runs the main job on the built-in default,
# `make test` runs the test suite. Both create .venv and install what they need.

VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
OUT ?= runs/demo

.PHONY: demo test sysdeps clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

# Headless rendering: EGL from Mesa (software or GPU), OSMesa as a fallback. Debian/Ubuntu.
sysdeps:
	@if ldconfig -p | grep -q 'libEGL.so.1' && ldconfig -p | grep -q 'libOSMesa.so'; then :; \
	elif command -v apt-get >/dev/null; then \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libegl1 libgl1-mesa-dri libosmesa6 >/dev/null; \
	else echo "warning: install EGL/OSMesa (Mesa) for headless rendering"; fi

# The main job on the CPU, 2 test objects x 3 grid poses: the trained policy the package ships (N 1024,
# learn/shipped.py), filmed, and the scripted expert on the same table (the same env programs, loaded
# from the compilation cache the first filled), then 30 steps of training to show the loop runs (it
# learns nothing). Minutes, mostly compile.
DEMO_EVAL := --hand shadow --objects box_7x7x3,cylinder_r2.5_h6 --poses 0,9,20 --out $(OUT)
# The 30 training steps run for seconds and compile for minutes: XLA's cheap CPU passes (as the tests'
# conftest.py sets them) compile them in 3.2 min instead of 4 (experiments/results/demo_cpu.md).
SMOKE_XLA_FLAGS := --xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true \
  --xla_cpu_use_fusion_emitters=false
demo: $(STAMP) sysdeps
	$(VENV)/bin/xhand evaluate --shipped shadow $(DEMO_EVAL) --film $(OUT)/policy_grasp.gif
	$(VENV)/bin/xhand evaluate --expert $(DEMO_EVAL) --points 1024
	XLA_FLAGS="$(SMOKE_XLA_FLAGS)" $(VENV)/bin/xhand train --preset cpu-smoke --out $(OUT)/train
	@echo "demo: the tables, policy_grasp.gif and its filmstrip in $(OUT)/"

# The tests also need the [torch] extra (the PyTorch export's parity tests); the demo does not.
TORCH_STAMP := $(VENV)/.torch-stamp
$(TORCH_STAMP): $(STAMP)
	$(PY) -m pip install -q -e '.[torch]'
	touch $(TORCH_STAMP)

test: $(STAMP) $(TORCH_STAMP) sysdeps
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -n 2 --dist loadfile --durations=15 -m "not slow"

clean:
	rm -rf $(VENV) .cache runs
