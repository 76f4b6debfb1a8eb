# The two commands of the README. Both bootstrap .venv on first use, with the
# exact versions of requirements.lock (refresh it with `make lock`).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
# pip's own progress bars on a terminal (the first install takes minutes);
# --quiet in CI logs and pipes, where the bars would be noise. Tested in the
# recipe's own shell (make's $(shell) and $$(...) have a pipe as stdout)
PIP_QUIET := if [ -t 1 ]; then q=; else q=--quiet; fi;

.PHONY: bench test test-vcan fuzz lock clean

$(STAMP): pyproject.toml $(LOCK)
	@echo "setting up $(VENV): about 65 packages from $(LOCK) (1-3 minutes on first use)"
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(PIP_QUIET) $(BIN)/python -m pip install $$q -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m pip check
	touch $(STAMP)

bench: $(STAMP)
	$(BIN)/drive-emulator bench --scenario paper-test2 --preset default

# tools/install-browser.sh: headless Chromium for the report.html browser test
# (apt-get, softly: nothing when installed, one line when it cannot)
test: $(STAMP)
	bash tools/install-browser.sh
	$(BIN)/python -m pytest -q

# The guest's own time limit (RUN_WITH_VCAN_TIMEOUT) is set for a busy machine:
# the suite takes about 20 minutes in an idle guest and three times that when
# the machine is shared (two guests at once, CPU-bound jobs beside it).
VCAN_TIMEOUT ?= 4200
test-vcan: $(STAMP)
	RUN_WITH_VCAN_TIMEOUT=$${RUN_WITH_VCAN_TIMEOUT:-$(VCAN_TIMEOUT)} bash tools/run-with-vcan.sh $(BIN)/python -m pytest -q -m vcan tests/bench/test_vcan.py tests/bench/test_vcan_bench.py tests/bench/test_vcan_attacks.py tests/bench/test_vcan_live.py tests/bench/test_vcan_connect_ecu.py

# Coverage-guided fuzzing (fuzz/README.md): FUZZ_SECONDS per harness, then
# FUZZ_FRAMES mutated frames through the uninstrumented ECU core.
FUZZ_SECONDS ?= 120
FUZZ_FRAMES ?= 1000000
fuzz: $(STAMP)
	$(BIN)/python -m pip install --quiet -r requirements-fuzz.lock
	bash tools/fuzz.sh $(FUZZ_SECONDS) $(FUZZ_FRAMES)

# Re-resolve every dependency from pyproject.toml's ranges in a scratch
# environment and write the exact versions to requirements.lock. The mf4 extra
# (asammdf) is locked too, so that make test runs the MF4 round trip.
lock:
	rm -rf $(VENV)-lock
	$(PYTHON) -m venv $(VENV)-lock
	$(VENV)-lock/bin/python -m pip install --quiet --upgrade pip
	$(VENV)-lock/bin/python -m pip install --quiet '.[test,mf4]'
	{ sed -n '1,3p' $(LOCK); $(VENV)-lock/bin/python -m pip freeze --exclude-editable | grep -v '^drive-hil-bench'; } > $(LOCK).new
	mv $(LOCK).new $(LOCK)
	rm -rf $(VENV)-lock build

clean:
	rm -rf $(VENV) runs
