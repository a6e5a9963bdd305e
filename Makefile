# Two commands do the whole set-up on a fresh machine:
#   make demo   the main job        make test   ruff + mypy + the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml scripts/system-deps.sh
	./scripts/system-deps.sh
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[cli,scene,nodes,ur,cluster,ui,dev]'
	touch $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=egl $(BIN)/eyefuse demo --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts examples
	$(BIN)/mypy src

test: lint
	MUJOCO_GL=egl $(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_table1.py

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
