# Set-up and the two entry points. Each target creates the venv and installs the pinned
# requirements on first use (Python 3.11; nothing else needs to be installed), then builds the
# package with colcon into install/ the way a Jazzy workspace is built (the venv holding the ROS
# wheels is the underlay on AMENT_PREFIX_PATH).
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= out
UNDERLAY := $(abspath $(VENV))

.PHONY: demo test bench bench-identify bench-structural bench-layout soak fuzz docs install venv clean

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "need Python 3.11, got " + sys.version'
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet -r requirements.txt
	touch $(VENV)/COLCON_IGNORE $@

install: venv
	AMENT_PREFIX_PATH=$(UNDERLAY) $(VENV)/bin/colcon --log-base log build --paths . \
		--build-base build --install-base install --event-handlers console_direct- summary-

demo: install
	$(PY) -m ehcascade_ros.tools.demo --out $(OUT) --install install

# -rs: a skipped test is listed with its reason at the end (the full-disk test needs root); the
# session's own end is checked too (conftest writes it): a test that ended pytest with status 0
# must not pass the run
FIGURES := $(abspath $(OUT))/test-figures
test: install
	EHCASCADE_FIGURES=$(FIGURES) $(PY) -m pytest -q -rs
	@test -f $(FIGURES)/session-finished.json || { echo 'make test: pytest exited before its' \
		'session finished (a test ended the process; the last test started is the one above)' >&2; \
		exit 1; }

# (both run; a missed target in either fails it)
bench: install
	$(PY) test/bench.py; a=$$?; $(PY) test/bench_identify.py && exit $$a

# identification: its speed on a rig recording, its accuracy and intervals over 20 perturbed
# plants, the cascade designed from what it identified
bench-identify: install
	$(PY) test/bench_identify.py

# the controllers on rigs outside their model (core/montecarlo.py's structural spread): figures
# beside their targets, exit 1 on a miss
bench-structural: install
	$(PY) test/bench_structural.py

# the floor of a separate-process graph here: bare rclpy nodes with the graph's message pattern
bench-layout: install
	$(PY) test/bench_layout.py

# 10 minutes of the composed rig in real time with recording and live tuning: prints its figures
# and exits non-zero naming each target it missed
soak: install
	$(PY) test/soak.py

# the fuzzing tests at full counts: 1,000 damaged files and 20,000 malformed messages a node
# (make test runs 100 damaged files and 600 malformed messages a node of the same seeded streams)
fuzz: install
	EHCASCADE_FUZZ_FILES=1000 EHCASCADE_FUZZ_MESSAGES=20000 $(PY) -m pytest -q -s -p no:warnings \
		test/test_fuzz_files.py test/test_fuzz_messages.py test/test_fuzz_params.py

# the manual (doc/, Markdown read by myst-parser) as HTML into $(OUT)/docs, warnings as errors; its
# own venv (doc/requirements.txt), as the package does not need Sphinx
DOCS_VENV ?= .venv-docs
docs: $(DOCS_VENV)/.installed
	$(DOCS_VENV)/bin/sphinx-build -W --keep-going -q -b html doc $(OUT)/docs

$(DOCS_VENV)/.installed: doc/requirements.txt
	$(PYTHON) -m venv $(DOCS_VENV)
	$(DOCS_VENV)/bin/pip install --quiet -r doc/requirements.txt
	touch $(DOCS_VENV)/COLCON_IGNORE $@

clean:
	rm -rf build install log $(OUT)
