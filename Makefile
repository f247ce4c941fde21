# nhmpc-codegen -- the two commands a new user needs:
#   make demo   set up (Debian Ipopt + .venv) and park the kinematic car
#   make test   set up and run the test suite
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup demo test bench generated clean

# Debian's Ipopt 3.11 (pkg-config ipopt) and a C toolchain, then a venv with the package.
$(STAMP): pyproject.toml
	@if ! pkg-config --exists ipopt 2>/dev/null || ! command -v gcc >/dev/null || ! command -v pkg-config >/dev/null; then \
	  echo "installing Debian packages: coinor-libipopt-dev pkg-config build-essential"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq coinor-libipopt-dev pkg-config build-essential; \
	fi
	@python3 -m venv --help >/dev/null 2>&1 && python3 -c "import ensurepip" 2>/dev/null || \
	  (DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq python3-venv)
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(VENV)/bin/nhmpc-gen examples/kinematic_car.yaml -o $(OUT)/kinematic_car
	$(MAKE) -s -C $(OUT)/kinematic_car
	$(VENV)/bin/nhmpc-sim $(OUT)/kinematic_car --x0 0,0.2,0,0 --duration 15 \
	  --csv $(OUT)/kinematic_car.csv --plot $(OUT)/kinematic_car.png
	@echo "parallel-parking figure: $(OUT)/kinematic_car.png (closed loop as CSV: $(OUT)/kinematic_car.csv)"

test: setup
	$(PY) -m pytest -q -p no:cacheprovider tests

bench: setup
	$(PY) -m bench

# regenerate the committed output for the example vehicles (and the shipped spec schema)
generated: setup
	for v in unicycle kinematic_car one_trailer two_trailers; do \
	  $(VENV)/bin/nhmpc-gen examples/$$v.yaml -o generated/$$v || exit 1; done
	$(VENV)/bin/nhmpc-gen --schema > nhmpc_codegen/vehicle.schema.json

clean:
	rm -rf $(OUT) build
