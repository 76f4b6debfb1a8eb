# The two commands of the README. Both bootstrap .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: bench test test-vcan clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

bench: $(STAMP)
	$(BIN)/drive-emulator bench --scenario paper-test2 --preset default

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-vcan: $(STAMP)
	bash tools/run-with-vcan.sh $(BIN)/python -m pytest -q -m vcan tests/bench/test_vcan.py tests/bench/test_vcan_bench.py

clean:
	rm -rf $(VENV) runs
