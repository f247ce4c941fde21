#!/bin/sh
# What `make demo` needs, and nothing more: the default riccati backend is plain C99 + libm,
# so a C compiler, make and python3 with venv/ensurepip (the Python packages come from PyPI
# into .venv, no root).  No Ipopt, no pkg-config, no sudo: each missing tool is named in one
# line with how to get it, and the script exits 1.  `make test` installs more (see Makefile).
#   usage: tools/demo-prereqs.sh   (honours CC, MAKE and PYTHON3 from the environment)
CC=${CC:-cc}
MAKE=${MAKE:-make}
PYTHON3=${PYTHON3:-python3}
fail=0
say() { echo "error: $*" >&2; fail=1; }

if ! command -v "$CC" >/dev/null 2>&1; then
  say "no C compiler ($CC): install one, e.g. 'apt-get install build-essential' as root, or pass CC=..."
elif ! printf '#include <math.h>\nint main(void) { return (int)sqrt(0.0); }\n' |
     "$CC" -std=c99 -x c - -o /dev/null -lm >/dev/null 2>&1; then
  say "$CC cannot build a C99 program with libm (C library headers missing?): install build-essential (or libc6-dev)"
fi
command -v "$MAKE" >/dev/null 2>&1 ||
  say "no make ($MAKE): install it, e.g. 'apt-get install make' as root"
if ! command -v "$PYTHON3" >/dev/null 2>&1; then
  say "no python3 ($PYTHON3): install Python >= 3.9, e.g. 'apt-get install python3-venv' as root, or pass PYTHON3=..."
elif ! "$PYTHON3" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info < (3, 9))' >/dev/null 2>&1; then
  say "$PYTHON3 lacks venv/ensurepip or is older than 3.9: install python3-venv, e.g. 'apt-get install python3-venv' as root"
fi
exit $fail
