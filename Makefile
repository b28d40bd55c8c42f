# Visual sense-and-avoid workbench. `make` (or `make help`) lists the targets.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV        ?= .venv
PY          := $(VENV)/bin/python
VSAA        := $(VENV)/bin/vsaa
STAMP       := $(VENV)/.installed
# The first Python 3.11 found (bpy==5.0.1 exists only for CPython 3.11).
PYTHON311   ?= $(shell for p in python3.11 python3 python; do \
                 command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null \
                 && { command -v $$p; break; }; done)
CHROMIUM    ?= /usr/bin/chromium
PYTEST_ARGS ?=
SCENARIO    ?= datasets/tiny-encounter.toml
DATASET     ?=
ANNOTATOR   ?= $(USER)
OUT         ?=

.PHONY: help venv assets test test-fast demo dataset fixtures check label label-export label-report bench bench-label notebooks reproduce clean lint chromium track track-study track-benchmark bench-eval direction-study bench-rotation rotation-study reproduce check-sweep-1km bench-render bench-sampling bench-startup bench-scale bench-fg bench-realism bench-detect detect-benchmark detect-terrain detect-background detect-chain detect-mirror detect-benchmark-hd detect-false-alarms detect-clouds track-benchmark-hd detect-calibrate detect-spans detect-silhouette

help: ## Show this help
	@echo "Visual sense-and-avoid workbench. Targets:"
	@grep -hE '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | sort | \
	  awk 'BEGIN {FS = ":.*## "}; {printf "  \033[36m%-16s\033[0m %s\n", $$1, $$2}'
	@echo "Variables: SCENARIO=$(SCENARIO) DATASET=<dir> ANNOTATOR=<name> PYTEST_ARGS=..."

$(STAMP): pyproject.toml constraints.txt
	@if [ -z "$(PYTHON311)" ]; then \
	  echo "error: Python 3.11 is required (bpy==5.0.1 is built for CPython 3.11 only) and none was found."; \
	  echo "       Install it, e.g. 'apt-get install python3.11 python3.11-venv' or 'pyenv install 3.11',"; \
	  echo "       or pass PYTHON311=/path/to/python3.11."; exit 1; fi
	@test -x $(PY) || $(PYTHON311) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test]"
	@touch $@

venv: $(STAMP) ## Create the virtual environment (.venv) with pinned versions

# FlightGear data (Debian flightgear-data-base 1:2020.3.16+dfsg-1, GPL-2+): downloaded and cut to the used subset.
FG_MANIFEST := assets/cache/flightgear-2020.3.16/manifest.json
$(FG_MANIFEST): $(STAMP) assets/fgdata.py
	$(PY) -m assets.fgdata && touch $@

assets: $(FG_MANIFEST) ## FlightGear c172p + Hawaii scenery into assets/cache/ (apt-get download, one-pass extract, sha256 manifest)

chromium: ## Install Debian's chromium for the browser tests (when missing)
	@if [ ! -x "$(CHROMIUM)" ]; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else echo "note: $(CHROMIUM) missing; run 'sudo apt-get install chromium' for the browser tests"; fi; fi

test: $(STAMP) chromium assets ## Run the whole test suite (renders tiny scenes, drives chromium, runs notebooks)
	$(PY) -m pytest $(PYTEST_ARGS)

test-fast: $(STAMP) ## Tests without Blender renders, browser or notebooks
	$(PY) -m pytest -m "not render and not browser and not notebook" $(PYTEST_ARGS)

lint: $(STAMP) ## ruff
	$(VENV)/bin/ruff check vsaa render evaluation labeltool assets tests notebooks bench

demo: $(STAMP) assets ## The main job on small defaults: paths, renders, evaluations -> reports/demo/index.html
	$(VSAA) demo --out reports/demo

dataset: $(STAMP) ## Render SCENARIO into datasets/rendered/<name> (or OUT=dir)
	$(VSAA) render $(SCENARIO) --out $(if $(OUT),$(OUT),datasets/rendered/$(basename $(notdir $(SCENARIO)))) $(if $(filter-out 1,$(WORKERS)),--workers $(WORKERS),)

