# depthkey — two commands for a newcomer: `make demo` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
DEMO_PLATE := samples/studio.1001.exr
DEMO_OUT   := out/demo

# The add-on is also tested on the Blender LTS releases it supports, each in a venv of its own
# (bpy pins one Blender per install); these run the tests that import bpy.
LTS        := 42 45
LTS_TESTS  := tests/blender tests/test_layers.py tests/test_samples.py tests/test_import.py

.PHONY: demo test test-lts bench install install-test sample addon clean help

help:
	@echo "make demo    - create .venv, install depthkey, process the sample plate into $(DEMO_OUT)/"
	@echo "make test    - install the test extras (incl. Blender's bpy module) and run the whole suite,"
	@echo "               then the add-on's tests again on Blender 4.2 LTS and 4.5 LTS (bpy venvs .venv-blender42/45)"
	@echo "make bench   - run the benchmarks, results in benchmarks/results/"
	@echo "make sample  - re-render the sample plate with Blender (bpy) and the ToF simulator"
	@echo "make addon   - build the Blender extension zip into dist/ (bundles its wheels)"

$(VENV)/.created:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade "pip>=23.2"
	@touch $@

$(VENV)/.core: $(VENV)/.created pyproject.toml
	$(PIP) install --quiet -e .
	@touch $@

$(VENV)/.test: $(VENV)/.created pyproject.toml
	$(PIP) install --quiet -e ".[test]"
	@touch $@ $(VENV)/.core

.venv-blender%/.test: pyproject.toml
	$(PYTHON) -m venv .venv-blender$*
	.venv-blender$*/bin/python -m pip install --quiet --upgrade "pip>=23.2"
	.venv-blender$*/bin/python -m pip install --quiet -e ".[test-blender$*]"
	@touch $@

install: $(VENV)/.core
install-test: $(VENV)/.test

demo: $(VENV)/.core
	@mkdir -p $(DEMO_OUT)
	$(VENV)/bin/depthkey info $(DEMO_PLATE)
	$(VENV)/bin/depthkey process $(DEMO_PLATE) -o $(DEMO_OUT)/studio.1001.depthkey.exr \
		--near 1.2 --far 2.05 --preview $(DEMO_OUT)/studio.1001.preview.png
	$(VENV)/bin/depthkey info $(DEMO_OUT)/studio.1001.depthkey.exr
	@echo "demo results are in $(abspath $(DEMO_OUT))/ (open the preview PNG: RGB | upscaled depth | key)"

test: $(VENV)/.test
	$(PY) -m pytest -q
	$(MAKE) test-lts

test-lts: $(foreach v,$(LTS),.venv-blender$(v)/.test)
	@for v in $(LTS); do echo "add-on tests on bpy $$(.venv-blender$$v/bin/python -c 'import bpy; print(bpy.app.version_string)')"; \
		.venv-blender$$v/bin/python -m pytest -q -p no:cacheprovider $(LTS_TESTS) || exit 1; done

bench: $(VENV)/.test
	OMP_WAIT_POLICY=PASSIVE $(VENV)/bin/depthkey bench
	OMP_WAIT_POLICY=PASSIVE $(PY) benchmarks/bench_superpixel_upscale.py --seeds 11 12 --check-seeds 21 22 23 24
	OMP_WAIT_POLICY=PASSIVE $(PY) benchmarks/bench_temporal.py
	OMP_WAIT_POLICY=PASSIVE $(PY) benchmarks/bench_offset.py
	OMP_WAIT_POLICY=PASSIVE $(PY) benchmarks/bench_superpixels_speed.py --out benchmarks/results/superpixels_speed.md
	OMP_WAIT_POLICY=PASSIVE $(PY) benchmarks/bench_ers_crs_speed.py --out benchmarks/results/ers_crs_speed.md
	$(PY) benchmarks/bench_deep.py

sample: $(VENV)/.test
	$(PY) samples/make_sample.py --out samples

addon: $(VENV)/.test
	$(PY) blender_addon/build_extension.py --out-dir dist

clean:
	rm -rf out .pytest_cache build/addon dist
