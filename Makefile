# md3d: `make demo` runs the demo, `make test` runs the tests (`make test-fast`: without the slow and
# multiprocess ones), `make app` serves the app, `make docs` builds the site into site/; all install into
# .venv on first use. TORCH_SPEC picks the torch build, e.g. on a CUDA machine:
#   make test TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
# Optional extras installed with md3d (pyproject.toml), e.g. EXTRAS=dev,deepspeed for the DeepSpeed tests,
# EXTRAS=dev,docs for `make docs`.
EXTRAS ?= dev
PY := $(VENV)/bin/python
STAMP := $(VENV)/.md3d-installed
# The stamp holds a checksum of pyproject.toml, EXTRAS and TORCH_SPEC: md3d is reinstalled when its
# dependencies change, not when a fresh clone or checkout merely gives pyproject.toml a newer timestamp.
DEPS_SUM := $(shell (cat pyproject.toml; echo '$(EXTRAS) $(TORCH_SPEC)') | cksum | cut -d' ' -f1)
INSTALLED_SUM := $(shell cat $(STAMP) 2>/dev/null)

.PHONY: install demo test test-fast bench lint app docs clean

install:
ifneq ($(DEPS_SUM),$(INSTALLED_SUM))
	bash scripts/install.sh "$(PYTHON)" "$(VENV)" "$(TORCH_SPEC)" "$(EXTRAS)"
	$(PY) -m md3d.pipeline.jit
	echo "$(DEPS_SUM)" > $(STAMP)
else
	@echo "md3d is installed in $(VENV) (pyproject.toml unchanged)"
endif

demo: install
	$(PY) sample.py

app: install
	$(PY) -m md3d.app

# The tests run in up to 4 pytest-xdist workers (one per core); PYTEST_ARGS adds options, e.g. PYTEST_ARGS=-n0 runs
# them in one process.
PYTEST_ARGS ?=
test: install
	$(PY) -m pytest -q -n auto --maxprocesses=4 $(PYTEST_ARGS)

test-fast: install
	$(PY) -m pytest -q -n auto --maxprocesses=4 -m "not slow and not multiprocess" $(PYTEST_ARGS)

bench: install
	for b in benchmarks/bench_*.py; do PYTHONUNBUFFERED=1 $(PY) $$b || exit 1; done

lint: install
	$(VENV)/bin/ruff check md3d tests benchmarks scripts *.py

docs: install
	@test -x $(VENV)/bin/mkdocs || { echo "error: mkdocs is not in $(VENV): make install EXTRAS=$(EXTRAS),docs" >&2; exit 2; }
	$(VENV)/bin/mkdocs build --strict

clean:
	rm -rf $(VENV) outputs multirun site
