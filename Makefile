# regsym: every target that needs Python depends on the virtual environment.
PY      := .venv/bin/python
REGSYM  := .venv/bin/regsym
MODEL   ?= helicopter

.PHONY: install derive test test-quick lint demo bench clean

install: .venv/.installed

# torch is pinned and installed first: a CPU wheel lies on disk, and letting pip
# resolve a bare `torch` would download a multi-GB CUDA build.
.venv/.installed: pyproject.toml
	python3 -m venv .venv
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[test,sweep]'
	touch $@

derive: install
	$(REGSYM) derive $(MODEL)

test: install
	$(PY) -m pytest tests

# the tests not marked slow (pyproject.toml: the slow marker), for the edit-test loop
test-quick: install
	$(PY) -m pytest tests -m "not slow"

# ruff (rules and format) and basedpyright, configured in pyproject.toml; .ci/run runs it first
lint: install
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/basedpyright -p pyproject.toml   # this project's settings, not a pyrightconfig.json above it

demo: install
	$(PY) -m regsym.cli.demo

bench: install
	$(PY) bench/run.py

clean:
	rm -rf .venv build *.egg-info
