"""c_runtime/nh_math.h, the controller's own elementary functions (deterministic: only IEEE
+ - * / and sqrt), against mpmath: compiled with the real gcc into a small C driver
(tests/c/nh_math_driver.c) that reads raw doubles and writes f(x).  Checked: accuracy in ulp
on the ranges the controllers evaluate (a few thousand points each here; 10^5 each with
``python tests/test_nh_math.py``, bench/nh_math/README.md), C99's special values (+-0, inf, nan,
negative and zero logarithms), that the header's constants are what tools/nh_math_coeffs.py
computes, and that the bits do not depend on the optimisation level or the machine (x86-64
against AArch64 under qemu-aarch64, where it is installed)."""
from __future__ import annotations

import math
import random
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import mpmath as mp
import pytest

ROOT = Path(__file__).resolve().parent.parent
HEADER = ROOT / "c_runtime" / "nh_math.h"
DRIVER = ROOT / "tests" / "c" / "nh_math_driver.c"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{ROOT / 'c_runtime'}"]

sys.path.insert(0, str(ROOT / "tools"))
import nh_math_coeffs  # noqa: E402

mp.mp.prec = 160
MP = {"sin": mp.sin, "cos": mp.cos, "tan": mp.tan, "sinh": mp.sinh, "cosh": mp.cosh,
      "tanh": mp.tanh, "exp": mp.exp, "log": mp.log}

# (function, sampler(rng) -> (x, y), max ulp allowed): the ranges that occur (angles and
# their combinations in the CasADi derivatives; the barrier's logarithms of slacks; pow of
# scale ratios, step lengths and barrier parameters), and wider ones
def _uni(a, b):
    return lambda rng: (rng.uniform(a, b), 0.0)


def _logu(a, b, neg=False):
    def f(rng):
        v = 10.0 ** rng.uniform(a, b)
        return (-v if neg and rng.random() < 0.5 else v, 0.0)
    return f


def _near_pio2(rng):
    k = rng.randint(-20, 20)
    return (k * math.pi / 2 + rng.uniform(-1e-6, 1e-6), 0.0)


def _pow_args(rng):
    x = 10.0 ** rng.uniform(-20, 20)
    y = rng.choice([rng.uniform(-12, 12), float(rng.randint(-12, 12)), 2.3, 1.1, 1.5,
                    1.0 / rng.randint(1, 12)])
    if abs(y * math.log(x)) > 700:
        y = math.copysign(700 / abs(math.log(x)), y)
    return (x, y)


def _pow_near1(rng):
    return (rng.uniform(0.5, 2.0), float(rng.randint(0, 24)))


CASES = [
    ("sin", _uni(-10, 10), 1.0), ("sin", _uni(-1e5, 1e5), 1.0), ("sin", _near_pio2, 1.0),
    ("sin", _logu(-30, 0, neg=True), 1.0),
    ("cos", _uni(-10, 10), 1.0), ("cos", _uni(-1e5, 1e5), 1.0), ("cos", _near_pio2, 1.0),
    ("tan", _uni(-10, 10), 3.0), ("tan", _uni(-1.5, 1.5), 3.0),
    ("exp", _uni(-745, 709.7), 1.0), ("exp", _uni(-2, 2), 1.0),
    ("log", _logu(-300, 300), 1.0), ("log", _uni(0.5, 2.0), 1.0),
    ("log", lambda rng: (1.0 + rng.uniform(-1e-6, 1e-6), 0.0), 1.0),
    ("pow", _pow_args, 3.0), ("pow", _pow_near1, 3.0),
    ("sinh", _uni(-1, 1), 2.0), ("sinh", _uni(-30, 30), 2.0), ("sinh", _uni(709, 710), 2.0),
    ("cosh", _uni(-30, 30), 2.0), ("tanh", _uni(-1, 1), 3.0), ("tanh", _uni(-30, 30), 3.0),
]


def build_driver(out: Path, cc: str = "gcc", opt: str = "-O2", extra=()) -> Path:
    exe = out / f"nh_math_driver_{cc.replace('-', '_')}{opt}"
    r = subprocess.run([cc, opt, *CFLAGS, *extra, str(DRIVER), "-o", str(exe), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    return exe


def call(exe, fname: str, args, runner=()) -> list:
    data = b"".join(struct.pack("<2d", x, y) for x, y in args)
    r = subprocess.run([*runner, str(exe), fname], input=data, capture_output=True, check=True)
    return list(struct.unpack(f"<{len(args)}d", r.stdout))


def exact(fname: str, x: float, y: float):
    if fname == "pow":
        return mp.power(mp.mpf(x), mp.mpf(y))
    return MP[fname](mp.mpf(x))


def ulp_error(got: float, ex) -> float:
    ref = float(ex)
    if math.isinf(ref):
        return 0.0 if got == ref else math.inf
    return float(abs(mp.mpf(got) - ex)) / math.ulp(ref if ref != 0 else 5e-324)


def max_ulp(exe, fname, sampler, n: int, seed: int = 1):
    rng = random.Random(seed)
    args = [sampler(rng) for _ in range(n)]
    got = call(exe, fname, args)
    errs = [ulp_error(g, exact(fname, x, y)) for g, (x, y) in zip(got, args)]
    i = max(range(n), key=errs.__getitem__)
    return errs[i], args[i]


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    return build_driver(tmp_path_factory.mktemp("nh_math"))


@pytest.mark.parametrize("case", range(len(CASES)), ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_accuracy_against_mpmath(driver, case):
    fname, sampler, limit = CASES[case]
    err, where = max_ulp(driver, fname, sampler, 2000, seed=case)
    assert err <= limit, (fname, err, where)


INF, NAN = math.inf, math.nan
SPECIAL = [
    ("sin", 0.0, 0.0), ("sin", -0.0, -0.0), ("sin", INF, NAN), ("sin", NAN, NAN),
    ("sin", 5e-324, 5e-324), ("cos", -0.0, 1.0), ("cos", -INF, NAN), ("tan", -0.0, -0.0),
    ("exp", -0.0, 1.0), ("exp", INF, INF), ("exp", -INF, 0.0), ("exp", NAN, NAN),
    ("exp", 710.0, INF), ("exp", -746.0, 0.0),
    ("log", 1.0, 0.0), ("log", 0.0, -INF), ("log", -0.0, -INF), ("log", -1.0, NAN),
    ("log", -INF, NAN), ("log", INF, INF), ("log", NAN, NAN),
    ("sinh", -0.0, -0.0), ("sinh", -INF, -INF), ("cosh", -INF, INF), ("cosh", 0.0, 1.0),
    ("tanh", -0.0, -0.0), ("tanh", INF, 1.0), ("tanh", -INF, -1.0), ("tanh", NAN, NAN),
]
SPECIAL_POW = [
    (NAN, 0.0, 1.0), (1.0, NAN, 1.0), (2.0, NAN, NAN), (NAN, 1.0, NAN), (0.0, -1.0, INF),
    (-0.0, -1.0, -INF), (0.0, 2.0, 0.0), (-8.0, 1.0 / 3.0, NAN), (-2.0, 3.0, -8.0),
    (-2.0, 2.0, 4.0), (-2.0, -3.0, -0.125), (-2.0, 1e300, INF), (-0.5, 2.0 ** 60 + 1, 0.0), (2.0, INF, INF), (0.5, INF, 0.0), (INF, -1.0, 0.0),
    (2.0, 1e300, INF), (2.0, -1e300, 0.0), (4.0, 0.5, 2.0), (9.0, 1.5, 27.0),
]


def _same(a: float, b: float) -> bool:
    if math.isnan(b):
        return math.isnan(a)
    return a == b and math.copysign(1, a) == math.copysign(1, b)


def test_special_values_as_c99(driver):
    for fname, x, want in SPECIAL:
        got = call(driver, fname, [(x, 0.0)])[0]
        assert _same(got, want), (fname, x, got, want)
    got = call(driver, "pow", [(x, y) for x, y, _ in SPECIAL_POW])
    for (x, y, want), g in zip(SPECIAL_POW, got):
        assert _same(g, want), ("pow", x, y, g, want)


def _header_constants() -> dict:
    text = HEADER.read_text()
    out = {}
    for name, body in re.findall(r"static const double (NH_\w+)\[\d+\] = \{(.*?)\};", text, re.S):
        out[name] = [float.fromhex(v) for v in re.findall(r"(-?0x[0-9a-f.]+p[-+]\d+)", body)]
    return out


def test_header_constants_are_the_mpmath_ones():
    computed = nh_math_coeffs.constants()
    assert _header_constants() == computed
    # the splits: pi/2 and ln 2 to well beyond a double
    p, ln2 = computed["NH_PIO2"], computed["NH_LN2"]
    assert abs(sum(map(mp.mpf, p)) - mp.pi / 2) < mp.mpf(2) ** -115
    assert abs(sum(map(mp.mpf, ln2)) - mp.log(2)) < mp.mpf(2) ** -95
    # k times a leading part is exact: |k| <= 2^20 (sin, cos), 2^11 (exp, log)
    assert max(_significant_bits(v) for v in p[:2]) <= 33 and _significant_bits(ln2[0]) <= 42


def _significant_bits(v: float) -> int:
    m = int(abs(math.frexp(v)[0]) * 2.0 ** 53)
    return 53 - ((m & -m).bit_length() - 1)


def _bits_of_all(exe, runner=()):
    rng = random.Random(5)
    out = {}
    for fname, sampler, _ in CASES:
        args = [sampler(rng) for _ in range(300)]
        out[fname, id(sampler)] = [struct.pack("<d", v) for v in call(exe, fname, args, runner)]
    return out


def test_same_bits_at_every_optimisation_level(driver, tmp_path):
    ref = _bits_of_all(driver)
    for opt in ("-O0", "-O3"):
        assert _bits_of_all(build_driver(tmp_path, opt=opt)) == ref, opt


@pytest.mark.skipif(shutil.which("aarch64-linux-gnu-gcc") is None or
                    shutil.which("qemu-aarch64") is None,
                    reason="aarch64-linux-gnu-gcc or qemu-aarch64 missing")
def test_same_bits_on_aarch64(driver, tmp_path):
    """AArch64 has fused multiply-add in every FP unit: -std=c99 keeps gcc from contracting,
    and the bits are the x86-64 ones."""
    exe = build_driver(tmp_path, cc="aarch64-linux-gnu-gcc", extra=("-static",))
    assert _bits_of_all(exe, runner=("qemu-aarch64",)) == _bits_of_all(driver)


if __name__ == "__main__":      # the 10^5-point measurement of bench/nh_math/README.md
    import tempfile
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100000
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_driver(Path(tmp))
        for fname, sampler, _ in CASES:
            err, where = max_ulp(exe, fname, sampler, n, seed=11)
            print(f"{fname:5s} {sampler.__name__ if hasattr(sampler, '__name__') else ''}"
                  f" max {err:.3f} ulp at {where}")
