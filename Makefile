# episervo — the two commands a new user needs: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= runs/demo

.PHONY: demo demo-inprocess test test-fast lint venv bench sweep clean bytecode

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# the project's own bytecode, written once: with PYTHONDONTWRITEBYTECODE set (as on many CI
# machines) every node, CLI call and test child would otherwise compile episervo from source
# at each start (0.15-0.2 s of CPU each, hundreds of starts in `make test`)
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q episervo sim services

demo: $(STAMP) bytecode
	$(BIN)/episervo launch deploy/sim.toml --out $(OUT) --record $(OUT)/session.mcap
	$(BIN)/episervo report $(OUT)/session.mcap -o $(OUT)/report
	@$(BIN)/python -c "import json; m = json.load(open('$(OUT)/metrics.json')); print('paper scenario over Zenoh (lockstep): verdict', m['verdict'], '- ground truth: position error %.4f m, heading error %+.4f deg,' % (m['position_error_m'], m['heading_error_deg']), 'converged' if m['converged'] else 'NOT converged', '(tolerance %g m, %g deg)' % (m['tolerance']['position_m'], m['tolerance']['heading_deg']))"

demo-inprocess: $(STAMP)
	$(BIN)/episervo simulate --scenario paper --features rendered --out $(OUT)-inprocess

# both cores: two pytest workers (three gave no steady gain: every test ran slower, 1083
# worker-seconds against 702), each test file on one worker (a file's multi-process tests
# run one after another, as their network namespaces and fixtures expect), the longest
# files first (tests/schedule.py), so that neither worker runs a long one alone at the end
test: $(STAMP) lint bytecode
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder

# the fast tier: the tests that run in this process alone (unit, property, in-process
# scenario runs), no child process and no Zenoh session (tests/conftest.py holds the line)
test-fast: $(STAMP) bytecode
	$(BIN)/python -m pytest -q -n 2 -m "not multiprocess and not slow"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_controller.py --out benchmarks/results
	$(BIN)/python benchmarks/bench_render_track.py --out benchmarks/results
	$(BIN)/python benchmarks/bench_pipeline_latency.py --out benchmarks/results

sweep: $(STAMP)
	$(BIN)/episervo sweep --scenario paper --starts 200 --out runs/sweep

clean:
	rm -rf $(VENV) runs .pytest_cache
