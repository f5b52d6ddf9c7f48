# Two entry points: `make demo` and `make test`. Each creates the environment when missing or
# when pyproject.toml / constraints.txt changed. `make test` runs the suite on Python 3.11 (.venv)
# and on Python 3.13 (.venv-3.13) when that interpreter is on the machine (CI requires it).
PYTHON    ?= $(shell command -v python3.11 || command -v python3)
# pyenv's shim for python3.13 fails unless that version is selected: ask pyenv for the real path.
PYENV313  := $(shell pyenv versions --bare 2>/dev/null | grep -E '^3\.13' | tail -1)
PYTHON313 ?= $(shell if [ -n "$(PYENV313)" ]; then PYENV_VERSION=$(PYENV313) pyenv which python3.13; \
               else p=$$(command -v python3.13) && $$p -c '' 2>/dev/null && echo $$p; fi)
VENV      := .venv
VENV313   := .venv-3.13
BIN       := $(VENV)/bin
STAMP     := $(VENV)/.installed
STAMP313  := $(VENV313)/.installed
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test test311 test313 lint bench bench-peers sysdeps clean

# Mesa's EGL software renderer: present on these machines; installed if missing (needs root).
sysdeps:
	@if ! ldconfig -p | grep -q 'libEGL_mesa.so'; then \
	  echo "installing Mesa EGL (libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)"; \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri; \
	  else echo "warning: Mesa EGL missing and not root: rendering tests will skip"; fi; \
	fi

# The installs use constraints.txt: the versions CI tests (ranges in pyproject.toml admit more).
$(STAMP): pyproject.toml constraints.txt
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test,lint]'
	@touch $(STAMP)

$(STAMP313): pyproject.toml constraints.txt
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(VENV313)/bin/python || $(PYTHON313) -m venv $(VENV313)
	$(VENV313)/bin/python -m pip install -q --upgrade pip
	$(VENV313)/bin/python -m pip install -q -c constraints.txt -e '.[test]'
	@touch $(STAMP313)

test: test311 test313

test311: $(STAMP)
	$(BIN)/python -m pytest -q

test313:
	@if [ -z "$(PYTHON313)" ]; then \
	  if [ "$$CI" = true ]; then echo "CI=true but no python3.13 on this machine" >&2; exit 1; fi; \
	  echo "python3.13 not found: the 3.13 run is skipped (CI requires it)"; \
	else $(MAKE) --no-print-directory $(STAMP313) && $(VENV313)/bin/python -m pytest -q; fi

# The lint and type gate (.ci/run runs it before the tests). mypy reads a staging tree of links
# build/typecheck/vservo/{vision,servo,control,scenes} -> the top-level folders, because the
# vservo.* names exist only through setuptools' package-dir mapping.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	@rm -rf build/typecheck && mkdir -p build/typecheck/vservo
	@touch build/typecheck/vservo/__init__.py
	@for d in vision servo control scenes; do ln -s ../../../$$d build/typecheck/vservo/$$d; done
	cd build/typecheck && ../../$(BIN)/mypy --config-file ../../pyproject.toml -p vservo

demo: $(STAMP)
	$(BIN)/vservo demo

bench: $(STAMP)
	$(BIN)/python bench/render.py
	$(BIN)/python bench/vision.py
	$(BIN)/python bench/servo.py
	$(BIN)/python bench/control.py
	$(BIN)/python bench/teach.py
	$(BIN)/python bench/replay.py
	$(BIN)/python bench/startup.py

# Peer comparisons (bench/peers): a separate environment with the peer libraries beside
# vservo's own dependencies; vservo itself is imported from the tree (--tree), so BASE=DIR
# (another checkout) gives the "before" column: make bench-peers BASE=../base
VENVPEERS := .venv-peers
STAMPPEERS := $(VENVPEERS)/.installed
$(STAMPPEERS): pyproject.toml constraints.txt bench/peers/requirements.txt
	@test -x $(VENVPEERS)/bin/python || $(PYTHON) -m venv $(VENVPEERS)
	$(VENVPEERS)/bin/python -m pip install -q --upgrade pip
	$(VENVPEERS)/bin/python -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))' > $(VENVPEERS)/deps.txt
	$(VENVPEERS)/bin/python -m pip install -q -c constraints.txt -r $(VENVPEERS)/deps.txt -r bench/peers/requirements.txt
	$(VENVPEERS)/bin/python -m pip install -q --no-deps machinevision-toolbox-python==2.4.1
	@touch $(STAMPPEERS)

bench-peers: $(STAMPPEERS)
	$(VENVPEERS)/bin/python bench/peers/run.py $(if $(BASE),--base $(BASE))

clean:
	rm -rf $(VENV) $(VENV313) $(VENVPEERS) runs build .pytest_cache .hypothesis .mypy_cache .ruff_cache
