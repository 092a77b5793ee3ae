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
# from the compilation cache the first filled); beside them, in the background, 30 steps of training
# to show the loop runs (it learns nothing). Minutes, mostly compile: compiles use about one core
# each, so the training overlaps the evaluations.
DEMO_EVAL := --hand shadow --objects box_7x7x3,cylinder_r2.5_h6 --poses 0,9,20 --out $(OUT)
# The 30 training steps run for seconds and compile for minutes: XLA's cheap CPU passes (as the tests'
# conftest.py sets them) compile them sooner (experiments/results/demo_cpu.md).
SMOKE_XLA_FLAGS := --xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true \
  --xla_cpu_use_fusion_emitters=false
demo: $(STAMP) sysdeps
	@mkdir -p $(OUT)
	@echo "training 30 steps in the background (its log: $(OUT)/train.log) while the evaluations run"
	@XLA_FLAGS="$(SMOKE_XLA_FLAGS)" $(VENV)/bin/xhand train --preset cpu-smoke --out $(OUT)/train \
	  > $(OUT)/train.log 2>&1 & train=$$!; \
	$(VENV)/bin/xhand evaluate --shipped shadow $(DEMO_EVAL) --film $(OUT)/policy_grasp.gif \
	  && $(VENV)/bin/xhand evaluate --expert $(DEMO_EVAL) --points 1024; evaluated=$$?; \
	wait $$train; trained=$$?; echo "training (cpu-smoke):"; grep -v "━" $(OUT)/train.log | tail -3; \
	[ $$evaluated = 0 ] && [ $$trained = 0 ]
	@echo "demo: the tables, policy_grasp.gif and its filmstrip in $(OUT)/, the training run in $(OUT)/train"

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
