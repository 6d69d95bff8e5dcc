# episervo — the two commands a new user needs: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= runs/demo

.PHONY: demo test venv bench sweep clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/episervo simulate --scenario paper --out $(OUT)

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_controller.py --out benchmarks/results
	$(BIN)/python benchmarks/bench_render_track.py --out benchmarks/results

sweep: $(STAMP)
	$(BIN)/episervo sweep --scenario paper --starts 200 --out runs/sweep

clean:
	rm -rf $(VENV) runs .pytest_cache
