# ModalMorph: `make demo` runs the main job on the embedded data, `make test` runs every test.
# Both create their own virtual environment (.venv) on first use.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# The core's tests, run a second time on Debian's numpy 1.24 / scipy 1.10 (ParaView 5.11's stack).
CORE_TESTS := tests/test_gaussian.py tests/test_axial.py tests/test_modes.py tests/test_matching.py \
              tests/test_dynamics.py tests/test_morph.py tests/test_inputs.py tests/test_scale.py \
              tests/test_fuzz_api.py \
              tests/test_transitions.py tests/test_refine.py tests/test_morpher.py tests/test_threads.py \
              tests/test_plane.py

.PHONY: demo test test-pip test-debian test-paraview test-slicer test-mutation bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[demo,test]'
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/modalmorph demo -o modalmorph-demo

# ParaView's setup before the Debian run: python3-paraview brings the VTK 9.2 of that stack, so the
# core's tests that build their shapes with VTK (the drawn real cases) run on it too.
test: test-pip test-paraview test-debian test-slicer test-mutation

test-pip: $(VENV)/.installed
	$(PY) -m pytest -q tests --ignore=tests/slicer --ignore=tests/test_paraview.py --ignore=tests/test_paraview_labels.py

test-debian:
	sh tests/debian/setup.sh
	PYTHONPATH=python /usr/bin/python3 -m pytest -q -p no:cacheprovider $(CORE_TESTS)

test-paraview: $(VENV)/.installed
	sh tests/paraview/setup.sh
	MODALMORPH_REQUIRE_PARAVIEW=1 $(PY) -m pytest -q tests/test_paraview.py tests/test_paraview_labels.py

# Hand-written mutants of fem/, dynamics/ and the EM's tail (tests/mutation/run.py): green only if every one is killed.
test-mutation: $(VENV)/.installed
	$(PY) tests/mutation/run.py --jobs 2

test-slicer:
	bash tests/slicer/run.sh -q

bench: $(VENV)/.installed
	$(PY) bench/bench_core.py

clean:
	rm -rf $(VENV) build modalmorph-demo
