# make run       - set everything up (.venv) and run the main job (ARGS="-p episodes:=20" passes parameters)
# make test      - set everything up and run the whole test suite (what CI runs)
# make test-fast - the fast tier without its slow tests: no ROS, no other process, no real-time loop (while working)
# make bench     - the benchmarks (figures to docs/)
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup run test test-fast bench clean
setup:
	@./scripts/bootstrap.sh

# make run ARGS="-p episodes:=20 -p seed:=3"   (the learner's parameters)
ARGS ?=
run: setup
	$(PY) -m ballcup_ros learner $(if $(strip $(ARGS)),--ros-args $(ARGS))

# TEST_ARGS="-k replay" passes pytest arguments; WORKERS=1 runs the parallel phase in one process
TEST_ARGS ?=
WORKERS ?=
test: setup
	$(PY) scripts/run_suite.py $(if $(WORKERS),--workers $(WORKERS)) $(TEST_ARGS)

test-fast: setup
	$(PY) scripts/run_suite.py --fast $(if $(WORKERS),--workers $(WORKERS)) $(TEST_ARGS)

bench: setup
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) build install log .pytest_cache
