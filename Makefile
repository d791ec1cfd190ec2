# The two commands of the README: `make demo` and `make test`.
# Each creates .venv (python3.11 -m venv) and installs the project with its extras when missing.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test lint venv clean

# pip byte-compiles what it installs: keep it. Where PYTHONDONTWRITEBYTECODE is set (this
# machine; `import bpy` sets it too) nothing is cached at run time, and --no-compile doubled
# the test suite's time (docs/performance.md, session 15).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,synth]'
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
