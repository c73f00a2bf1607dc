# One-command set-up: `make demo` and `make test` create .venv and install all they need.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out
BAGS   ?= bags/cache

.PHONY: setup demo test lint bench clean

$(STAMP): requirements-dev.txt setup.py
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

setup: $(STAMP)

$(BAGS)/paper_ramp: | $(STAMP)
	@mkdir -p $(BAGS)
	$(VENV)/bin/gap-tracking synth --scenario paper_ramp --out $@

demo: setup $(BAGS)/paper_ramp
	@mkdir -p $(OUT)
	$(VENV)/bin/gap-tracking reference $(BAGS)/paper_ramp

test: setup
	$(PY) -m pytest -q

lint: setup
	$(PY) -m pytest -q -m lint

clean:
	rm -rf $(OUT) $(BAGS) build install log
