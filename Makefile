# The two set-up commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install demo test bench lint clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) (set PYTHON=...)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@# one OpenCV distribution only: a venv made before the switch to the contrib build is mended
	if $(BIN)/python -m pip show -q opencv-python-headless >/dev/null 2>&1; then \
	  $(BIN)/python -m pip uninstall -y -q opencv-python-headless opencv-contrib-python; fi
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/pfmocap demo --out demo_out

# one BLAS thread: the small SVDs of the body fit thrash with several on 2 cores
test: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest

bench: install
	$(BIN)/pfmocap bench likelihood
	$(BIN)/pfmocap bench strategies --out bench_out

lint: install
	$(BIN)/ruff check src tests

clean:
	rm -rf $(VENV) demo_out bench_out .pytest_cache
