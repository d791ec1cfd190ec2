# The two commands of the README: `make demo` and `make test`.
# Each creates .venv (python3.11 -m venv) and installs the project with its extras when missing.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test lint venv clean

# pip --no-compile: byte-compiling every installed module cost 37 of the install's 99 CPU-s
# (2026-12-24); Python compiles and caches the modules a run imports instead, except inside
# Blender, which writes no bytecode (sys.dont_write_bytecode): bpy's own 827 modules are
# compiled here (3 CPU-s), as an uncompiled bpy import costs 0.2-0.9 CPU-s more at every start.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[dev,synth]'
	$(BIN)/python -m compileall -q -j 0 \
	    $$($(BIN)/python -c 'import importlib.util as u, os; print(os.path.dirname(u.find_spec("bpy").origin))')
	touch $(STAMP)

venv: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# Both cores: each worker takes whole test files that share a module fixture, heaviest first
# (tests/conftest.py, schedule_for_workers); `pytest -m "not slow"` is the quick serial loop.
test: lint
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --no-loadscope-reorder

demo: $(STAMP)
	$(BIN)/c2f demo --out out/demo

clean:
	rm -rf $(VENV) out
