# The README's two commands. Both create .venv on first use and install the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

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

# trackplan/app, trackplan/planner and trackplan/control are symlinks to the top-level folders,
# so the tree is laid out as installed and both tools see trackplan.* from the repository root.

# The layers of docs/architecture.md ([tool.importlinter] in pyproject.toml).
imports: $(STAMP)
	$(BIN)/lint-imports

# mypy over planner/ and control/ ([tool.mypy] in pyproject.toml), as trackplan.planner and
# trackplan.control, so calls across modules are checked against the real signatures.
types: $(STAMP)
	$(BIN)/mypy trackplan/planner trackplan/control

test: lint imports types
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m bench all

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache .hypothesis
