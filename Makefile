# make run   - set up the virtual environment (first use) and fly the demo mission
# make test  - set up the virtual environment (first use) and run the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench eval clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/python -m navcore run missions/rockfield.yaml --out out/rockfield
	@echo "products in out/rockfield (landing.png, sites.json, summary.json, ...)"

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

bench: $(STAMP)
	$(BIN)/python -m navcore bench

eval: $(STAMP)
	$(BIN)/python -m navcore eval rocks --flights 140 --out out/eval_rocks
	$(BIN)/python -m navcore eval cellsize --out out/eval_cellsize

clean:
	rm -rf $(VENV) out
