# melange_cli — set-up, demo, tests and benchmarks. Every target creates and uses .venv itself.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# the versions the suite last passed with; `make test-latest` tries the newest, `make lock` adopts them
LOCK   := requirements/lock.txt
LATEST := .venv-latest
SCENE  := sample_data/scene_small
DEMO   := demo_output

.PHONY: venv demo test test-slow test-fast test-latest lock bench-compile bench bench-campaign bench-speed-accuracy bench-soak bench-simulate bench-simulate-piles bench-simulate-lammps-piles simulate-validation simulate-studies campaign catalogs campaign-catalogs lint clean

# Batch catalogs: one per terminus config, in parallel with `make -j`, then the summary.
TERMINI  ?= config/termini
CATALOGS ?= catalogs
JOBS     ?= 1
CONFIGS  := $(wildcard $(TERMINI)/*.toml)
CSVS     := $(patsubst $(TERMINI)/%.toml,$(CATALOGS)/%.csv,$(CONFIGS))

venv: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c $(LOCK) -e '.[all,dev]'
	touch $@

demo: $(STAMP)
	@rm -rf $(DEMO) && mkdir -p $(DEMO)
	$(BIN)/melange register $(SCENE)/SETSM_*_dem.tif --mosaic $(SCENE)/mosaic_10m.tif \
	    --rock $(SCENE)/rock_segments.geojson --fjord $(SCENE)/fjord.geojson \
	    --geoid $(SCENE)/geoid_egm_like.tif --tide $(SCENE)/tide.csv \
	    --write-dem $(DEMO)/corrected_dem.tif -o $(DEMO)/registration.json
	$(BIN)/melange profile $(SCENE)/SETSM_*_dem.tif --registration $(DEMO)/registration.json \
	    --terminus $(SCENE)/terminus.geojson --fjord $(SCENE)/fjord.geojson \
	    --seaward $$(cat $(SCENE)/seaward.txt) --plot $(DEMO)/profile.png -o $(DEMO)/profile.nc
	$(BIN)/melange thickness $(DEMO)/profile.nc -o $(DEMO)/thickness.json
	$(BIN)/melange force $(DEMO)/thickness.json -o $(DEMO)/force.json
	$(BIN)/melange report $(DEMO) --truth $(SCENE)/truth.json -o $(DEMO)/demo_vs_truth.csv
	$(BIN)/melange run $(SCENE)/SETSM_*_dem.tif --terminus-config config/termini/sample_helheim.toml \
	    -o $(DEMO)/run
	$(BIN)/melange catalog --terminus config/termini/sample_helheim.toml -o $(DEMO)/catalog.csv
	$(BIN)/melange summarize $(DEMO)/catalog.csv -o $(DEMO)/summary.csv --plot $(DEMO)/summary.png
	@echo "Demo written to $(CURDIR)/$(DEMO)/: step records (registration.json, profile.nc,"
	@echo "thickness.json, force.json), profile.png, demo_vs_truth.csv, the same four records"
	@echo "from one pass (melange run) in run/, catalog.csv with"
	@echo "catalog_records/, summary.csv and summary.png"

# the suite but the tests marked slow (under 10 minutes with the install, on 2 cores)
test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

# the slow tests: a catalog killed at 24 points, the true-cube kernels, long physics runs (CI runs them)
test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

# for edits of the pipeline: no slow and no simulator tests (a minute or two)
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow and not simulate"

# The suite against the newest release of every dependency, in its own venv: prints the versions
# that differ from the lock, then the tests (failures listed at the end).
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install -q --upgrade pip
	$(LATEST)/bin/python -m pip install -q --upgrade --upgrade-strategy eager -e '.[all,dev]'
	touch $(LATEST)/.installed  # so that e.g. `make demo VENV=$(LATEST)` uses these versions
	{ echo "# pip constraints: the versions the test suite last passed with (make lock; Python 3.11)"; \
	  $(LATEST)/bin/python -m pip freeze --exclude-editable | grep -v '^melange'; } > $(LATEST)/versions.txt
	@echo "newest releases that differ from $(LOCK):"; diff $(LOCK) $(LATEST)/versions.txt | grep '^[<>]' || echo "  none"
	$(LATEST)/bin/python -m pytest -q -rf -p no:cacheprovider -m "not slow"

# adopt the newest releases as the lock, once the suite passes with them
lock: test-latest
	cp $(LATEST)/versions.txt $(LOCK)
	@echo "$(LOCK) updated; commit it"

# numba compile time per kernel group, cold and warm (AGAINST=<checkout> runs another side by side)
bench-compile: $(STAMP)
	$(BIN)/python benchmarks/bench_compile.py $(if $(AGAINST),--against $(AGAINST))

# register + profile on the 15 M-pixel strip. Every benchmark appends its rows to one CSV in
# benchmarks/results/ (date, commit, machine columns); benchmarks/results/README.md has the figures.
bench: $(STAMP)
	$(BIN)/python benchmarks/bench_pipeline.py

catalogs: $(CATALOGS)/summary.csv

$(CATALOGS)/summary.csv: $(CSVS)
	$(BIN)/melange summarize $(CSVS) -o $@ --plot $(CATALOGS)/summary.png --overwrite

$(CATALOGS)/%.csv: $(TERMINI)/%.toml | $(STAMP)
	@mkdir -p $(CATALOGS)
	$(BIN)/melange catalog --terminus $< -o $@ --resume -j $(JOBS)

# A synthetic 32-terminus campaign (about 200 strips, ~5 min), and its catalogs.
campaign: $(STAMP)
	test -d benchmarks/data/campaign || $(BIN)/python benchmarks/campaign.py benchmarks/data/campaign

campaign-catalogs: campaign
	$(MAKE) catalogs TERMINI=benchmarks/data/campaign/config CATALOGS=benchmarks/data/campaign/catalogs

bench-campaign: $(STAMP)
	$(BIN)/python benchmarks/bench_campaign.py

# melange run's time against |Z0 error| for dx, dz, mode, subsample, terminus auto on six generated
# geometries; the Pareto front and the default (about 15 min on 2 cores; QUICK=1 for a smoke run)
bench-speed-accuracy: $(STAMP)
	$(BIN)/python benchmarks/bench_speed_accuracy.py $(if $(QUICK),--quick)

# N small generated strips (default 3,000; about half an hour on 2 free cores) through
# `catalog -j 2`: time per strip at the start and the end, memory and open files, all rows ok
SOAK_N ?= 3000
bench-soak: $(STAMP)
	$(BIN)/python benchmarks/bench_soak.py --n $(SOAK_N)

# The DEM engine against LAMMPS (pip install '.[bench]' for the reference engine), and the
# simulator's validation runs (about 2.5 h on 2 cores) with their report.
bench-simulate: $(STAMP)
	$(BIN)/python benchmarks/bench_simulate.py

# ms/step on the validation runs' own piles (needs their run files; TREE=<checkout> to compare)
bench-simulate-piles: $(STAMP)
	$(BIN)/python benchmarks/bench_simulate_piles.py $(if $(TREE),--tree $(TREE))

# ms/step on the Fig. 5 piles mid-push, ours against LAMMPS running the exported, tuned deck of the
# same state (1 and 2 threads/ranks; run files from `fig5.py run`, copied mid-run; PILES=a.nc,b.nc)
PILES ?= benchmarks/data/simulate_fig5/t1_straight_H84_S40.nc,benchmarks/data/simulate_bench/t1_straight_H178_S40_day0.5.nc,benchmarks/data/simulate_bench/t1_rugged_H281_S40.nc,benchmarks/data/simulate_bench/t1_straight_H378_S40_day6.nc
bench-simulate-lammps-piles: $(STAMP)
	$(BIN)/python benchmarks/bench_simulate_lammps_piles.py --piles $(PILES)

# Fig. 5 in Table 1's regime: the four piles x two wall types, F/W against S, one-factor runs
# (about 5 h on one core; run files in benchmarks/data/simulate_fig5, or WORK=<folder>)
simulate-validation: $(STAMP)
	$(BIN)/python benchmarks/fig5.py run --set all --jobs 2 $(if $(WORK),--work $(WORK))
	$(BIN)/python benchmarks/fig5.py report $(if $(WORK),--work $(WORK))

# the earlier stiff-regime validation runs and studies (docs/simulate_validation.md)
simulate-studies: $(STAMP)
	$(BIN)/python benchmarks/sim_validation.py run --jobs 2
	$(BIN)/python benchmarks/sim_validation.py report

lint: $(STAMP)
	$(BIN)/ruff check melange_cli tests benchmarks

clean:
	rm -rf $(VENV) $(LATEST) $(DEMO) benchmarks/data
