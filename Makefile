# solidsph: `make serve` starts the workbench, `make test` runs the test suite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: serve test test-slow lint clean warm

# installing also byte-compiles the sources and compiles every preset's kernels into numba's cache (solver/warm.py, 1-4 min
# once), so that the first `solidsph run` or Run press starts stepping in seconds
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	# byte-compiled sources: an editable install writes none, and where PYTHONDONTWRITEBYTECODE
	# is set (this machine) every process would compile ~46 modules again (0.13-0.18 s a run)
	$(PY) -m compileall -q solver presets app
	$(PY) -m solver.warm || echo "warning: warming the numba cache failed (see above); the first run compiles instead"
	touch $(STAMP)

# re-warm after editing the solver (numba recompiles a kernel whose source file changed)
warm: $(STAMP)
	$(PY) -m solver.warm

# the workbench on http://$(HOST):$(PORT)/ (3-D view on PORT+1): make serve PRESET=bending_column
PRESET ?= twisting_column
HOST ?= 127.0.0.1
PORT ?= 8080

serve: $(STAMP)
	$(VENV)/bin/solidsph serve $(PRESET) --host $(HOST) --port $(PORT)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check solver app presets tests

clean:
	rm -rf $(VENV) build *.egg-info
