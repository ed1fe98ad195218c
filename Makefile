# md3d: `make demo` runs the demo, `make test` runs the tests; both install into .venv on first use.
# TORCH_SPEC picks the torch build, e.g. on a CUDA machine:
#   make test TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
PY := $(VENV)/bin/python
STAMP := $(VENV)/.md3d-installed

.PHONY: install demo test bench lint clean

install: $(STAMP)

$(STAMP): pyproject.toml
	bash scripts/install.sh "$(PYTHON)" "$(VENV)" "$(TORCH_SPEC)"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) sample.py

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done

lint: $(STAMP)
	$(VENV)/bin/ruff check md3d tests benchmarks *.py

clean:
	rm -rf $(VENV) outputs multirun
