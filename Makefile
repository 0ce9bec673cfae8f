# Two commands on a fresh machine:  make demo  (the main job)  and  make test  (the whole suite).
# Each creates the virtual environment and installs what it needs, system packages included.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
SHARED_DATA := $(abspath ../shared/data)
# Point the dataset cache at ../shared/data when it exists (development machines and CI).
DATA_ENV := $(if $(wildcard $(SHARED_DATA)/falisse2019),GAITPREDICT_DATA=$(SHARED_DATA),)

.PHONY: demo test lint system-deps venv benchmarks clean

$(BIN)/.installed: pyproject.toml setup.py requirements.lock src/gaitpredict/_native.c
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c requirements.lock torch==2.13.0
	$(BIN)/pip install -q -c requirements.lock -e ".[train,cluster,dev,serve]"
	touch $@

venv: $(BIN)/.installed

# A C compiler (src/gaitpredict/_native.c; optional, numpy kernels without it), offscreen rendering
# (EGL / OSMesa) and Chromium for the report's browser test.
SYSTEM_PACKAGES := gcc chromium libosmesa6 libegl1 libgl1-mesa-dri
system-deps:
	@if ! dpkg -s $(SYSTEM_PACKAGES) >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(SYSTEM_PACKAGES); \
	  else echo "system-deps: run as root (or sudo make system-deps) to install $(SYSTEM_PACKAGES)"; fi; \
	fi

demo: system-deps venv
	$(BIN)/gaitpredict predict

test: system-deps venv
	$(BIN)/ruff check src tests benchmarks
	$(DATA_ENV) $(BIN)/python -m pytest -q tests

lint: venv
	$(BIN)/ruff check src tests benchmarks

benchmarks: venv
	$(BIN)/python benchmarks/simulate.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/predict.py

clean:
	rm -rf $(VENV) runs
