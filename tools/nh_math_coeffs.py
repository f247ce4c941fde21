"""The constants of c_runtime/nh_math.h, computed with mpmath (200 bits): the 3-part split of
pi/2 and the 2-part split of ln 2 for the argument reductions, and near-minimax polynomial
coefficients (Chebyshev approximation, mpmath.chebyfit) of the reduced functions, rounded to
the nearest double.  Run it to print the header's constant block:

    .venv/bin/python tools/nh_math_coeffs.py

tests/test_nh_math.py checks that the header holds exactly these values.
"""
from __future__ import annotations

import mpmath as mp



def rounded(v, bits: int):
    """v rounded to ``bits`` significant bits (an exact mpf)."""
    e = int(mp.floor(mp.log(abs(v), 2)))
    q = mp.mpf(2) ** (bits - 1 - e)
    return mp.nint(v * q) / q


def split(v, bits_hi: int, bits_mid: int | None = None):
    """v = hi (+ mid) + lo: hi (and mid) with few significant bits, so that an integer of
    up to 53 - bits bits times them is exact; lo the rest to a double."""
    hi = rounded(v, bits_hi)
    parts = [hi]
    rest = v - hi
    if bits_mid is not None:
        mid = rounded(rest, bits_mid)
        parts.append(mid)
        rest = rest - mid
    parts.append(mp.mpf(float(rest)))
    return [float(p) for p in parts]


def fit(f, a, b, n: int):
    """Coefficients c0..c(n-1) (lowest first, rounded to doubles) of a degree n-1 Chebyshev
    approximation of f on [a, b], and its maximum absolute error before the rounding."""
    poly, err = mp.chebyfit(f, [a, b], n, error=True)
    return [float(c) for c in reversed(poly)], float(err)


mp.mp.prec = 200
PIO4 = mp.pi / 4 * (1 + mp.mpf(2) ** -20)      # |r| <= pi/4, with a margin for k's rounding
LN2H = mp.log(2) / 2 * (1 + mp.mpf(2) ** -20)
SMAX = (mp.sqrt(2) - 1) / (mp.sqrt(2) + 1) * (1 + mp.mpf(2) ** -20)


def series(coef, n: int = 160):
    """z -> sum_k coef(k) z^k (k < n): the reduced functions without their cancellation at
    small arguments (the Chebyshev nodes come within 1e-49 of 0)."""
    cs = [mp.mpf(coef(k)) for k in range(n)]
    return lambda z: mp.polyval(cs[::-1], z)


def constants() -> dict:
    """name -> value (or list of values) of every constant in nh_math.h."""
    with mp.workprec(200):
        c = {}
        c["NH_PIO2"] = split(mp.pi / 2, 33, 33)           # k * part exact for |k| < 2^20
        c["NH_2_PI"] = [float(2 / mp.pi)]
        c["NH_LN2"] = split(mp.log(2), 42)                # k * hi exact for |k| < 2^11
        c["NH_1_LN2"] = [float(1 / mp.log(2))]
        f = mp.factorial
        # sin r = r + r^3 S(r^2), cos r = 1 - r^2/2 + r^4 C(r^2), |r| <= pi/4 (degree 5 in r^2:
        # 0.13 and 0.006 ulp before the rounding of the coefficients)
        c["NH_SIN"], _ = fit(series(lambda k: (-1) ** (k + 1) / f(2 * k + 3)), 0, PIO4 ** 2, 6)
        c["NH_COS"], _ = fit(series(lambda k: (-1) ** k / f(2 * k + 4)), 0, PIO4 ** 2, 6)
        # e^r = 1 + r + r^2 E(r), |r| <= ln2 / 2
        c["NH_EXP"], _ = fit(series(lambda k: 1 / f(k + 2)), -LN2H, LN2H, 11)
        # log(1+f) = f - (f^2/2 - s (f^2/2 + z L(z))), s = f / (2 + f), z = s^2
        # (2 atanh(s) = 2 s + s z L(z))
        c["NH_LOG"], _ = fit(series(lambda k: mp.mpf(2) / (2 * k + 3)), 0, SMAX ** 2, 8)
        # sinh x = x + x^3 P(x^2), |x| < 1
        c["NH_SINH"], _ = fit(series(lambda k: 1 / f(2 * k + 3)), 0, 1, 8)
    return c


def c_block() -> str:
    lines = []
    for name, vals in constants().items():
        lines.append(f"static const double {name}[{len(vals)}] = {{")
        lines.extend(f"    {v.hex()},   /* {v!r} */" for v in vals)
        lines.append("};")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(c_block(), end="")
