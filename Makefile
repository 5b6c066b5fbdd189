# Set-up and the two entry points. Each target creates the venv and installs the pinned
# requirements on first use (Python 3.11; nothing else needs to be installed).
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= out

.PHONY: demo test bench venv clean

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "need Python 3.11, got " + sys.version' 
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet -r requirements.txt
	touch $@

demo: venv
	$(PY) -m ehcascade_ros.demo --out $(OUT)

test: venv
	$(PY) -m pytest -q

bench: venv
	$(PY) test/bench_inprocess.py

clean:
	rm -rf build install log $(OUT)
