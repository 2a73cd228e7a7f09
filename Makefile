# The README's two commands. Both create .venv on first use and install the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# import-linter finds a package's modules by walking its folder, but the folders app/,
# planner/ and control/ install as trackplan.app, ... through setuptools' package-dir mapping;
# this tree lays them out as installed (symlinks), so the contracts see the real imports.
IMPORT_TREE := $(VENV)/import-tree

.PHONY: serve test lint imports types bench clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "trackplan needs Python >= 3.11 (set PYTHON=...)")'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

serve: $(STAMP)
	$(BIN)/trackplan serve --host 127.0.0.1 --port 8000

lint: $(STAMP)
	$(BIN)/ruff check .

# The layers of docs/architecture.md ([tool.importlinter] in pyproject.toml).
imports: $(STAMP)
	rm -rf $(IMPORT_TREE) && mkdir -p $(IMPORT_TREE)/trackplan
	cp trackplan/*.py $(IMPORT_TREE)/trackplan/
	for d in app planner control; do ln -s ../../../$$d $(IMPORT_TREE)/trackplan/$$d; done
	cd $(IMPORT_TREE) && PYTHONPATH=. ../bin/lint-imports --config ../../pyproject.toml

# mypy over planner/ and control/ ([tool.mypy] in pyproject.toml).
types: $(STAMP)
	$(BIN)/mypy

test: lint imports types
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m bench all

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache .hypothesis
