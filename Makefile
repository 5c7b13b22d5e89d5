# make run   - set up the virtual environment (first use) and start the ground station with
#              the demo mission (console at http://127.0.0.1:8000/, token printed at start)
# make demo  - fly the demo mission on the command line and write its products to out/
# make test  - set up the virtual environment (first use) and run the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run demo test bench eval clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/python -m server --demo rockfield

demo: $(STAMP)
	$(BIN)/python -m navcore run missions/rockfield.yaml --out out/rockfield
	@echo "products in out/rockfield (landing.png, sites.json, summary.json, ...)"

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2
	@if command -v node >/dev/null 2>&1; then node --test frontend/tests/; \
	else echo "node not found: console logic tests (frontend/tests) skipped"; fi

bench: $(STAMP)
	$(BIN)/python -m navcore bench
	$(BIN)/python -m server.bench

eval: $(STAMP)
	$(BIN)/python -m navcore eval rocks --flights 140 --out out/eval_rocks
	$(BIN)/python -m navcore eval cellsize --out out/eval_cellsize

clean:
	rm -rf $(VENV) out
