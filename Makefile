# The two commands a fresh machine needs: `make demo` and `make test`.
# Both create .venv/ at the repository root, install the project into it and build the
# FMUs (only those whose sources changed) first.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test tbb cc mingw toolchain qemu chromium fmus firmware lint results docs bench loop confusion tune screenshots clean

# editable_mode=compat puts the repository root on sys.path, so that a new package needs
# no reinstall; setuptools warns on every install that this mode is transitional (silenced)
$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required (found %s)" % sys.version.split()[0])'
	@$(MAKE) --no-print-directory tbb cc mingw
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

# Debian's mingw-w64 cross compiler, which builds the compiled plant's win64 DLL that the
# pythonfmu plant FMUs carry beside pythonfmu's win64 binary (fmus/plant_library.py): installed
# when missing and we are root, else a clear message
mingw:
	@command -v x86_64-w64-mingw32-gcc >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
		{ apt-get install -y -q gcc-mingw-w64-x86-64-posix >/dev/null 2>&1 || \
		  { apt-get update -q >/dev/null && apt-get install -y -q gcc-mingw-w64-x86-64-posix >/dev/null; }; }; } || \
		{ echo "x86_64-w64-mingw32-gcc (builds the plant FMUs' win64 compiled plant) is missing and cannot be installed here: run 'sudo apt-get install gcc-mingw-w64-x86-64-posix' and make again" >&2; exit 1; }


# the gimbal firmware's cross compiler and newlib (Debian's gcc-arm-none-eabi and
# libnewlib-arm-none-eabi), and QEMU for its emulated boards (qemu-system-arm): installed
# when missing and we are root (apt-get update first if the package lists are empty), else a
# clear message with the command to run
toolchain:
	@{ command -v arm-none-eabi-gcc >/dev/null 2>&1 && dpkg -s libnewlib-arm-none-eabi >/dev/null 2>&1; } || \
		{ [ "$$(id -u)" = 0 ] && \
		{ apt-get install -y -q --no-install-recommends gcc-arm-none-eabi libnewlib-arm-none-eabi >/dev/null 2>&1 || \
		  { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends gcc-arm-none-eabi libnewlib-arm-none-eabi >/dev/null; }; }; } || \
		{ echo "arm-none-eabi-gcc and newlib (build the gimbal firmware's ARM ports) are missing and cannot be installed here: run 'sudo apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi' and make again" >&2; exit 1; }

qemu:
	@command -v qemu-system-arm >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
		{ apt-get install -y -q --no-install-recommends qemu-system-arm >/dev/null 2>&1 || \
		  { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends qemu-system-arm >/dev/null; }; }; } || \
		{ echo "qemu-system-arm (runs the gimbal firmware's emulated boards) is missing and cannot be installed here: run 'sudo apt-get install qemu-system-arm' and make again" >&2; exit 1; }

# Debian's chromium, the real browser of the monitor's page tests (playwright cannot download
# its own here): installed when missing and we are root, else a clear message
chromium:
	@[ -x /usr/bin/chromium ] || { [ "$$(id -u)" = 0 ] && \
		apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; } || \
		{ echo "chromium (the browser of the monitor's page tests) is missing and cannot be installed here: run 'sudo apt-get install chromium' and make again" >&2; exit 1; }

fmus: $(STAMP) mingw
	$(BIN)/python build.py --if-stale

# every port of the gimbal firmware into build/firmware/<port>/ (ELF, map, size report);
# only what changed is rebuilt
firmware: $(STAMP) toolchain
	$(BIN)/python build.py --kind firmware

demo: fmus
	$(BIN)/gimbal run scenarios/flare_final_mil.toml --out out/flare_final_mil

# two phases: everything else on two workers, then the real-time hardware-in-the-loop
# tests alone (each keeps real time against the virtual gimbal; some add a CPU hog)
test: fmus firmware qemu chromium
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -m "not realtime"
	$(BIN)/python -m pytest -m realtime -n 0

loop: fmus
	$(BIN)/gimbal loop --out out/loop

# the shipped tunings (controllers/data/tuned/): both final controllers, with the extension
# and the demo's preview, tuned on the thesis's non-linear models by gimbal tune (times per
# axis: docs/performance.md)
tune: $(STAMP)
	$(BIN)/gimbal tune --axis inner --out out/tune/inner --seed 0
	$(BIN)/gimbal tune --axis outer --out out/tune/outer --seed 0
	mkdir -p controllers/data/tuned
	cp out/tune/inner/tuning.toml controllers/data/tuned/inner.toml
	cp out/tune/outer/tuning.toml controllers/data/tuned/outer.toml

# the calibration judged on every case of the independent rig (about 20 minutes on 2 cores)
confusion: $(STAMP)
	$(BIN)/python -m tools.confusion --out docs/calibration_confusion.md

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports

results: $(STAMP)
	$(BIN)/gimbal results --out docs

docs: fmus
	$(BIN)/gimbal docs --out docs

bench: fmus firmware qemu
	$(BIN)/python bench/plant_step.py
	$(BIN)/python bench/cosim.py
	$(BIN)/python bench/calibration.py
	$(BIN)/python bench/realtime.py
	$(BIN)/python bench/hil_under_load.py
	$(BIN)/python bench/tune.py --parallel
	$(BIN)/python bench/firmware.py
	$(BIN)/python bench/monitor.py

# the monitor's pages as the README shows them (docs/monitor_*.png)
screenshots: fmus chromium
	$(BIN)/python -m tests.monitor.screenshots --out docs

clean:
	rm -rf $(VENV) build out
