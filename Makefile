# kbref — one-command set-up, tests, tables and benchmarks.
#   make tables   reproduce the paper's tables and figures into results/ (QUICK=1: reduced sweep)
#   make test     run the test suite
#   make survey   other libraries' KB4 models under the oracle (.venv-survey from PyPI, crates from
#                 crates.io built by cargo in build/survey-rust, Debian's libvisp-dev through apt)
#   make docs     the teaching figures of docs/figures
# Both run `setup` first: Debian packages, the .venv (Debian's numpy/scipy/mrcal) and the
# C++ OpenCV harness are installed once, guarded by a stamp file.

SHELL       := /bin/bash
VENV        := .venv
PY          := $(VENV)/bin/python
STAMP       := $(VENV)/.kbref-setup-done
HARNESS     := build/kbref_ocv_harness
ENGINE_SUFFIX = $(shell /usr/bin/python3 -c 'import importlib.machinery as m; print(m.EXTENSION_SUFFIXES[0])')
ENGINE      = reference/engine/_kb$(ENGINE_SUFFIX)
APT_PKGS    := python3-venv python3-mrcal python3-numpy python3-scipy python3-matplotlib python3-yaml \
               octave libopencv-dev g++ cmake pkg-config time mrgingham
CONSTRAINTS := $(VENV)/constraints.txt
QUICK       ?= 0
PYTEST_ARGS ?=
SURVEY_VENV := .venv-survey
SURVEY_PY   := $(SURVEY_VENV)/bin/python
SURVEY_REQ  := compare/survey/requirements.txt compare/survey/requirements-nodeps.txt
SURVEY_STAMP := $(SURVEY_VENV)/.kbref-survey-done
SURVEY_APT  := libvisp-dev
SURVEY_APT_STAMP := build/.kbref-survey-apt-done
SURVEY_RUST := build/survey-rust/release/kbref-survey-rust
SURVEY_VISP := build/survey-visp
SURVEY_BUILD ?= build/survey
SURVEY_RESULTS ?= results

.PHONY: setup test tables bench bench-stream conformance fixtures parity survey docs mutants clean

setup: $(STAMP) $(HARNESS) $(ENGINE)