check: $(STAMP) ## Verify DATASET (checksums and ground-truth fidelity)
	$(VSAA) check $(DATASET)

label: $(STAMP) ## Label wingtips of DATASET in the browser as ANNOTATOR
	$(VSAA) label $(DATASET) --annotator $(ANNOTATOR)

clean: ## Remove reports and caches (keeps .venv and datasets)
	rm -rf reports .pytest_cache .hypothesis

label-export: $(STAMP) ## COCO keypoints of ANNOTATOR's labels of DATASET
	$(VSAA) label-export $(DATASET) --annotator $(ANNOTATOR) $(if $(OUT),--out $(OUT),)

label-report: $(STAMP) ## Wingtip label error vs ground truth and between annotators for DATASET
	$(VSAA) label-report $(DATASET) $(if $(OUT),--out $(OUT),)

bench-label: $(STAMP) chromium ## Labelling tool: scripted-expert click precision and save latency
	$(PY) bench/bench_label.py --dataset tests/fixtures/tiny-sweep

docs/labeltool.png: $(STAMP) chromium ## Screenshot of the labelling page (on a temporary copy of the fixture)
	d=$$(mktemp -d) && cp -r tests/fixtures/tiny-sweep $$d/ && rm -rf $$d/tiny-sweep/labels && \
	  $(PY) -m labeltool.screenshot $$d/tiny-sweep $@ --frame 2 && rm -rf $$d

reports/tracking/tracking_summary.csv: $(STAMP)
	$(VSAA) track-study --out reports/tracking

track-study: reports/tracking/tracking_summary.csv ## Tracking EKF Monte Carlo study (NEES/NIS, range error, alerts) -> reports/tracking

