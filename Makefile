# Two entry points: `make demo` and `make test`. Each creates .venv and installs the project
# (with its test extras) when missing or when pyproject.toml changed.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test bench sysdeps clean

# Mesa's EGL software renderer: present on these machines; installed if missing (needs root).
sysdeps:
	@if ! ldconfig -p | grep -q 'libEGL_mesa.so'; then \
	  echo "installing Mesa EGL (libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)"; \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri; \
	  else echo "warning: Mesa EGL missing and not root: rendering tests will skip"; fi; \
	fi

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/vservo demo

bench: $(STAMP)
	$(BIN)/python bench/render.py
	$(BIN)/python bench/vision.py
	$(BIN)/python bench/servo.py
	$(BIN)/python bench/control.py
	$(BIN)/python bench/teach.py
	$(BIN)/python bench/replay.py

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis
