# melange_cli — set-up, demo, tests and benchmarks. Every target creates and uses .venv itself.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
SCENE  := sample_data/scene_small
DEMO   := demo_output

.PHONY: venv demo test bench lint clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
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
	$(BIN)/melange report $(DEMO) --truth $(SCENE)/truth.json -o $(DEMO)/catalog.csv
	@echo "Demo records, figure and catalog written to $(CURDIR)/$(DEMO)/"

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_pipeline.py

lint: $(STAMP)
	$(BIN)/ruff check melange_cli tests benchmarks

clean:
	rm -rf $(VENV) $(DEMO) benchmarks/data