# automatic measurements: the FlightGear suite renders where they exist, else the older DEM-world ones
TRACK_BENCH_DIR ?= $(firstword $(wildcard reports/suite-fg reports/suite))
TRACK_WORKERS ?= 4
reports/tracking-suite/tracking.md: $(STAMP) $(wildcard datasets/suite/*.toml)
	OPENBLAS_NUM_THREADS=1 $(VSAA) track-benchmark datasets/suite --runs 6 --noise-scales 1 \
	  --wingspan-models consider state --size-noise-models attitude \
	  --accel-psd-floor 0.00001 0.0001 0.0004 0.001 0.0025 0.01 \
	  $(if $(TRACK_BENCH_DIR),--bench-dir $(TRACK_BENCH_DIR) --auto-noise-scales 1 1.5 2 3) --workers $(TRACK_WORKERS) --out reports/tracking-suite

track-benchmark: reports/tracking-suite/tracking.md ## Encounter-level tracking + alerts on the suite (issue 14) -> reports/tracking-suite

# the 1920x1080 encounters with their automatic measurements (reports/suite-hd, `make detect-benchmark-hd`): the
# chain-noise inflation of that camera is chosen on its tune crossing
reports/tracking-suite-hd/tracking.md: $(STAMP) reports/suite-hd/table.md
	OPENBLAS_NUM_THREADS=1 $(VSAA) track-benchmark datasets/suite --only crossing-above-sinusoid-hd headon-above-straight-hd crossing-below-zigzag-hd \
	  --runs 6 --sources gt_tips gt_tips_wing bauer auto_det --bench-dir reports/suite-hd --auto-noise-scales 1 1.5 2 3 4 \
	  --workers $(TRACK_WORKERS) --out reports/tracking-suite-hd

track-benchmark-hd: reports/tracking-suite-hd/tracking.md ## Tracking + alerts on the 1920x1080 encounters, automatic ones included (issue 14) -> reports/tracking-suite-hd

track: $(STAMP) ## Track the intruder in DATASET -> reports/tracking/<name>.csv
	$(VSAA) track $(DATASET) --out reports/tracking/$(notdir $(DATASET)).csv

bench-eval: $(STAMP) ## Wingtip extraction + alpha per 1920x1080 frame vs a naive full-frame threshold (one core)
	$(PY) bench/bench_eval.py --frames 40 --repeat 3

direction-study: $(STAMP) ## Thesis 1.1-1.3 tables and figures (booklet vs ours) -> reports/direction-study*
	$(VSAA) direction-study --out reports/direction-study
	$(VSAA) direction-study --out reports/direction-study-rendered --dataset tests/fixtures/tiny-sweep --dataset tests/fixtures/encounter

notebooks: $(STAMP) ## Run the six notebooks on the full datasets -> reports/notebooks/*.html
	$(PY) notebooks/run.py --datasets datasets/rendered --out reports/notebooks \
	  -p results_dir=reports/rotation-study -p workers=2

bench-rotation: $(STAMP) ## Rotation solvers: speed and accuracy targets vs OpenCV/pycolmap/PoseLib (same run), real photos
	$(PY) bench/bench_rotation.py

reports/rotation/table1.md: $(STAMP)
	$(VSAA) rotation-study --out reports/rotation --workers 2

rotation-study: reports/rotation/table1.md ## Thesis 2 rotation study -> reports/rotation (~900 s CPU: ~8 min on 2 free cores)

# --- full-size reproduction (long; every step resumable: rerun to continue) -----------------------------
FULL_SCENARIOS := calibration sweep-1km approach-1km flyover-sinusoidal flyover-zigzag
RENDERED       := datasets/rendered
WORKERS        ?= 1

$(RENDERED)/%/metadata.json: datasets/%.toml | $(STAMP)
	$(VSAA) render $< --out $(RENDERED)/$* $(if $(filter-out 1,$(WORKERS)),--workers $(WORKERS),)
	$(VSAA) check $(RENDERED)/$* > $(RENDERED)/$*.check.txt || { cat $(RENDERED)/$*.check.txt; exit 1; }

reports/direction-study/summary.csv: $(RENDERED)/sweep-1km/metadata.json $(RENDERED)/approach-1km/metadata.json
	$(VSAA) direction-study --out reports/direction-study --dataset $(RENDERED)/sweep-1km \
	  $(if $(wildcard $(RENDERED)/sweep-1km/labels/*.csv),--labels $(firstword $(wildcard $(RENDERED)/sweep-1km/labels/*.csv)),)

reports/rotation-images/%/dataset.md: $(RENDERED)/%/metadata.json
	$(VSAA) rotation-study --out reports/rotation-images/$* --dataset $(RENDERED)/$* --dataset-steps 1,2,5,10

reproduce: $(STAMP) ## Everything behind the thesis results at full size (about 16 h on 2 CPU cores; resumable)
	@echo "make reproduce: renders $(FULL_SCENARIOS) at full size (calibration, sweep and approach ~45 min;"
	@echo "  the two 7001-frame flyovers ~7 h each on 2 cores at 8-16 samples), then the studies and notebooks."
	@echo "  Interrupt at any time; rerunning continues where it stopped. WORKERS=N fans the renders out."
	$(MAKE) $(foreach s,$(FULL_SCENARIOS),$(RENDERED)/$(s)/metadata.json)
	$(MAKE) reports/rotation/table1.md reports/tracking/tracking_summary.csv reports/direction-study/summary.csv \
	  reports/rotation-images/flyover-sinusoidal/dataset.md reports/rotation-images/flyover-zigzag/dataset.md
	$(MAKE) notebooks

# --- fixtures and benchmarks ------------------------------------------------------------------------------
fixtures: $(STAMP) assets ## Re-render the missing test fixtures (tests/fixtures/README.md lists command and seed of each)
	$(PY) -m render.fixtures

check-sweep-1km: $(RENDERED)/sweep-1km/metadata.json ## Render the shipped 1 km sweep at 1920x1080 and run vsaa check on it
	$(VSAA) check $(RENDERED)/sweep-1km

bench-render: $(STAMP) assets ## Seconds per frame: the FlightGear world beside the old DEM world, and vs a naive Cycles setup (same run)
	$(PY) bench/bench_render.py

bench-sampling: $(STAMP) assets ## Samples where they matter: s/frame and SSIM vs 1024 spp of the default, adaptive, OIDN, light paths and two-pass frames (render/README.md)
	$(PY) bench/bench_sampling.py --json reports/bench-sampling/result.json

bench-startup: $(STAMP) assets ## A shard's start-up (bpy, scene build, first frame) and frames/h of a 100-frame 752x480 flyover, before and after
	$(PY) bench/bench_startup.py --json reports/bench-startup.json

bench-realism: $(STAMP) assets ## Old vs new world: SIFT keypoints/matches, image rotation error vs pixelized points, vsaa check, s/frame -> reports/realism
	$(PY) bench/bench_realism.py --out reports/realism --picture docs/render_old_vs_new.png

bench-fg: $(STAMP) assets ## FlightGear asset start-up: .ac/BTG parse vs the .npz cache, no-op `make assets`
	$(PY) bench/bench_fg_assets.py

bench-scale: $(STAMP) ## Frames per hour with 1 and 2 local workers and a Dask cluster, memory growth per frame
	$(PY) bench/bench_scale.py

bench-detect: $(STAMP) ## Detection per 752x480 frame on one core: every detector vs the baseline (goal < 10 ms)
	$(PY) bench/bench_detect.py --frames 12 --repeat 3 --reference --out reports/bench/bench_detect.json

reports/suite-fg/table.md: $(STAMP) datasets/suite/suite.toml $(wildcard datasets/suite/*.toml) ## Detection benchmark on the FlightGear encounter suite (renders what is missing, ~50 min)
	$(VSAA) benchmark datasets/suite --out reports/suite-fg --methods baseline,sztaki,cmo_hmm,cmo_viterbi,stabilised,sztaki_confirmed,stabilised_confirmed,terrain_change,sense --workers 1

detect-terrain: $(STAMP) ## Terrain detection (issue 13): baseline, stabilised, terrain_change, sense on the suite's rendered datasets, never renders -> reports/suite-terrain
	mkdir -p reports/suite-terrain && ln -sfn ../suite-fg/datasets reports/suite-terrain/datasets
	$(VSAA) benchmark datasets/suite --out reports/suite-terrain --no-render --skip-missing --no-chain --methods baseline,stabilised,terrain_change,sense --workers 1

detect-background: $(STAMP) ## Pd by the real background (lines of sight vs the rendered terrain) and duplicates merged (issue 13): baseline, sztaki_confirmed, terrain_change, never renders -> reports/suite-background
	mkdir -p reports/suite-background && ln -sfn ../suite-fg/datasets reports/suite-background/datasets
	$(VSAA) benchmark datasets/suite --out reports/suite-background --no-render --skip-missing --no-chain --methods baseline,sztaki_confirmed,terrain_change --workers 1

detect-chain: $(STAMP) ## The automatic chain (issue 13 item 5): sztaki_confirmed -> window tips -> alpha -> EKF with the tune-measured noise, never renders -> reports/suite-chain (chain.csv, chain_errors.csv)
	mkdir -p reports/suite-chain && ln -sfn ../suite-fg/datasets reports/suite-chain/datasets
	$(VSAA) benchmark datasets/suite --out reports/suite-chain --no-render --skip-missing --methods sztaki_confirmed --workers 1
	$(PY) -m evaluation.detection.chain calibrate reports/suite-chain --method sztaki_confirmed

detect-calibrate: $(STAMP) ## Recalibrate the chain's noise per camera on the tune encounters' sense detections (rewrites evaluation/detection/chain_noise*.json; needs reports/suite-fg and reports/suite-hd)
	$(PY) -m evaluation.detection.chain calibrate reports/suite-fg --method sense --camera wvga_70 --write
	$(PY) -m evaluation.detection.chain calibrate reports/suite-hd --suite datasets/suite/suite-hd.toml --method sense --camera hd1080_50 --write

detect-spans: $(STAMP) ## The window's span over the truth per encounter and span bin, raw and with the calibrated bias off, and the wing's level (needs reports/suite-fg, reports/suite-cloud; never renders) -> span_ratio_by_encounter.csv there
	$(PY) -m evaluation.detection.chain spans reports/suite-fg --method sense
	$(PY) -m evaluation.detection.chain spans reports/suite-cloud --suite datasets/suite-cloud/suite.toml --method sense

detect-silhouette: $(STAMP) assets ## The c172p's wing nose-on vs tail-on, one zoomed frame each (why the chain reads ~0.6 of the span from behind) -> reports/silhouette
	$(VSAA) render datasets/wing-silhouette-nose.toml --out reports/silhouette/nose --no-progress -q
	$(VSAA) render datasets/wing-silhouette-tail.toml --out reports/silhouette/tail --no-progress -q
	$(PY) -m evaluation.detection.silhouette reports/silhouette/nose reports/silhouette/tail --out reports/silhouette/cross_section.csv

detect-mirror: $(STAMP) ## The window's mirror choice vs the last spans' ('history'), per frame and through the chain, on the rendered suite's sense detections, never renders -> reports/suite-fg/mirror.md
	$(PY) -m evaluation.detection.chain mirror reports/suite-fg --method sense

detect-benchmark: reports/suite-fg/table.md ## Alias: the encounter-suite detection benchmark -> reports/suite-fg (table in evaluation/detection/README.md)

# the false-alarm suite: intruder-free flyovers on other islands, clouds, haze, a low sun; held out whole and scored
# at the thresholds the encounter suite tuned (hence its table.md first)
reports/suite-fa/table.md: $(STAMP) $(wildcard datasets/suite-fa/*.toml) reports/suite-fg/table.md ## Held-out false-alarm suite: 600 intruder-free frames on Maui, Hawaii, Lanai, windward Oahu (renders what is missing, ~100 min)
	$(VSAA) benchmark datasets/suite-fa --out reports/suite-fa --methods baseline,sztaki_confirmed,terrain_change,sense --thresholds-from reports/suite-fg --workers 2

detect-false-alarms: reports/suite-fa/table.md ## Alias: the held-out false-alarm suite -> reports/suite-fa (evaluation/detection/README.md)

# the cloud suite: held-out twins of the encounter suite's cloudy tune entries (Kauai, Hilo), scored at its tuned point
reports/suite-cloud/table.md: $(STAMP) $(wildcard datasets/suite-cloud/*.toml) reports/suite-fg/table.md ## Held-out cloud suite: 120 intruder-free frames and one encounter against clouds (renders what is missing, ~25 min)
	$(VSAA) benchmark datasets/suite-cloud --out reports/suite-cloud --methods baseline,sztaki_confirmed,terrain_change,sense --thresholds-from reports/suite-fg --workers 2

detect-clouds: reports/suite-cloud/table.md ## Alias: the held-out cloud suite -> reports/suite-cloud (evaluation/detection/README.md)

# the suite's 1920x1080 / 50 deg part, rendered on its own (suite.toml keeps it out of its render budget)
reports/suite-hd/table.md: $(STAMP) datasets/suite/suite-hd.toml datasets/suite/crossing-above-sinusoid-hd.toml datasets/suite/headon-above-straight-hd.toml datasets/suite/crossing-below-zigzag-hd.toml datasets/suite/flyover-straight-hd.toml ## Detection benchmark at 1920x1080 / 50 deg (renders what is missing, ~85 min)
	$(VSAA) benchmark datasets/suite/suite-hd.toml --out reports/suite-hd --methods baseline,sztaki_confirmed,terrain_change,sense --workers 1

detect-benchmark-hd: reports/suite-hd/table.md ## Alias: the suite's 1920x1080 part -> reports/suite-hd (evaluation/detection/README.md)

bench: bench-rotation bench-eval bench-label bench-render bench-sampling bench-startup bench-scale bench-fg bench-detect ## All benchmarks (ratios against baselines measured in the same run)