$(STAMP): pyproject.toml setup.py Makefile
	@echo "== kbref setup: Debian packages"
	@missing=$$(for p in $(APT_PKGS); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "   installing:" $$missing; \
	  SUDO=; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing >/dev/null || \
	  { echo "setup: apt-get install failed for: $$missing" >&2; exit 2; }; \
	else echo "   all present"; fi
	@echo "== kbref setup: .venv from Debian's /usr/bin/python3 (system site packages)"
	@[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	@/usr/bin/python3 -c "import numpy, scipy, matplotlib; print('numpy==' + numpy.__version__); print('scipy==' + scipy.__version__); print('matplotlib==' + matplotlib.__version__)" > $(CONSTRAINTS)
	@echo "opencv-contrib-python-headless==4.10.0.84" >> $(CONSTRAINTS)
	@echo "   pip constraints (Debian's versions, never upgraded):" $$(cat $(CONSTRAINTS))
	@PIP_CONSTRAINT=$(CONSTRAINTS) $(PY) -m pip install -q --disable-pip-version-check -e '.[test]'
	@$(PY) -c "import numpy, scipy, cv2, mrcal, matplotlib; \
	  import sys; exp = open('$(CONSTRAINTS)').read().split()[0].split('==')[1]; \
	  assert numpy.__version__ == exp, f'numpy {numpy.__version__} in .venv, expected Debian {exp}'; \
	  print('   numpy', numpy.__version__, '| scipy', scipy.__version__, '| opencv', cv2.__version__, '| mrcal ok | matplotlib', matplotlib.__version__)"
	@touch $@

$(HARNESS): compare/peers/cpp/fisheye_harness.cpp $(STAMP)
	@echo "== kbref setup: C++ harness against Debian's libopencv-dev ($$(pkg-config --modversion opencv4))"
	@mkdir -p build
	@g++ -O2 -std=c++17 -o $@ $< $$(pkg-config --cflags --libs opencv4)

# kbref's compiled engine (reference/engine/kb.c and csvio.c, C99, libm only), a shared library for ctypes, built
# by the build backend (setup.py: the flags a wheel is built with) into the source tree.
$(ENGINE): reference/engine/kb.c reference/engine/kb.h reference/engine/csvio.c reference/engine/csvio.h setup.py $(STAMP)
	@echo "== kbref setup: the compiled engine (gcc, C99, via setup.py build_ext)"
	@$(PY) -W ignore setup.py -q build_ext --inplace >/dev/null

test: setup
	$(PY) -m pytest -q $(PYTEST_ARGS)

tables: setup
	$(PY) -m kbref.compare.tables --quick $(QUICK)

# Speed against the peers in one process, calibration time against views (10 ... 1000; QUICK=1: 10, 50,
# 200) and the command line on 10^6 and 10^7 rows (QUICK=1: 10^6) beside a naive numpy + cv2 script
bench: setup
	$(PY) -m kbref.compare.studies.bench
	$(PY) -m kbref.compare.studies.scaling --quick "$(QUICK)"
	$(PY) -m kbref.compare.studies.stream_bench $(if $(filter-out 0,$(QUICK)),--rows 1000000)

# kbref project/backproject on 10^6 and 10^7 rows under /usr/bin/time -v (time, peak memory)
bench-stream: setup
	$(PY) -m kbref.compare.studies.stream_bench

# The conformance survey: GTSAM, pycolmap, PoseLib, Project Aria tools and SymForce need numpy >= 2,
# which breaks Debian's mrcal, so they get their own venv (Debian's python, no system site packages,
# PyPI only); their drivers write CSVs there, and .venv grades them (results/survey.csv, survey.md).
$(SURVEY_STAMP): $(SURVEY_REQ)
	@echo "== kbref survey: $(SURVEY_VENV) from PyPI (numpy >= 2; never .venv)"
	@[ -x $(SURVEY_PY) ] || /usr/bin/python3 -m venv $(SURVEY_VENV)
	@$(SURVEY_PY) -m pip install -q --disable-pip-version-check -r compare/survey/requirements.txt
	@$(SURVEY_PY) -m pip install -q --disable-pip-version-check --no-deps -r compare/survey/requirements-nodeps.txt
	@touch $@

# Debian's C++ implementations of the survey (ViSP; OpenCV's is the setup's harness), through apt.
$(SURVEY_APT_STAMP): Makefile
	@echo "== kbref survey: Debian packages ($(SURVEY_APT))"
	@mkdir -p build
	@missing=$$(for p in $(SURVEY_APT); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  SUDO=; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing >/dev/null || \
	  { echo "survey: apt-get install failed for: $$missing" >&2; exit 2; }; \
	fi
	@touch $@

$(SURVEY_VISP): compare/survey/cpp/visp_kb4.cpp $(SURVEY_APT_STAMP)
	@echo "== kbref survey: ViSP driver against Debian's libvisp-dev ($$(pkg-config --modversion visp))"
	@g++ -O2 -std=c++17 -o $@ $< $$(pkg-config --cflags --libs visp)

# The crates.io implementations, pinned by compare/survey/rust/Cargo.lock, built by cargo in its own folder.
$(SURVEY_RUST): compare/survey/rust/Cargo.toml compare/survey/rust/Cargo.lock compare/survey/rust/src/main.rs
	@echo "== kbref survey: Rust crates (cargo, build/survey-rust)"
	@cargo build -q --release --locked --manifest-path compare/survey/rust/Cargo.toml --target-dir build/survey-rust

survey: setup $(SURVEY_STAMP) $(SURVEY_RUST) $(SURVEY_VISP)
	@rm -rf $(SURVEY_BUILD) && mkdir -p $(SURVEY_BUILD)
	$(SURVEY_PY) compare/survey/drivers.py --out $(SURVEY_BUILD)
	$(PY) -m kbref.compare.studies.survey $(SURVEY_BUILD) --out $(SURVEY_RESULTS)

# The suite's mutation study: realistic bugs applied one at a time in scratch copies, each against
# the tests that must catch it (tests/suite_mutants.py); prints the score and any survivor.
mutants: setup
	$(PY) -m tests.suite_mutants

# The teaching figures of docs/ (docs/figures/fig1b.png, pipeline.png, asymmetric_gallery.png,
# centroid_bias.png, tutorial_residuals.png; committed).
docs: setup
	$(PY) -m kbref.compare.docs_figures

# Every script that writes fixtures has a target here (tests only check, never write).
conformance: setup
	$(PY) -m kbref.vectors --write fixtures/conformance

fixtures: setup
	$(PY) -m kbref.compare.common.fixture_import
	$(PY) -m kbref.compare.paper.fig6 --make-truth

# Runs the authors' own toolbox functions on the conformance vectors (users who have it).
parity: setup
	@[ -n "$(TOOLBOX)" ] || { echo "usage: make parity TOOLBOX=/path/to/toolbox" >&2; exit 2; }
	$(PY) -m kbref.compare.peers.octave_toolbox --toolbox "$(TOOLBOX)"

clean:
	rm -rf $(VENV) $(SURVEY_VENV) build results .pytest_cache .hypothesis
