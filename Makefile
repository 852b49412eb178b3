# The two commands of the README: `make demo` and `make test` (each creates .venv when missing).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
INSTALLED := $(VENV)/.formation_ros-installed
SOURCES := $(shell find formation_ros config resource -type f -not -name '*.pyc') \
           setup.py setup.cfg package.xml

.PHONY: demo test bench venv clean

venv: $(INSTALLED)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check pip==25.3

# Pinned dependencies (requirements-dev.txt: the package's own, requirements.txt, and what its
# tests need), then this package installed non-editable (so its ament index marker,
# package.xml and config/ land in the venv's share/).
$(INSTALLED): $(BIN)/python requirements.txt requirements-dev.txt $(SOURCES)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --force-reinstall .
	rm -rf build formation_ros.egg-info
	touch $@

demo: $(INSTALLED)
	$(BIN)/formation run config/wedge.yaml --layout robot --report

test: $(INSTALLED)
	$(BIN)/pytest

bench: $(INSTALLED)
	$(BIN)/formation bench

clean:
	rm -rf $(VENV) build install log runs formation_ros.egg-info
