# The README's two commands. Both create .venv on first use and install the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# import-linter and mypy find a package's modules by its folder, but the folders app/, planner/
# and control/ install as trackplan.app, ... through setuptools' package-dir mapping (an
# editable install serves them through an import hook neither tool follows). This tree lays
# them out as installed (symlinks), so both tools see the real imports across modules.
IMPORT_TREE := $(VENV)/import-tree

.PHONY: serve test lint imports types bench clean $(IMPORT_TREE)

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

$(IMPORT_TREE): $(STAMP)
	rm -rf $(IMPORT_TREE) && mkdir -p $(IMPORT_TREE)/trackplan
	for d in app planner control; do ln -s ../../../$$d $(IMPORT_TREE)/trackplan/$$d; done

# The layers of docs/architecture.md ([tool.importlinter] in pyproject.toml).
imports: $(IMPORT_TREE)
	cp trackplan/*.py $(IMPORT_TREE)/trackplan/
	cd $(IMPORT_TREE) && PYTHONPATH=. ../bin/lint-imports --config ../../pyproject.toml

# mypy over planner/ and control/ ([tool.mypy] in pyproject.toml), as trackplan.planner and
# trackplan.control, so calls across modules are checked against the real signatures.
types: $(IMPORT_TREE)
	cp trackplan/*.py $(IMPORT_TREE)/trackplan/
	cd $(IMPORT_TREE) && ../bin/mypy --config-file ../../pyproject.toml \
	  --cache-dir ../mypy-cache trackplan/planner trackplan/control

test: lint imports types
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m bench all

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache .hypothesis
