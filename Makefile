# Two commands get a newcomer from clone to result: `make quickstart` and `make test`.
# Both create (or reuse) the virtual environment .venv in this checkout from requirements/lock.txt.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv quickstart demo test test-fast lock clean

$(STAMP): requirements/lock.txt requirements/no-deps.txt pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24"
	$(BIN)/python -m pip install --quiet -r requirements/lock.txt
	$(BIN)/python -m pip install --quiet --no-deps -r requirements/no-deps.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $@

venv: $(STAMP)

# The bench's quick start: seven objectives on the Three-Legged Ant -> runs/bench/quickstart/table.md
quickstart: $(STAMP)
	$(BIN)/mpo bench recipes/mujoco/quickstart.yaml

demo: $(STAMP)
	$(BIN)/mpo demo

test: $(STAMP)
	$(BIN)/python -m pytest

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

# Re-resolve the direct pins in a scratch venv and freeze the result into the lock file.
lock:
	rm -rf /tmp/mpo-lock && $(PYTHON) -m venv /tmp/mpo-lock
	/tmp/mpo-lock/bin/python -m pip install --quiet -r requirements/direct.txt
	{ head -n 2 requirements/lock.txt; /tmp/mpo-lock/bin/python -m pip freeze | sed 's/^torch==\(.*\)+cpu$$/torch==\1/'; \
	  /tmp/mpo-lock/bin/python -m pip freeze --all | grep '^setuptools=='; } > requirements/lock.txt.new
	mv requirements/lock.txt.new requirements/lock.txt

clean:
	rm -rf $(VENV) runs/demo runs/bench/quickstart
