# Fresh machine: `make demo` or `make test`; both create/update .venv first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PKGS := ros2_ws/src/ecat_arm_core ros2_ws/src/ecat_arm
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: install demo test lint bench perf clean mutate

install: $(STAMP)

# Re-runs only when the pins or the package manifests change.
$(STAMP): requirements.txt $(foreach p,$(PKGS),$(p)/setup.py $(p)/package.xml)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 $(foreach p,$(PKGS),-e $(p))
	touch $@

demo: install
	$(BIN)/ecat-arm bench all --out reports/latest
	@echo "report: reports/latest/report.md"

test: install
	$(BIN)/python -m pytest

lint: install
	$(BIN)/ruff check ros2_ws/src tests
	$(BIN)/mypy

# Mutation testing of the core algorithm modules (docs/testing.md): a fresh copy in .mutation/,
# every mutant, the report in reports/mutation/survivors.md. Not part of `make test`.
MUTATE_WORKERS ?= 2
mutate: install
	$(BIN)/python scripts/mutate.py --workers $(MUTATE_WORKERS)

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log reports
