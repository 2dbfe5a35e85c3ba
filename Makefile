# The two commands a fresh machine needs: `make demo` and `make test`.
# Both create .venv/ at the repository root, install the project into it and build the
# FMUs (only those whose sources changed) first.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test tbb cc chromium fmus lint results docs bench loop confusion tune screenshots clean

# editable_mode=compat puts the repository root on sys.path, so that a new package needs
# no reinstall; setuptools warns on every install that this mode is transitional (silenced)
$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required (found %s)" % sys.version.split()[0])'
	@$(MAKE) --no-print-directory tbb cc
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	PYTHONWARNINGS='ignore:Compat editable installs' \
		$(BIN)/python -m pip install --quiet --config-settings editable_mode=compat -e '.[test]'
	touch $(STAMP)

# Debian's libtbb12, which the Ecos engine of the tests (ecospy) loads: installed when missing
# and we are root (apt-get update first if the package lists are empty), else a clear message
tbb:
	@dpkg -s libtbb12 >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
		{ apt-get install -y -q libtbb12 >/dev/null 2>&1 || \
		  { apt-get update -q >/dev/null && apt-get install -y -q libtbb12 >/dev/null; }; }; } || \
		{ echo "libtbb12 (Intel TBB, loaded by the Ecos engine of the tests) is missing and cannot be installed here: run 'sudo apt-get install libtbb12' and make again" >&2; exit 1; }

# the system C compiler, which builds the standalone C FMUs (build.py --kind c): Debian's gcc
# installed when missing and we are root, else a clear message
cc:
	@command -v gcc >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
		{ apt-get install -y -q gcc libc6-dev >/dev/null 2>&1 || \
		  { apt-get update -q >/dev/null && apt-get install -y -q gcc libc6-dev >/dev/null; }; }; } || \
		{ echo "gcc (builds the C FMUs) is missing and cannot be installed here: run 'sudo apt-get install gcc' and make again" >&2; exit 1; }

# Debian's chromium, the real browser of the monitor's page tests (playwright cannot download
# its own here): installed when missing and we are root, else a clear message
chromium:
	@[ -x /usr/bin/chromium ] || { [ "$$(id -u)" = 0 ] && \
		apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; } || \
		{ echo "chromium (the browser of the monitor's page tests) is missing and cannot be installed here: run 'sudo apt-get install chromium' and make again" >&2; exit 1; }

fmus: $(STAMP)
	$(BIN)/python build.py --if-stale

demo: fmus
	$(BIN)/gimbal run scenarios/flare_final_mil.toml --out out/flare_final_mil

# two phases: everything else on two workers, then the real-time hardware-in-the-loop
# tests alone (each keeps real time against the virtual gimbal; some add a CPU hog)
test: fmus chromium
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -m "not realtime"
	$(BIN)/python -m pytest -m realtime -n 0

loop: fmus
	$(BIN)/gimbal loop --out out/loop

# the shipped tunings (controllers/data/tuned/): the final controllers tuned on the thesis's
# non-linear models by gimbal tune (about 1-3 minutes per axis on one core)
tune: $(STAMP)
	$(BIN)/gimbal tune --axis inner --out out/tune/inner --seed 0
	$(BIN)/gimbal tune --axis outer --out out/tune/outer --seed 0
	mkdir -p controllers/data/tuned
	cp out/tune/inner/tuning.toml controllers/data/tuned/inner.toml
	@echo "out/tune/outer/tuning.toml not shipped: see docs/tuning.md (the outer tuning with the extension trips OVERCURRENT under timing jitter)"

# the calibration judged on every case of the independent rig (about 20 minutes on 2 cores)
confusion: $(STAMP)
	$(BIN)/python -m tests.independent_rig.confusion --out docs/calibration_confusion.md

lint: $(STAMP)
	$(BIN)/ruff check .

results: $(STAMP)
	$(BIN)/gimbal results --out docs

docs: fmus
	$(BIN)/gimbal docs --out docs

bench: fmus
	$(BIN)/python bench/plant_step.py
	$(BIN)/python bench/cosim.py
	$(BIN)/python bench/calibration.py
	$(BIN)/python bench/realtime.py
	$(BIN)/python bench/hil_under_load.py
	$(BIN)/python bench/tune.py --parallel
	$(BIN)/python bench/monitor.py

# the monitor's pages as the README shows them (docs/monitor_*.png)
screenshots: fmus chromium
	$(BIN)/python -m tests.monitor_screenshots --out docs

clean:
	rm -rf $(VENV) build out
