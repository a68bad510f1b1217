# The two set-up commands are `make demo` and `make test`; both build .venv first.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The Blender tier runs again on the oldest supported Blender, 4.5 LTS, from its own wheel.
VENV45 := .venv45
STAMP45 := $(VENV45)/.installed

.PHONY: venv test test-core test-gpu test-blender test-blender-45 demo bench addon lint format clean

venv: $(STAMP)

$(STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	touch $(STAMP)

# pytest exits 5 when it collects nothing (e.g. a tier filtered away): say so, do not fail.
test: venv
	$(PY) -m pytest tests -q; status=$$?; \
	if [ $$status -eq 5 ]; then echo "pytest: no tests collected"; exit 0; fi; exit $$status

$(STAMP45): requirements.txt
	$(PYTHON) -m venv $(VENV45)
	$(VENV45)/bin/python -m pip install --quiet --upgrade pip
	grep -v '^bpy==' requirements.txt > $(VENV45)/requirements.txt
	$(VENV45)/bin/python -m pip install --quiet bpy==4.5.17 -r $(VENV45)/requirements.txt
	touch $(STAMP45)

test-blender-45: $(STAMP45)
	PYTHONPATH=. $(VENV45)/bin/python -m pytest tests/blender -q -p no:cacheprovider

test-core: venv
	$(PY) -m pytest tests/core -q

test-gpu: venv
	$(PY) -m pytest tests/gpu -q

test-blender: venv
	$(PY) -m pytest tests/blender -q

demo: venv
	mkdir -p out
	$(PY) -m blender_viewsel evaluate data/tooth.nrrd --tf 0.4:0,0.6:0.6,1:0.9 --partitions 5 \
		--json out/result.json --blend out/demo.blend --render out/stills --map out/view_sphere.png \
		--resolution 128 --samples 8

bench: venv
	$(PY) bench/bench_pipeline.py
	$(PY) bench/bench_backends.py
	$(PY) bench/bench_timevarying.py

addon: venv
	$(PY) build_addon.py

lint: venv
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: venv
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

clean:
	rm -rf out build dist
