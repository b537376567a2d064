# Two entry points, each creating the virtual environment when it is absent:
#   make demo   install, then train SCALAR on Craftax-Classic (laptop CPU, no API key) and evaluate
#   make test   install, then lint and run the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
DEMO_GOAL ?= make_stone_pickaxe
# 1M frames per skill: the goal is at ~95% training success by then (at 2M it ends
# near 98%, for twice the wall time); a curve point every 500k frames
DEMO_FRAMES_PER_SKILL ?= 1000000
DEMO_EVAL_EVERY ?= 500000
DEMO_OUT ?= runs/demo-$(shell date +%Y%m%d-%H%M%S)
# pytest-xdist workers: compilations are single-threaded, so 2 workers keep 2 cores busy
TEST_WORKERS ?= 2

.PHONY: demo test test-experiments lint bench clean-venv

$(BIN)/.installed: pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit("Python >= 3.11 is required, found " + sys.version.split()[0]) if sys.version_info < (3, 11) else None'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

demo: $(BIN)/.installed
	$(BIN)/scalar train --env classic --goal $(DEMO_GOAL) --preset cpu --frames-per-skill $(DEMO_FRAMES_PER_SKILL) --eval-every $(DEMO_EVAL_EVERY) --out $(DEMO_OUT)
	$(BIN)/scalar eval $(DEMO_OUT) --episodes 256
	$(BIN)/scalar history $(DEMO_OUT)

test: $(BIN)/.installed
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/pytest -q -n $(TEST_WORKERS) --dist worksteal

test-experiments: $(BIN)/.installed
	SCALAR_TEST_EXPERIMENTS=all $(BIN)/pytest -q tests/experiments/test_paper_experiments.py

lint: $(BIN)/.installed
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

bench: $(BIN)/.installed
	$(BIN)/python benchmarks/throughput.py

clean-venv:
	rm -rf $(VENV)
