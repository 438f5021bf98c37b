# Lumina's commands. `make demo` and `make test` build .venv (Python 3.11) first if needed.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cksum < requirements-dev.txt | cut -d' ' -f1)

.PHONY: demo test bench bench-quick fuzz venv clean extension gallery

venv: $(STAMP)

$(STAMP): requirements-dev.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found: bpy 5.0.1 needs exactly Python 3.11; install python3.11 (or set PYTHON=/path/to/python3.11)"; exit 1; }
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || { echo "make: $(PYTHON) is not Python 3.11, which bpy 5.0.1 needs; set PYTHON=/path/to/python3.11"; exit 1; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	@rm -f $(VENV)/.installed-*
	@touch $@

demo: $(STAMP)
	$(PY) scripts/demo.py --output out/showcase.png

test: $(STAMP)
	$(PY) -m pytest tests -q -ra --durations=10

bench: $(STAMP)
	$(PY) scripts/bench.py
	$(PY) scripts/bench_spheres.py
	$(PY) scripts/bench_aa.py

# A smoke run of every benchmark at small sizes, one run each (about a minute).
bench-quick: $(STAMP)
	$(PY) scripts/bench.py --quick
	$(PY) scripts/bench_spheres.py --quick
	$(PY) scripts/bench_aa.py --quick

fuzz: $(STAMP)
	LUMINA_FUZZ_SCENES=5000 $(PY) -m pytest tests/test_fuzz.py -q

# One zip per platform in dist/ (lumina-<version>-<platform>.zip), built by Blender's own
# extension builder; downloads the embreex wheels into wheels/ the first time.
extension: $(STAMP)
	$(PY) scripts/build_extension.py --output-dir dist

# docs/gallery/*.png and docs/gallery.md: one small render per feature, built in code.
gallery: $(STAMP)
	$(PY) scripts/gallery.py

clean:
	rm -rf out dist
