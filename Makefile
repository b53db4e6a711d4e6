# sphverify: `make study` (main job) and `make test` (test suite) work on a fresh clone with
# only Python 3.10+ installed: both create .venv and install the project into it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
SPHV   := $(PY) -m sphverify.cli
STAMP  := $(VENV)/.installed-stamp
# the toolkit's one cache (generated right-hand sides, Numba's compiled code, reference
# solutions) is the same for `make` and for the command typed by hand: $SPHVERIFY_CACHE_DIR when
# set (e.g. `make study SPHVERIFY_CACHE_DIR=$PWD/.cache` for a checkout-local, cold one), else
# ~/.cache/sphverify (docs/performance.md, "Caches")
ifdef SPHVERIFY_CACHE_DIR
export SPHVERIFY_CACHE_DIR
endif

# default studies (studies/NAME.toml -> reports/studies/NAME/combined.nc)
STUDIES     := taylor_green_quick taylor_green taylor_green_path_quick oscillating_drop oscillating_drop_viscous \
               hydrostatic standing_wave
# production-resolution studies of `make verify` (also in the report when present); drop_thesis:
# the free-surface thesis on the drop at t = 10, res 8-32 (about 10 min on one core); wave_thesis:
# the same refinement paths on the standing wave's decay rate, res 20-120 (about 8 min);
# pysph_*: PySPH's own examples, installed into .cache/peer/venv on first use (docs/external_codes.md)
VERIFY_STUDIES := taylor_green_path drop_thesis wave_thesis elliptical_drop pysph_elliptical_drop pysph_taylor_green
STUDY_DATA  := $(STUDIES:%=reports/studies/%/combined.nc)
CONSISTENCY := reports/consistency/consistency.nc

LONG_STUDIES := long_hydrostatic long_standing_wave long_drop

.PHONY: install test lint install-check verify study report bench long clean next-steps $(STUDIES:%=studies/%)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

## test: lint, the fast suite (unit tests + reduced verification) and a non-editable install
## check; the README's test command
test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q
	$(MAKE) install-check
	@$(MAKE) --no-print-directory next-steps

lint: $(STAMP)
	$(PY) -m ruff check .

## install-check: `pip install .` (not editable) into a fresh venv outside the checkout, then one
## case and `sphverify check` with the default (installed) thresholds, run from another folder
## (a run three thresholds match: `check --allow-unmatched` refuses a check that matched nothing).
## The dependencies come from .venv (no download of them): only sphverify itself is installed.
INSTALL_CHECK ?= $(or $(TMPDIR),/tmp)/sphverify-install-check
install-check: $(STAMP)
	rm -rf $(INSTALL_CHECK) && mkdir -p $(INSTALL_CHECK)/work
	$(PYTHON) -m venv $(INSTALL_CHECK)/venv
	$(PY) -c "import site; print(site.getsitepackages()[0])" > $(INSTALL_CHECK)/deps.txt
	$(INSTALL_CHECK)/venv/bin/python -c "import site; print(site.getsitepackages()[0])" | \
		xargs -I{} cp $(INSTALL_CHECK)/deps.txt {}/sphverify-deps.pth
	$(INSTALL_CHECK)/venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps \
		$(CURDIR)
	cd $(INSTALL_CHECK)/work && $(INSTALL_CHECK)/venv/bin/sphverify run taylor-green --resolution 16 \
		--hdx 1.5 --t-end 0.1 --n-outputs 5 --threads 1 --quiet --out run.nc
	cd $(INSTALL_CHECK)/work && $(INSTALL_CHECK)/venv/bin/python -c "import sphverify, sys; \
		sys.exit(0 if sphverify.__file__.startswith('$(INSTALL_CHECK)/venv/') else 'not the installed copy: ' + sphverify.__file__)"
	cd $(INSTALL_CHECK)/work && $(INSTALL_CHECK)/venv/bin/sphverify check run.nc --allow-unmatched
	rm -rf $(INSTALL_CHECK)

## verify: long verification studies (observed orders, decay rates, periods at production resolution)
verify: $(STAMP)
	$(PY) -m pytest -q -m verify
	$(SPHV) consistency --overwrite --out reports/consistency/consistency_full.nc --table reports/consistency/claims_full.md
	$(foreach s,$(VERIFY_STUDIES),$(SPHV) sweep studies/$(s).toml &&) true

## study: every default study, the operator-consistency study and the report (index.html, report.pdf)
study: $(STUDY_DATA) $(CONSISTENCY)
	$(MAKE) report

## next-steps: where the report is and how to run the command (printed at the end of study and test)
next-steps:
	@echo ""
	@echo "report: $(CURDIR)/reports/index.html and $(CURDIR)/reports/report.pdf"
	@echo "the sphverify command is in the project's virtual environment: either"
	@echo "    . .venv/bin/activate      (then: sphverify --help)"
	@echo "or call it by its path:"
	@echo "    .venv/bin/sphverify --help"

# one study: `make studies/taylor_green`; a sweep reruns only runs that are missing, failed or
# whose configuration changed, so editing a study file reruns just what changed
$(STUDIES:%=studies/%): studies/%: reports/studies/%/combined.nc

reports/studies/%/combined.nc: studies/%.toml $(STAMP)
	$(SPHV) sweep $<

$(CONSISTENCY): $(STAMP) $(wildcard sphverify/consistency/*.py) solver/operators_template.py solver/physics.py
	$(SPHV) consistency --quick --overwrite --out $@ --table reports/consistency/claims.md

## long: the long runs (200 sqrt(H/g) column, 50-period wave, 20-period drop; ~15 min)
long: $(LONG_STUDIES:%=reports/studies/%/combined.nc)

## report: reports/index.html (self-contained) and reports/report.pdf from the datasets present
report: $(STAMP)
	$(SPHV) report
	@$(MAKE) --no-print-directory next-steps

## bench: performance benchmarks (the goals table: neighbour share, diffusion ratio, thread ratios
## quiet and contended, cold start; the equal-error comparison against PySPH, installed on first
## use into .cache/peer/venv; cost per pair, particle-steps/s; work-precision with Pareto front;
## cost of switched-off physics); writes reports/bench/ and reports/workprecision/
bench: $(STAMP)
	$(PY) -m sphverify.bench.goals --out reports/bench/goals.nc
	$(PY) -m sphverify.bench.peer --nx 30 40 50 60 --out reports/bench/peer.nc --overwrite
	$(PY) -m sphverify.bench.throughput --out reports/bench/solver_bench.nc
	$(SPHV) workprecision --overwrite --out reports/workprecision/wp.nc --figure reports/workprecision/wp.png \
		--physics-cost reports/workprecision/physics_cost.nc

clean:
	rm -rf $(VENV) .cache solver/_generated .pytest_cache
