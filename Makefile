# make run   - set up the virtual environment (first use) and start the ground station with
#              the demo mission (console at http://127.0.0.1:8000/, token printed at start)
# make demo  - fly the demo mission on the command line and write its products to out/
# make test  - set up the virtual environment and Debian's chromium (first use), run the tests
PY ?= python3
CHROMIUM := /usr/bin/chromium
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run demo test bench eval clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

# the browser test drives Debian's chromium (Playwright cannot download a browser here)
$(CHROMIUM):
	$(SUDO) apt-get update -q
	$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium

run: $(STAMP)
	$(BIN)/python -m server --demo rockfield

demo: $(STAMP)
	$(BIN)/python -m navcore run missions/rockfield.yaml --out out/rockfield
	@echo "products in out/rockfield (landing.png, sites.json, summary.json, ...)"

test: $(STAMP) $(CHROMIUM)
	$(BIN)/python -m pytest -q -n 2
	node --test frontend/tests/

bench: $(STAMP)
	$(BIN)/python -m navcore bench
	$(BIN)/python -m server.bench

eval: $(STAMP)
	$(BIN)/python -m navcore eval rocks --flights 140 --out out/eval_rocks
	$(BIN)/python -m navcore eval cellsize --out out/eval_cellsize

clean:
	rm -rf $(VENV) out
