# Two entry points for a fresh machine with Python 3.11 and pip:
#   make demo   the main job (headless, embedded defaults, bundled data)
#   make test   the whole test suite, notebooks included
#   make lab    JupyterLab on notebooks/: make lab HOST=0.0.0.0 PORT=8890 LAB_ARGS=--no-browser
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

# make lab: address, port and any other JupyterLab options; --allow-root added when run as root
# (containers, robot computers). Notebooks saved from this Lab are stored without outputs
# (omnilab.nbstrip's pre-save hook), so autosave never leaves tracked files modified. A kernel's
# websocket is never closed for a late ping answer: a browser busy taking in a viewer's data on a
# loaded laptop answers late, and the messages in flight would be lost.
HOST     ?= 127.0.0.1
PORT     ?= 8888
LAB_ARGS ?=
ROOT_ARG := $(if $(filter 0,$(shell id -u 2>/dev/null)),--allow-root,)

.PHONY: demo test lint lab strip bench browser-test full-notebooks clean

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

# The "official Jupyter news?" toast would cover the lower right of every notebook: off in this venv.
lab: $(STAMP)
	$(BIN)/jupyter labextension disable --level=sys_prefix "@jupyterlab/apputils-extension:announcements" >/dev/null
	RERUN_NOTEBOOK_ASSET=serve-local $(BIN)/jupyter lab --ServerApp.root_dir=notebooks \
	  --ServerApp.ip=$(HOST) --ServerApp.port=$(PORT) $(ROOT_ARG) \
	  --ContentsManager.pre_save_hook=omnilab.nbstrip.pre_save_hook \
	  --ServerApp.websocket_ping_timeout=0 $(LAB_ARGS)

# Rewrite notebooks saved some other way (plain jupyter, an editor) in their stored form.
strip: $(STAMP)
	$(BIN)/python -m omnilab.nbstrip notebooks/*.ipynb

# Every notebook in JupyterLab + Chromium (needs: apt-get install chromium; the browser extra).
browser-test: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,browser]"
	$(BIN)/python -m pytest -q -rA -n 2 tests/browser  # -rA: each notebook's phases and slowest cells

# Every notebook headless at full length (OMNILAB_TESTING unset).
full-notebooks: $(STAMP)
	$(BIN)/python -m pytest -q tests/full

bench: $(STAMP)
	for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache
