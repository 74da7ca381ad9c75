# teleop-drake. `make run` sets up and runs the main job; `make test` runs the tests.
# PYTHON=/path/to/python3.12 picks the interpreter; SCENARIO picks the run (default experiment3);
# RUN_ARGS passes options to it.
SCENARIO ?= experiment3
.PHONY: setup run test bench lint diagram

setup:
	@PYTHON="$(PYTHON)" scripts/setup.sh

run: setup
	.venv/bin/teleop-drake run $(SCENARIO) $(RUN_ARGS)

test: setup
	.venv/bin/pytest $(TEST_ARGS)

bench: setup
	.venv/bin/teleop-drake bench

lint: setup
	.venv/bin/ruff check teleop_drake tests notebooks benchmarks
	.venv/bin/ruff format --check teleop_drake tests notebooks benchmarks
