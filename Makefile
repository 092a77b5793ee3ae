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

demo: $(STAMP) sysdeps
	$(VENV)/bin/xhand hands list
	$(VENV)/bin/xhand hands show shadow
	$(VENV)/bin/xhand hands render all --out $(OUT)/hands.png
	$(VENV)/bin/xhand objects list --split test
	$(VENV)/bin/xhand objects show mug --out $(OUT)/mug.png

# The tests also need the [torch] extra (the PyTorch export's parity tests); the demo does not.
TORCH_STAMP := $(VENV)/.torch-stamp
$(TORCH_STAMP): $(STAMP)
	$(PY) -m pip install -q -e '.[torch]'
	touch $(TORCH_STAMP)

test: $(STAMP) $(TORCH_STAMP) sysdeps
	$(PY) -m pytest -n 2 --dist loadfile --durations=15 -m "not slow"

clean:
	rm -rf $(VENV) .cache runs
