PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: install venv-test test lint demo bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .

venv-test: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'

lint: venv-test
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy src

test: lint
	$(BIN)/pytest -q -n auto --dist loadfile

# simulate the boulevard survey, run the whole pipeline, evaluate it against the truth, and write
# the report (products/report/index.html, its path printed last)
demo: install
	$(BIN)/mobilemap demo --out demo

# the bench extra adds pyins (python-ins), the reference filter of the drive benchmarks
bench: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python benchmarks/io_bench.py
	$(BIN)/python benchmarks/bench_sim.py
	$(BIN)/python benchmarks/georef_bench.py
	$(BIN)/python benchmarks/bench_trajectory.py
	$(BIN)/python benchmarks/drive_outages.py
	$(BIN)/python benchmarks/filter_bench.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
