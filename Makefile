# make run   - set everything up (.venv) and run the main job (ARGS="-p episodes:=20" passes parameters)
# make test  - set everything up and run the whole test suite
# make bench - the benchmarks (figures to docs/)
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup run test bench clean
setup:
	@./scripts/bootstrap.sh

# make run ARGS="-p episodes:=20 -p seed:=3"   (the learner's parameters)
ARGS ?=
run: setup
	$(PY) -m ballcup_ros learner $(if $(strip $(ARGS)),--ros-args $(ARGS))

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) build install log .pytest_cache
