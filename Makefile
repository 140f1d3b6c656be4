# Narrow-silo DEM reference harness: cases in, fields, fits and reports out.
# Every stage is a pattern rule keyed on the case name; a stage is done when its output
# file exists (outputs are written atomically), so `make -j` runs sweeps and an
# interrupted `make demo` resumes where it stopped.

CASE   ?= demo
NP     ?= 2
PYTHON ?= python3
VENV   ?= .venv
RUNS   ?= runs
MATERIAL ?= glass
PY     := $(VENV)/bin/python

CASES    := $(basename $(notdir $(wildcard dem_cases/cases/*.toml)))

# ------------------------------------------------ the variables a user types, checked
# Checked here, at parse time, before any recipe runs: a wrong value stops make with one
# line naming the variable, the value and the valid choices. $(value X) takes the text as
# typed, so a `$(shell ...)` in it is never expanded; the checked values are simple
# variables and every recipe quotes them.
override CASE     := $(value CASE)
override NP       := $(value NP)
override RUNS     := $(value RUNS)
override MATERIAL := $(value MATERIAL)
_empty :=
_space := $(_empty) $(_empty)
_tab   := $(_empty)	$(_empty)
define _newline


endef
_lower  := a b c d e f g h i j k l m n o p q r s t u v w x y z
_upper  := A B C D E F G H I J K L M N O P Q R S T U V W X Y Z
_digits := 0 1 2 3 4 5 6 7 8 9
# whitespace made visible (so that it is never stripped away), then the allowed
# characters removed one by one: what is left is the text's foreign characters
_visible = $(subst $(_newline),^,$(subst $(_tab),^,$(subst $(_space),^,$1)))
_strip   = $(if $2,$(call _strip,$(subst $(firstword $2),,$1),$(wordlist 2,$(words $2),$2)),$1)
_foreign = $(call _strip,$(call _visible,$1),$2)
_shq     = '$(subst ','\'',$1)'
_refuse  = $(error $(shell $(PYTHON) scripts/make_vars.py $1 $(call _shq,$2) $3 2>/dev/null || echo "error: $1 is not valid"))
# a name by the pattern [a-z0-9][a-z0-9._-]*
_is_name = $(if $(strip $1),$(if $(call _foreign,$1,$(_lower) $(_digits) . _ -),,$(if $(filter .% _% -%,$1),,yes)))

_runs_ok = $(if $(strip $(RUNS)),$(if $(call _foreign,$(RUNS),$(_lower) $(_upper) $(_digits) . _ - /),,$(if $(filter ..,$(subst /, ,$(RUNS))),,yes)))
_runs_abs := $(abspath $(RUNS))
_runs_bad  = $(or $(filter /%,$(if $(RUNS_ANYWHERE),,$(RUNS))),$(filter $(CURDIR) $(patsubst %/,%,$(dir $(CURDIR))) /,$(_runs_abs)),$(filter $(CURDIR)/reference $(CURDIR)/reference/% $(CURDIR)/.git $(CURDIR)/.git/%,$(_runs_abs)))
ifeq ($(_runs_ok),)
  $(call _refuse,RUNS,$(RUNS),)
endif
ifneq ($(_runs_bad),)
  $(call _refuse,RUNS,$(RUNS),)
endif
RUN_DIRS := $(patsubst $(RUNS)/%/case.json,%,$(wildcard $(RUNS)/*/case.json))
ifeq ($(call _is_name,$(CASE)),)
  $(call _refuse,CASE,$(CASE),$(CASES) $(RUN_DIRS))
endif
ifeq ($(filter $(CASE),$(CASES) $(RUN_DIRS)),)
  $(call _refuse,CASE,$(CASE),$(CASES) $(RUN_DIRS))
endif
MATERIALS := $(basename $(notdir $(wildcard dem_cases/calibration/*.toml)))
ifeq ($(and $(call _is_name,$(MATERIAL)),$(filter $(MATERIAL),$(MATERIALS))),)
  $(call _refuse,MATERIAL,$(MATERIAL),$(MATERIALS))
endif
ifneq ($(or $(if $(strip $(NP)),,empty),$(call _foreign,$(NP),$(_digits)),$(filter 0%,$(NP))),)
  $(call _refuse,NP,$(NP),)
endif

CAMPAIGN := $(basename $(notdir $(shell grep -l '^campaign *= *true' dem_cases/cases/*.toml)))
MODEL_SRC    := $(wildcard model/*.py)
ANALYSIS_SRC := $(wildcard analysis/*.py)
# what each stage runs: a change to the layer's science refits, it does not coarse-grain again
CG_SRC       := $(addprefix analysis/,coarse_grain.py dumps.py fastparse.py _fastparse.c fields.py fields_io.py grid.py) model/scales.py model/kinematic.py
FIT_SRC      := scripts/fit.py scripts/silo_io.py $(addprefix analysis/,fitting.py run.py deep_flow.py layer.py layer_gate.py results.py scoring.py stationarity.py fields.py fields_io.py) $(MODEL_SRC)
REPORT_SRC   := scripts/report.py scripts/silo_io.py $(addprefix analysis/,run.py deep_flow.py layer.py layer_gate.py results.py scoring.py stationarity.py fields.py fields_io.py) $(MODEL_SRC)
CAMPAIGN_SRC := scripts/campaign.py scripts/silo_io.py $(addprefix analysis/,run.py ladder.py verdicts.py results.py fields_io.py table1.py) $(MODEL_SRC)
RENDER_SRC   := dem_cases/case.py dem_cases/render.py dem_cases/template/in.silo.tmpl
CALIBRATIONS := $(wildcard dem_cases/calibration/*.json)

.PHONY: help deps liggghts venv demo run render plateau estimate publish refit-reference reference reference-campaign screenshots reference-versions results-page decomposition crossings coarse-grain fit report campaign calibrate test test-all test-slurm bench step-cost mutants figures clean-case
# The stages' outputs are never deleted as intermediates, yet a missing one is rebuilt: the
# case's own are named explicitly below (render ... plateau), which keeps them out of make's
# intermediate class; .PRECIOUS keeps the other cases' (a campaign's) after the build.
.PRECIOUS: $(RUNS)/%/in.silo $(RUNS)/%/dumps.done $(RUNS)/%/fields.h5 $(RUNS)/%/fit.json \
           $(RUNS)/%/plateau.json $(RUNS)/%/report/index.html
.DELETE_ON_ERROR:

help:  ## list the targets
	@echo "make demo                 run the default case end to end (installs what is missing)"
	@echo "make test                 run the test suite (includes one real LIGGGHTS run of ci-tiny)"
	@echo "make test-all             the suite with the variants make test leaves out (tests marked exhaustive)"
	@echo "make estimate CASE=name   grains, steps, particle-steps and expected wall time (NP ranks)"
	@echo "make run CASE=name NP=2   DEM run of one case (resumes after an interruption)"
	@echo "make report CASE=name     coarse-grain, fit and report one case"
	@echo "make plateau CASE=name    K, Q and J_max at kernel widths D/4, D/2, D (into the report)"
	@echo "make campaign             every campaign case and reports/campaign/ (or make -j2 campaign NP=1)"
	@echo "make crossings CASE=name  the discharge from grains crossing planes, against the meter and the rows"
	@echo "make decomposition CASE=name  load balance of X slabs and X x Z grids on a run's dumps (P up to 1024)"
	@echo "make publish CASE=name    copy a finished run's compact outputs to reference/<case>"
	@echo "make refit-reference      redo every published case's fit and report from its fields.h5"
	@echo "make reference            the reference campaign report from reference/ alone"
	@echo "make reference-campaign   every ref-* case from scratch (estimates first), published, then the report"
	@echo "make test-slurm           the Slurm array path against a real single-node Slurm (~3 min)"
	@echo "make bench                benchmarks (speed-ups and throughputs measured in one run)"
	@echo "make screenshots          the reference reports rendered in headless Chromium (reports/screenshots/)"
	@echo "make figures              model figures (paper figures 2 and 4) in reports/model/"
	@echo "make calibrate [MATERIAL=glass]  mu(I) calibration of a material (writes dem_cases/calibration/<MATERIAL>.json;"
	@echo "                           glass-jop: the search for the paper's glass beads first, every point kept)"
	@echo "cases: $(CASES)"
	@echo "campaign: $(CAMPAIGN)"

# ---------------------------------------------------------------- installation
# the venv is created once and updated in place when requirements.txt or pyproject.toml
# change (pip install is idempotent); stages depend on it order-only, so an update reruns
# no stage
$(VENV)/.installed: requirements.txt pyproject.toml analysis/_fastparse.c
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -r requirements.txt
	$(VENV)/bin/pip install --quiet --no-deps -e .
	$(VENV)/bin/python -c "from analysis import fastparse; fastparse.build() or print('note: no C compiler; text dumps use numpy.loadtxt')"
	touch $@

venv: $(VENV)/.installed

liggghts:
	@command -v liggghts >/dev/null 2>&1 && command -v mpirun >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing the Debian package liggghts (3.8.0, MPI build)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends liggghts openmpi-bin >/dev/null; \
	  else \
	    echo "error: liggghts is missing; install it with: sudo apt-get install liggghts openmpi-bin" >&2; exit 1; \
	  fi; }

deps: venv liggghts

# ---------------------------------------------------------------------- stages
$(RUNS)/%/in.silo: dem_cases/cases/%.toml $(RENDER_SRC) | $(VENV)/.installed
	$(VENV)/bin/silo-render '$<' '$(RUNS)/$*'

$(RUNS)/%/dumps.done: $(RUNS)/%/in.silo dem_cases/run.py | liggghts
	$(VENV)/bin/silo-run '$(RUNS)/$*' --np '$(NP)' $(if $(filter 1,$(CONFIRM)),--yes)

$(RUNS)/%/fields.h5: $(RUNS)/%/dumps.done $(CG_SRC)
	$(VENV)/bin/silo-coarse-grain --case '$(RUNS)/$*/case.json' --dumps '$(RUNS)/$*/dumps/dump.*.bin' \
	    --outflow '$(RUNS)/$*/outflow.txt' -o '$@'

$(RUNS)/%/fit.json: $(RUNS)/%/fields.h5 $(FIT_SRC) $(CALIBRATIONS)
	$(VENV)/bin/silo-fit '$(RUNS)/$*'

# the kernel-width plateau (three more coarse-grainings of the dumps): made for the demo
# and on request (make plateau CASE=name); the report shows it when present
$(RUNS)/%/plateau.json: $(RUNS)/%/dumps.done $(ANALYSIS_SRC) scripts/fit.py scripts/plateau.py | $(VENV)/.installed
	$(PY) scripts/plateau.py '$(RUNS)/$*'

$(RUNS)/%/report/index.html: $(RUNS)/%/fit.json $(REPORT_SRC)
	$(VENV)/bin/silo-report '$(RUNS)/$*'

crossings: | $(VENV)/.installed  ## the discharge counted from grains crossing planes (needs the dumps)
	$(PY) scripts/crossings.py '$(RUNS)/$(CASE)'

decomposition: | $(VENV)/.installed  ## the load balance of processor grids on a run's dumps
	$(PY) scripts/decomposition.py '$(RUNS)/$(CASE)'

estimate: | $(VENV)/.installed
	@test -f 'dem_cases/cases/$(CASE).toml' || { echo "error: CASE='$(CASE)' has no case file dem_cases/cases/$(CASE).toml to estimate" >&2; exit 2; }
	@$(VENV)/bin/silo-estimate 'dem_cases/cases/$(CASE).toml' --np '$(NP)'

render:       $(RUNS)/$(CASE)/in.silo
run:          $(RUNS)/$(CASE)/dumps.done
coarse-grain: $(RUNS)/$(CASE)/fields.h5
fit:          $(RUNS)/$(CASE)/fit.json
report:       $(RUNS)/$(CASE)/fields.h5 $(RUNS)/$(CASE)/fit.json $(RUNS)/$(CASE)/report/index.html
plateau:      $(RUNS)/$(CASE)/plateau.json
	@$(MAKE) --no-print-directory -W '$(RUNS)/$(CASE)/fit.json' report CASE='$(CASE)' >/dev/null

demo: deps
	@$(MAKE) --no-print-directory '$(RUNS)/demo/plateau.json'
	@$(MAKE) --no-print-directory report CASE=demo
	@echo 'report: $(RUNS)/demo/report/index.html'

# -------------------------------------------------------------------- campaign
reports/campaign/index.html: $(foreach c,$(CAMPAIGN),$(RUNS)/$(c)/fit.json) $(CAMPAIGN_SRC)
	$(PY) scripts/campaign.py $(foreach c,$(CAMPAIGN),'$(RUNS)/$(c)') -o reports/campaign

# with -jN give each run 1 rank (make -j2 campaign NP=1): N runs then share the cores
campaign: deps
	@$(MAKE) --no-print-directory NP='$(NP)' reports/campaign/index.html
	@echo "campaign report: reports/campaign/index.html"

# ------------------------------------------------------------------ reference
REFERENCE := $(sort $(dir $(wildcard reference/*/fit.json)))
REF_CASES := $(basename $(notdir $(wildcard dem_cases/cases/ref-*.toml)))

# the whole reference campaign from scratch: every ref-* case's estimate first, then each
# run (resuming from its restarts), report, plateau, crossings and publish, then the campaign report
reference-campaign: deps
	@for c in $(REF_CASES); do $(MAKE) --no-print-directory estimate CASE="$$c" NP='$(NP)' || exit 1; done
	@for c in $(REF_CASES); do \
	  for t in run report plateau crossings publish; do $(MAKE) --no-print-directory $$t CASE="$$c" NP='$(NP)' || exit 1; done; \
	done
	@$(MAKE) --no-print-directory reference

publish: | $(VENV)/.installed  ## copy a finished run's compact outputs to reference/<case>
	$(PY) scripts/reference.py '$(RUNS)/$(CASE)'

# every published case's fit and report redone from its fields.h5 (after a change to the fit)
refit-reference: | $(VENV)/.installed
	@test -n "$(REFERENCE)" || { echo "error: no reference/<case>/fit.json committed yet" >&2; exit 1; }
	for d in $(REFERENCE); do $(PY) scripts/reference.py --refit $$d || exit 1; done

# the reference campaign's report from the committed compact outputs alone (no DEM)
reference: | $(VENV)/.installed
	@test -n "$(REFERENCE)" || { echo "error: no reference/<case>/fit.json committed yet" >&2; exit 1; }
	$(PY) scripts/campaign.py $(REFERENCE) -o reports/reference
	@echo "reference report: reports/reference/index.html"

# docs/results.md from the committed fits (tests/test_docs.py checks it is current)
results-page: | $(VENV)/.installed
	$(PY) scripts/results_page.py

# which harness version made each committed fields.h5, and what changed between them
reference-versions: | $(VENV)/.installed
	$(PY) scripts/reference_versions.py

# ----------------------------------------------------------------- calibration
# regenerates the committed dem_cases/calibration/glass.json (shear cell, chutes, confined chutes: about 25 min on 2 cores)
calibrate: deps
	$(PY) scripts/calibrate.py 'dem_cases/calibration/$(MATERIAL).toml' --write

# ------------------------------------------------------------------ checks
test: deps
	$(PY) -m pytest -q -rs --durations=25 -m "not slurm and not exhaustive"

# make test and the variants it leaves out (tests marked exhaustive)
test-all: deps
	$(PY) -m pytest -q -rs --durations=25 -m "not slurm"

# the Slurm path against a real single-node Slurm started by the test (about 3 min; root)
test-slurm: deps
	@command -v slurmctld >/dev/null 2>&1 && command -v munged >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing the Debian packages slurm-wlm and munge"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null; \
	  else \
	    echo "error: slurm-wlm and munge are missing: sudo apt-get install slurm-wlm munge" >&2; exit 1; \
	  fi; }
	$(PY) -m pytest -q -rs -m slurm tests/slurm

mutants: deps  ## mutation run: operators and constants of the science modules mutated, their tests run (bench/out/mutants.json)
	$(PY) scripts/mutants.py

step-cost: deps  ## a drain step's cost at E and E/4 (LIGGGHTS's timing breakdown; ci-tiny, about 2 min)
	$(PY) scripts/step_cost.py

bench: deps
	$(PY) scripts/bench.py

# every committed reference report and the reference campaign's page rendered in headless
# Chromium (Debian chromium, installed when missing) as PNG under reports/screenshots/
screenshots: reports/reference/index.html | $(VENV)/.installed
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing the Debian package chromium"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else \
	    echo "error: chromium is missing: sudo apt-get install chromium" >&2; exit 1; \
	  fi; }
	$(PY) scripts/screenshots.py reports/reference/index.html $(foreach d,$(REFERENCE),$(d)/report/index.html) -o reports/screenshots

reports/reference/index.html: $(foreach d,$(REFERENCE),$(d)/fit.json) $(CAMPAIGN_SRC) | $(VENV)/.installed
	$(PY) scripts/campaign.py $(REFERENCE) -o reports/reference

figures: venv
	$(PY) scripts/model_figures.py reports/model

# removes only a run directory that describes itself (holds case.json), never $(RUNS) itself
clean-case:  ## remove one case's run directory: make clean-case CASE=name
	@test -f '$(RUNS)/$(CASE)/case.json' || { echo "error: CASE='$(CASE)': '$(RUNS)/$(CASE)' holds no case.json, so it is no run directory; nothing removed" >&2; exit 2; }
	rm -rf -- '$(RUNS)/$(CASE)'
