# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plots,ray]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/hil run --out run.mcap --summary run.json
	@echo "summary: run.json; replay: $(BIN)/hil replay run.mcap (or --save run.rrd without a display)"

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/hil bench

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
