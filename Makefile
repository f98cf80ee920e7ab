# The README's two commands: `make demo` and `make test`. Both create .venv first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench lord-model clean

$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m harness.demo

test: $(STAMP)
	bash scripts/ci-deps
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check harness controllers style_models reports tests bench

bench: $(STAMP)
	$(BIN)/pip install --quiet -c constraints.txt -e '.[test,bench]'
	$(BIN)/python bench/sim_throughput.py
	$(BIN)/python bench/arbiters.py
	$(BIN)/python bench/batch_scaling.py
	$(BIN)/python bench/lord.py
	$(BIN)/python bench/fidelity.py

# the shipped LORD model (docs/style-model.md): records data/lord-persons and data/lord-population when missing, merges them, then trains
lord-model: $(STAMP)
	$(BIN)/python -m style_models.lord.pretrained

clean:
	rm -rf $(VENV) build *.egg-info
