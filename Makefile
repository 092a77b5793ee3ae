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

# The main job at CPU sizes (N 128 IBS points, 2 test objects x 3 grid poses): the scripted expert's
# table and a film of one of its grasps, 30 steps of training, and that policy on the same table
# (its env program is the expert's, loaded from the compilation cache). Minutes, mostly compile.
DEMO_EVAL := --hand shadow --objects box_7x7x3,cylinder_r2.5_h6 --poses 0,9,20
demo: $(STAMP) sysdeps
	$(VENV)/bin/xhand evaluate --expert $(DEMO_EVAL) --points 128 --out $(OUT) --film $(OUT)/expert_grasp.gif
	$(VENV)/bin/xhand train --preset cpu-smoke --out $(OUT)/train
	$(VENV)/bin/xhand evaluate --run $(OUT)/train $(DEMO_EVAL)
	$(VENV)/bin/xhand hands render all --out $(OUT)/hands.png
	@echo "demo: tables, films and pictures in $(OUT)/"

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
