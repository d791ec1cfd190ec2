# The two commands of the README: `make demo` and `make test`.
# Each creates .venv (python3.11 -m venv) and installs the project with its extras when missing.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test lint venv clean

# Everything installed is byte-compiled: where PYTHONDONTWRITEBYTECODE is set (this machine;
# `import bpy` sets it too) nothing is cached at run time, and without the .pyc files the test
# suite took twice as long (docs/performance.md, session 15). pip compiles on one core; compileall
# -j 0 does the same files on every core (94 -> 79 s for the install here, session 16). Its exit
# status is dropped because third-party sources hold files for newer Pythons (torch's
# py312_intrinsics.py) that no 3.11 compiles; pip skips them the same way.
COMPILE := $(BIN)/python -m compileall -q -j 0
SOURCES := c2f posecore infer train synth datasets testing bench tools

# The install is uv's (uv_flags.py gives it pip's indexes, wheel folders and constraints): about
# 3 s with uv's cache (~/.cache/uv) warm and 39 s cold, against 56 s for pip, which keeps no
# wheel cache here (docs/performance.md, session 17). Where uv is not to be had or fails, pip
# installs the same.
INSTALL := '.[dev,synth]'

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	( $(BIN)/python -m pip install --quiet 'uv>=0.5,<1' && \
	  $(BIN)/uv pip install --quiet --python $(BIN)/python $$($(BIN)/python tools/uv_flags.py) \
	    -e $(INSTALL) ) || \
	( $(BIN)/python -m pip install --quiet --upgrade pip && \
	  $(BIN)/python -m pip install --quiet --no-compile -e $(INSTALL) )
	$(COMPILE) $(VENV)/lib > /dev/null || true
	touch $(STAMP)

venv: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# Both cores: each worker takes whole test files that share a module fixture, heaviest first
# (tests/conftest.py, schedule_for_workers); `pytest -m "not slow"` is the quick serial loop.
# The project's own modules are compiled too (each test process imports them; up-to-date files
# are skipped, so this costs about a second after the first run).
test: lint
	$(COMPILE) $(SOURCES) > /dev/null
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --no-loadscope-reorder

demo: $(STAMP)
	$(BIN)/c2f demo --out out/demo

clean:
	rm -rf $(VENV) out
