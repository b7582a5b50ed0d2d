# One-command setup: every target installs what it needs itself.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
APT_PKGS := xvfb xauth libxcb-icccm4 libxcb-keysyms1 libxcb-cursor0 libxcb-image0 \
	libxcb-render-util0 libxcb-randr0 libxcb-shape0 libxcb-xfixes0 libxcb-xkb1 \
	libxkbcommon-x11-0 libdbus-1-3 libfontconfig1 libgl1 libegl1 libglx-mesa0 \
	libegl-mesa0 libgl1-mesa-dri
XVFB := xvfb-run -a -s "-screen 0 1600x1000x24"

.PHONY: setup system venv run test check lint format bench bench-ui sheet screenshots clean

setup: system venv

# System packages: installed with apt only when one is missing.
system:
	@missing=$$(for p in $(APT_PKGS); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		echo "Installing system packages: $$missing"; \
		SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing; \
	fi

venv: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt requirements-nodeps.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements-dev.txt
	$(BIN)/python -m pip install -q --no-deps -r requirements-nodeps.txt
	touch $(STAMP)

# Without a display, the main job on the bundled content instead (tools/run_headless.py)
run: setup
	@if [ -n "$$DISPLAY$$WAYLAND_DISPLAY" ]; then $(BIN)/python main.py; \
	else $(BIN)/python tools/run_headless.py; fi

# Python sources the style checks cover (the same list as .pre-commit-config.yaml)
SOURCES := app tests benchmarks tools docs main.py

test: setup check
	$(XVFB) $(BIN)/python -m pytest -q

# The static checks, also run by pre-commit: the floor plan, lint, format, types.
check: venv
	$(BIN)/lint-imports
	$(BIN)/ruff check $(SOURCES)
	$(BIN)/ruff format --check $(SOURCES)
	$(BIN)/mypy

lint: check

format: venv
	$(BIN)/ruff check --fix $(SOURCES)
	$(BIN)/ruff format $(SOURCES)

bench: venv
	$(BIN)/python benchmarks/bench_engine.py

bench-ui: setup
	$(XVFB) $(BIN)/python benchmarks/bench_ui.py

# docs/screenshots/*.png: the application in its main states, on the default project
screenshots: setup
	$(XVFB) $(BIN)/python tools/screenshots.py
	$(XVFB) $(BIN)/python tools/screenshots.py --only authoring

sheet: setup
	$(BIN)/python main.py render --out docs/expressions.png
	$(BIN)/python main.py render --region mouth --no-per-model --out docs/expressions_mouth.png

clean:
	rm -rf $(VENV) .pytest_cache
