# Two entry points for a fresh machine with Python 3.11 and pip:
#   make demo   the main job (headless, embedded defaults, bundled data)
#   make test   the whole test suite, notebooks included
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint lab bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/omnilab demo --out out

test: $(STAMP)
	$(BIN)/ruff check omnilab tests benchmarks notebooks
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check omnilab tests benchmarks notebooks

lab: $(STAMP)
	RERUN_NOTEBOOK_ASSET=serve-local $(BIN)/jupyter lab notebooks

bench: $(STAMP)
	for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache
