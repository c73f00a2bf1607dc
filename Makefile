# One-command set-up: `make demo` and `make test` create .venv and install all they need.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out
BAGS   ?= bags/cache

.PHONY: setup demo test test-fast regress lint bench clean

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
	rm -rf $(OUT)/sine_closed_loop $(OUT)/paper_ramp_graph
	@echo "== the main job: closed loop on the wall clock, as a cell runs it (sine, 3 s)"
	$(VENV)/bin/gap-tracking launch --scenario sine --deployment single \
		--record $(OUT)/sine_closed_loop
	$(VENV)/bin/gap-tracking evaluate $(OUT)/sine_closed_loop \
		--plot $(OUT)/sine_closed_loop.png
	@echo "== regression: the paper's ramp in lock-step, Table 3"
	$(VENV)/bin/gap-tracking launch --bag $(BAGS)/paper_ramp --lockstep \
		--record $(OUT)/paper_ramp_graph
	$(VENV)/bin/gap-tracking evaluate $(OUT)/paper_ramp_graph --from 501 --to 1000 \
		--plot $(OUT)/paper_ramp_fig12_13.png

# Everything, in two passes: what judges no wall-clock figure on two workers (pytest-xdist:
# the cores, and the graph in lock-step), then the graph on the wall clock one test at a
# time, on a machine nothing else of the suite loads.
# Both passes run whatever the first gave; make fails if either did.
test: setup
	@rc=0; \
	$(PY) -m pytest -q -n 2 --dist loadgroup -m "not graph or lockstep" || rc=$$?; \
	$(PY) -m pytest -q -m "graph and not lockstep" || rc=$$?; \
	exit $$rc

# The cores, the CLI and the launcher's plan: no graph launched, no test over a second or two.
test-fast: setup
	$(PY) -m pytest -q -m "not slow and not graph and not lint"

regress: setup
	@mkdir -p $(OUT)
	$(VENV)/bin/gap-tracking regress bags/scenarios.yaml --workers 2 --json $(OUT)/regress.json \
		--junit $(OUT)/regress.xml

bench: setup
	$(PY) -m pip install --quiet -r requirements-bench.txt
	$(PY) -m pip install --quiet --no-deps particles
	$(VENV)/bin/gap-tracking bench
	$(VENV)/bin/gap-tracking bench --graph --loops 30
	$(VENV)/bin/gap-tracking bench --soak 10 --deployment cell --realtime
	$(PY) -m pytest -q test/test_bench.py --benchmark-enable --benchmark-columns=min,median,mean,ops

lint: setup
	$(PY) -m pytest -q -m lint

clean:
	rm -rf $(OUT) $(BAGS) build install log
