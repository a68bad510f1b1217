# The two set-up commands are `make demo` and `make test`. They use the Python 3.13 line (Blender 5.1 to 5.3:
# bpy 5.3.1, numpy 2.x) in .venv, built from requirements.txt the first time. `make test-py311` runs the suite on
# the Python 3.11 line (Blender 4.5 LTS and 5.0: bpy 4.5.17, numpy 1.26) in .venv311, from requirements-py311.txt.
#
# Another Blender: BPY picks the bpy wheel, VENV where it goes, PYTHON the interpreter of its Python line, e.g.
#     make test BPY=5.2.4 VENV=.venv52                      (Blender 5.2 LTS, Python 3.13)
#     make test-py311 BPY=5.0.1                             (Blender 5.0, Python 3.11)
#     make test PYTHON=/opt/python3.13/bin/python3.13       (a Python 3.13 that is not found by itself)

# A Python 3.13 that really runs (a pyenv shim on PATH may refuse): tools/find_python.sh tries each candidate.
ifneq ($(origin PYTHON),command line)
PYTHON := $(shell tools/find_python.sh 3.13)
ifeq ($(PYTHON),)
$(info make: no working Python 3.13 found: using the Python 3.11 line (Blender 4.5 LTS, bpy 4.5.17) in .venv311)
PYTHON := $(shell tools/find_python.sh 3.11)
VENV ?= .venv311
REQUIREMENTS ?= requirements-py311.txt
endif
endif
VENV ?= .venv
REQUIREMENTS ?= requirements.txt
BPY ?= $(shell sed -n 's/^bpy==//p' $(REQUIREMENTS))
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-bpy-$(BPY)
PYTHON311 = $(shell tools/find_python.sh 3.11)

# Every bpy process gets a fresh, private Blender user folder, removed afterwards: never ~/.config/blender.
# (pytest makes its own in tests/conftest.py.)
SANDBOX = unset BLENDER_USER_CONFIG BLENDER_USER_SCRIPTS BLENDER_USER_EXTENSIONS BLENDER_USER_DATAFILES; \
	export BLENDER_USER_RESOURCES="$$(mktemp -d "$${TMPDIR:-/tmp}/viewsel-blender-user.XXXXXX")"; trap 'rm -rf "$$BLENDER_USER_RESOURCES"' EXIT;

# pytest exits 5 when it collects nothing (e.g. a tier filtered away): say so, do not fail.
define pytest
	$(PY) -m pytest $(1) -q -p no:cacheprovider; status=$$?; \
	if [ $$status -eq 5 ]; then echo "pytest: no tests collected"; exit 0; fi; exit $$status
endef

.PHONY: venv venv-py311 test test-py311 test-core test-gpu test-blender test-package demo bench addon lint format clean

venv: $(STAMP)

$(STAMP): $(REQUIREMENTS)
	@test -n "$(PYTHON)" || { echo "make: no working Python 3.13 or 3.11 found; name one: make PYTHON=..."; exit 1; }
	$(PYTHON) -m venv $(VENV)
	grep -v '^bpy==' $(REQUIREMENTS) > $(VENV)/requirements.txt
	$(PY) -m pip install --quiet "bpy==$(BPY)" -r $(VENV)/requirements.txt
	rm -f $(VENV)/.installed-bpy-*
	touch $(STAMP)

test: venv
	$(call pytest,tests)

# The same on the Python 3.11 line.
LINE311 = PYTHON="$(PYTHON311)" VENV=.venv311 REQUIREMENTS=requirements-py311.txt

venv-py311:
	$(MAKE) venv $(LINE311)

test-py311:
	$(MAKE) test $(LINE311)

test-core: venv
	$(call pytest,tests/core)

test-gpu: venv
	$(call pytest,tests/gpu)

test-blender: venv
	$(call pytest,tests/blender)

# The built zip installed where only bpy is: tests/package (part of `make test`).
test-package: venv
	$(call pytest,tests/package)

# The tooth's dentin translucent (0.015 a voxel), its enamel nearly opaque: both show, lit and coloured by the
# bone look, the cap over the dentin. Stills 512 x 384 at 16 Cycles samples, denoised: about a minute on 2 CPU cores.
demo: venv
	mkdir -p out
	$(SANDBOX) $(PY) -m blender_viewsel evaluate data/tooth.nrrd --tf 0.45:0,0.55:0.015,0.75:0.03,0.85:0.7,1:0.9 \
		--partitions 5 --json out/result.json --blend out/demo.blend --render out/stills --map out/view_sphere.png \
		--look bone --resolution 512 --aspect 4:3 --samples 16 --sheet-map --tour

bench: venv
	$(SANDBOX) $(PY) bench/bench_pipeline.py
	$(SANDBOX) $(PY) bench/bench_backends.py
	$(SANDBOX) $(PY) bench/bench_timevarying.py
	$(SANDBOX) $(PY) bench/bench_scoring.py
	$(SANDBOX) $(PY) bench/bench_cluster.py

# One zip per platform and Python line in dist/: ...-<platform>-py311.zip for Blender 4.5 LTS and 5.0,
# ...-py313.zip for 5.1 and later (downloads cached in build/wheels).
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
