# nhmpc-codegen -- the two commands a new user needs:
#   make demo   set up .venv and park the kinematic car: needs only a C compiler, make and
#               python3 with venv (the default riccati backend is C99 + libm); no root
#   make test   set up and run the fast tier of the test suite (minutes; before each commit):
#               also installs Debian's Ipopt 3.11 (the ipopt backend, the suite's reference),
#               pkg-config and build-essential with apt-get (root or sudo) when missing
# and beside them
#   make check  the whole acceptance suite (what CI runs, .ci/run), same set-up
VENV    ?= .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-stamp
OUT     ?= out
PYTHON3 ?= python3
SUDO     = $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup prereqs test-deps demo test check bench generated docs clean

# what the demo needs (tools/demo-prereqs.sh names a missing one in one line, never sudo;
# no $(MAKE) on this line: make -n would run it)
prereqs:
	@CC="$(CC)" PYTHON3="$(PYTHON3)" tools/demo-prereqs.sh

# what the test suite (and the ipopt backend, and make bench) needs on top: Debian's Ipopt 3.11
# (pkg-config ipopt), pkg-config, a C toolchain, ccache and python3-venv, installed when
# missing. Checked on every run, so `make test` after `make demo` still installs Ipopt.
test-deps:
	@if ! pkg-config --exists ipopt 2>/dev/null || ! command -v gcc >/dev/null || ! command -v pkg-config >/dev/null \
	    || ! command -v ccache >/dev/null; then \
	  echo "installing Debian packages: coinor-libipopt-dev pkg-config build-essential ccache"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq coinor-libipopt-dev pkg-config build-essential ccache; \
	fi
	@$(PYTHON3) -m venv --help >/dev/null 2>&1 && $(PYTHON3) -c "import ensurepip" 2>/dev/null || \
	  (DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq python3-venv)

# the venv with the package (from PyPI: no root)
$(STAMP): pyproject.toml
	$(PYTHON3) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $(STAMP)

# prerequisites are made left to right: the checks before the venv
setup: prereqs $(STAMP)

demo: setup
	$(VENV)/bin/nhmpc-gen examples/kinematic_car.yaml -o $(OUT)/kinematic_car
	$(MAKE) -s -C $(OUT)/kinematic_car
	$(VENV)/bin/nhmpc-sim $(OUT)/kinematic_car --x0 0,0.2,0,0 --duration 15 \
	  --csv $(OUT)/kinematic_car.csv --plot $(OUT)/kinematic_car.png
	@echo "parallel-parking figure: $(OUT)/kinematic_car.png (closed loop as CSV: $(OUT)/kinematic_car.csv)"

# the suite on every core: pytest-xdist, one test file per worker (a file's fixtures are built
# once). Two tiers (tests/conftest.py: a module's FAST list names its tests in the fast tier,
# every other test is marked `acceptance`):
#   make test   the fast tier, -m "not acceptance": every module exercised, in minutes
#   make check  everything: the acceptance suite; then the tests marked serial
#               (tests/test_load.py: the shipped deadline under a CPU load they make
#               themselves) alone. Both parts always run; the exit code is the first failure's.
# The suite compiles generated C some hundred times, many of them the same sources (one
# example for several tests, in several workers): Debian's ccache, when installed, replays
# gcc's own output for a source, flags and compiler it has compiled before (NOCCACHE=1: off).
TEST_WORKERS ?= $(shell nproc 2>/dev/null || echo 1)
CCACHE_ON     = $(if $(NOCCACHE),,[ -d /usr/lib/ccache ] && export PATH="/usr/lib/ccache:$$PATH" \
                  CCACHE_MAXSIZE="$${CCACHE_MAXSIZE:-2G}";)
PYTEST       := $(PY) -m pytest -q -p no:cacheprovider
test: test-deps setup
	$(CCACHE_ON) $(PYTEST) -n $(TEST_WORKERS) --dist loadfile -m "not acceptance and not serial" tests

check: test-deps setup
	@$(CCACHE_ON) rc=0; \
	$(PYTEST) -n $(TEST_WORKERS) --dist loadfile -m "not serial" tests || rc=$$?; \
	$(PYTEST) -m serial tests; r=$$?; \
	[ $$rc != 0 ] || rc=$$r; exit $$rc

bench: test-deps setup
	$(PY) -m bench

# regenerate the committed output for the example vehicles (and the shipped spec schema)
generated: setup
	for v in unicycle kinematic_car one_trailer two_trailers; do \
	  $(VENV)/bin/nhmpc-gen examples/$$v.yaml -o generated/$$v || exit 1; done
	$(VENV)/bin/nhmpc-gen --schema > nhmpc_codegen/vehicle.schema.json

# regenerate the reference parts of docs/ (tests/test_docs.py fails when they are stale)
docs: setup
	$(PY) tools/spec_doc.py > docs/spec.md.tmp && mv docs/spec.md.tmp docs/spec.md
	$(PY) tools/api_doc.py docs/c-api.md

clean:
	rm -rf $(OUT) build
