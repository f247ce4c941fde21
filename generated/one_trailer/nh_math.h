/* nh_math.h: deterministic elementary functions for the controller.
 *
 * Why: the closed loop amplifies a last-bit difference in one sine (a solve that stops at
 * the acceptable level one iteration earlier or later), and C libraries differ in the last
 * bit: newlib's sin/cos are not glibc's, and glibc itself takes other code paths (FMA or
 * not) on other x86 CPUs.  These functions use only IEEE +, -, *, / and sqrt, which are
 * correctly rounded on every conforming machine, in a fixed order, so the controller
 * computes the same bits on the PC and on the microcontroller.  That needs a build without
 * floating-point contraction (no fused multiply-add): -std=c99 (gcc's default for the
 * generated Makefile), or -ffp-contract=off with other flags.
 *
 * Vehicle-independent and hand-written; the constants below are printed by
 * tools/nh_math_coeffs.py (mpmath at 200 bits: the splits of pi/2 and ln 2, Chebyshev
 * approximations of the reduced functions, rounded to the nearest double).  Accuracy
 * (tests/test_nh_math.py, bench/nh_math/README.md): a few ulp at most; not correctly rounded.
 *
 * After this header, sin cos tan sinh cosh tanh exp log pow name these functions (macros;
 * -DNH_LIBM keeps the C library's).  Outside the fast paths they call the C library:
 * sin/cos/tan for |x| > 2^20 pi/2 (and inf, nan), pow for x = +-0 or an infinite x or y;
 * all other arguments, nan/inf/+-0/negative ones included, are handled here as C99 says.
 * Everything is static: no public symbols.  sin and cos, which the CasADi code calls from
 * hundreds of places, are compiled once per file (noinline under gcc/clang: 25-45 KB less
 * flash on the Cortex-M7 than inlined at every call site, for 1.3-1.8 % more instructions;
 * -DNH_MATH_INLINE inlines them); the rest is inline. */
#ifndef NH_MATH_H
#define NH_MATH_H

#include <math.h>
#include <stdint.h>
#include <string.h>

/* ---- constants (tools/nh_math_coeffs.py) ----------------------------------------------- */
static const double NH_PIO2[3] = {
    0x1.921fb54400000p+0,   /* 1.5707963267341256 */
    0x1.0b4611a600000p-34,   /* 6.077100506303966e-11 */
    0x1.3198a2e037073p-69,   /* 2.0222662487959506e-21 */
};
static const double NH_2_PI[1] = {
    0x1.45f306dc9c883p-1,   /* 0.6366197723675814 */
};
static const double NH_LN2[2] = {
    0x1.62e42fefa3800p-1,   /* 0.6931471805598903 */
    0x1.ef35793c76730p-45,   /* 5.497923018708371e-14 */
};
static const double NH_1_LN2[1] = {
    0x1.71547652b82fep+0,   /* 1.4426950408889634 */
};
static const double NH_SIN[6] = {
    -0x1.5555555555555p-3,   /* -0.16666666666666666 */
    0x1.1111111110bb2p-7,   /* 0.008333333333330948 */
    -0x1.a01a019e83aa2p-13,   /* -0.0001984126983675854 */
    0x1.71de379689090p-19,   /* 2.7557316102534617e-06 */
    -0x1.ae600b01a40ccp-26,   /* -2.505113184128889e-08 */
    0x1.5e0b1995f429ap-33,   /* 1.5918129027234826e-10 */
};
static const double NH_COS[6] = {
    0x1.5555555555555p-5,   /* 0.041666666666666664 */
    -0x1.6c16c16c16967p-10,   /* -0.0013888888888887398 */
    0x1.a01a019f4eafap-16,   /* 2.4801587298765665e-05 */
    -0x1.27e4fa17d9864p-22,   /* -2.7557317271718644e-07 */
    0x1.1eeb68e8b2372p-29,   /* 2.087614626607931e-09 */
    -0x1.907da304ce77bp-37,   /* -1.1382632258093615e-11 */
};
static const double NH_EXP[11] = {
    0x1.0000000000000p-1,   /* 0.5 */
    0x1.5555555555557p-3,   /* 0.1666666666666667 */
    0x1.5555555555556p-5,   /* 0.04166666666666667 */
    0x1.11111111100dfp-7,   /* 0.008333333333326141 */
    0x1.6c16c16c162d6p-10,   /* 0.0013888888888883752 */
    0x1.a01a01abe6323p-13,   /* 0.00019841269874800683 */
    0x1.a01a01a6d7831p-16,   /* 2.4801587325533502e-05 */
    0x1.71de0237484cdp-19,   /* 2.75572554255029e-06 */
    0x1.27e4db67ac2b0p-22,   /* 2.7557273661174726e-07 */
    0x1.af4ddda1c08cdp-26,   /* 2.5105206475334834e-08 */
    0x1.1f72fc83bcbc7p-29,   /* 2.091467944897855e-09 */
};
static const double NH_LOG[8] = {
    0x1.5555555555555p-1,   /* 0.6666666666666666 */
    0x1.9999999999a38p-2,   /* 0.4000000000000088 */
    0x1.2492492476ccap-2,   /* 0.28571428570803603 */
    0x1.c71c7201593cap-3,   /* 0.22222222391715568 */
    0x1.745cf9047e55ep-3,   /* 0.18181795639956538 */
    0x1.3b1c355ddb480p-3,   /* 0.153862397124076 */
    0x1.0fbe957ed02d3p-3,   /* 0.13268772881749288 */
    0x1.0c039fe4bea01p-3,   /* 0.13086628834555827 */
};
static const double NH_SINH[8] = {
    0x1.5555555555555p-3,   /* 0.16666666666666666 */
    0x1.1111111111111p-7,   /* 0.008333333333333333 */
    0x1.a01a01a01a001p-13,   /* 0.00019841269841269773 */
    0x1.71de3a556f96cp-19,   /* 2.755731922404034e-06 */
    0x1.ae6456792a77fp-26,   /* 2.505210836405804e-08 */
    0x1.612467ccb2260p-33,   /* 1.6059048396350562e-10 */
    0x1.ae777c36fd5b6p-41,   /* 7.646625361656657e-13 */
    0x1.99f0806c2628dp-49,   /* 2.8445264169895285e-15 */
};

#if defined(__GNUC__) && !defined(NH_MATH_INLINE)
#define NHM_OUTLINE static __attribute__((noinline, unused))
#else
#define NHM_OUTLINE static inline
#endif

static inline uint64_t nhm_bits(double x) { uint64_t u; memcpy(&u, &x, sizeof u); return u; }
static inline double nhm_from_bits(uint64_t u) { double x; memcpy(&x, &u, sizeof x); return x; }

/* a + b = s + *e exactly (Knuth's two-sum, any order of magnitude) */
static inline double nhm_two_sum(double a, double b, double *e)
{
    double s = a + b, bb = s - a;
    *e = (a - (s - bb)) + (b - bb);
    return s;
}

/* a * b = p + *e exactly (Dekker's product with Veltkamp's split; |a|, |b| < 2^995) */
static inline double nhm_two_prod(double a, double b, double *e)
{
    double p = a * b, ca = 134217729.0 * a, cb = 134217729.0 * b;
    double ah = ca - (ca - a), al = a - ah, bh = cb - (cb - b), bl = b - bh;
    *e = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
    return p;
}

/* ---- sin, cos, tan ---------------------------------------------------------------------- */

#define NHM_TRIG_MAX 0x1.921fb54442d18p+20        /* 2^20 pi/2: the reduction's range */

/* x = k pi/2 + (*hi + *lo), |*hi| <= pi/4 (1 + 2^-20), for |x| <= NHM_TRIG_MAX: Cody and
 * Waite's reduction with pi/2 = P0 + P1 + P2 (P0, P1 with 33 bits, so k P0 and k P1 are
 * exact for |k| <= 2^20; x - k P0 is exact too), the rest as an exact two-sum. */
static inline long nhm_rem_pio2(double x, double *hi, double *lo)
{
    double fk = x * NH_2_PI[0], dk, r, t, e, l;
    long k = (long)(fk < 0.0 ? fk - 0.5 : fk + 0.5);
    dk = (double)k;
    r = x - dk * NH_PIO2[0];
    t = nhm_two_sum(r, -(dk * NH_PIO2[1]), &e);
    l = e - dk * NH_PIO2[2];
    *hi = nhm_two_sum(t, l, lo);
    return k;
}

/* sin(hi + lo) and cos(hi + lo) for |hi| <= pi/4 (1 + 2^-20), |lo| <= ulp(hi); the _0
 * versions for lo = 0 (no reduction: |x| <= pi/4) */
static inline double nhm_sin_poly(double z)
{
    const double *S = NH_SIN;
    return S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5]))));
}

static inline double nhm_cos_poly(double z)
{
    const double *C = NH_COS;
    return C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5]))));
}

static inline double nhm_sin_kernel(double hi, double lo)
{
    double z = hi * hi;
    return hi + (hi * z * nhm_sin_poly(z) + lo);
}

static inline double nhm_sin_kernel_0(double x)
{
    double z = x * x;
    return x + x * z * nhm_sin_poly(z);
}

/* 1 - z/2 rounded to w, plus its rounding error (1 - w) - z/2 (exact), plus the rest */
static inline double nhm_cos_kernel(double hi, double lo)
{
    double z = hi * hi, hz = 0.5 * z, w = 1.0 - hz;
    return w + (((1.0 - w) - hz) + (z * z * nhm_cos_poly(z) - hi * lo));
}

static inline double nhm_cos_kernel_0(double x)
{
    double z = x * x, hz = 0.5 * z, w = 1.0 - hz;
    return w + (((1.0 - w) - hz) + z * z * nhm_cos_poly(z));
}

#define NHM_PIO4 0x1.921fb54442d18p-1              /* pi/4 rounded */

/* the quadrant k mod 4 and the reduced argument of x; pi/4 < |x| <= NHM_TRIG_MAX */
static inline unsigned nhm_reduce(double x, double *hi, double *lo)
{
    return (unsigned)((unsigned long)nhm_rem_pio2(x, hi, lo) & 3ul);
}

NHM_OUTLINE double nh_sin(double x)
{
    double hi, lo, ax = fabs(x);
    if (ax <= NHM_PIO4) {                            /* the common case: no reduction */
        if (ax < 0x1p-27) return x;                  /* sin x = x (1 - x^2/6): x, +-0 too */
        return nhm_sin_kernel_0(x);
    }
    if (!(ax <= NHM_TRIG_MAX)) return sin(x);        /* huge, inf, nan: the C library */
    switch (nhm_reduce(x, &hi, &lo)) {
    case 0u: return nhm_sin_kernel(hi, lo);
    case 1u: return nhm_cos_kernel(hi, lo);
    case 2u: return -nhm_sin_kernel(hi, lo);
    default: return -nhm_cos_kernel(hi, lo);
    }
}

NHM_OUTLINE double nh_cos(double x)
{
    double hi, lo, ax = fabs(x);
    if (ax <= NHM_PIO4) return nhm_cos_kernel_0(x);  /* 1 for |x| < 2^-27 and +-0 too */
    if (!(ax <= NHM_TRIG_MAX)) return cos(x);
    switch (nhm_reduce(x, &hi, &lo)) {
    case 0u: return nhm_cos_kernel(hi, lo);
    case 1u: return -nhm_sin_kernel(hi, lo);
    case 2u: return -nhm_cos_kernel(hi, lo);
    default: return nhm_sin_kernel(hi, lo);
    }
}

static inline double nh_tan(double x)
{
    double hi, lo, ax = fabs(x);
    if (ax <= NHM_PIO4) {
        if (ax < 0x1p-27) return x;                  /* tan x = x (1 + x^2/3) */
        return nhm_sin_kernel_0(x) / nhm_cos_kernel_0(x);
    }
    if (!(ax <= NHM_TRIG_MAX)) return tan(x);
    if (nhm_reduce(x, &hi, &lo) & 1u) return -nhm_cos_kernel(hi, lo) / nhm_sin_kernel(hi, lo);
    return nhm_sin_kernel(hi, lo) / nhm_cos_kernel(hi, lo);
}

/* ---- exp, log, pow ---------------------------------------------------------------------- */

/* 2^j as a double, -1022 <= j <= 1023 */
static inline double nhm_pow2(int j) { return nhm_from_bits((uint64_t)(j + 1023) << 52); }

/* e^(hi + lo), |lo| <= ulp(hi); hi not nan: x = k ln2 + r (ln 2 = L0 + L1, k L0 exact),
 * e^r = 1 + r + r^2 E(r) on |r| <= ln2/2, then times 2^k (in two factors near the ends) */
static inline double nhm_exp2(double hi, double lo)
{
    const double *E = NH_EXP;
    double fk, dk, r, p;
    int k;
    if (hi > 709.782712893384) return HUGE_VAL;      /* e^hi > DBL_MAX: overflow */
    if (hi < -745.2) return 0.0;                     /* below half the least subnormal */
    fk = hi * NH_1_LN2[0];
    k = (int)(fk < 0.0 ? fk - 0.5 : fk + 0.5);
    dk = (double)k;
    r = ((hi - dk * NH_LN2[0]) - dk * NH_LN2[1]) + lo;
    p = E[0] + r * (E[1] + r * (E[2] + r * (E[3] + r * (E[4] + r * (E[5] + r * (E[6] +
        r * (E[7] + r * (E[8] + r * (E[9] + r * E[10])))))))));
    p = 1.0 + (r + r * r * p);
    if (k > 1000) return p * nhm_pow2(k - 1000) * 0x1p1000;
    if (k < -1000) return p * nhm_pow2(k + 1000) * 0x1p-1000;
    return p * nhm_pow2(k);
}

static inline double nh_exp(double x)
{
    if (x != x) return x + x;                        /* nan */
    return nhm_exp2(x, 0.0);
}

/* log x = hi + *lo for finite x > 0 (|error| <= 2^-56 absolute, from f^2/2):
 * x = 2^e m, sqrt(2)/2 < m <= sqrt(2), f = m - 1 (exact), s = f / (2 + f),
 * log m = f - (f^2/2 - s (f^2/2 + s^2 L(s^2))) */
static inline double nhm_log2(double x, double *lo)
{
    const double *L = NH_LOG;
    uint64_t u;
    int e = 0;
    double m, f, hf, s, z, R, de, c, a, ea, b, eb, l;
    if (x < 0x1p-1022) {                             /* subnormal: normalise */
        x *= 0x1p54;
        e = -54;
    }
    u = nhm_bits(x);
    e += (int)(u >> 52) - 1023;
    m = nhm_from_bits((u & 0x000fffffffffffffull) | 0x3ff0000000000000ull);   /* [1, 2) */
    if (m > 0x1.6a09e667f3bcdp+0) {                  /* > sqrt(2) */
        m *= 0.5;
        e += 1;
    }
    f = m - 1.0;
    hf = 0.5 * f * f;
    s = f / (2.0 + f);
    z = s * s;
    R = z * (L[0] + z * (L[1] + z * (L[2] + z * (L[3] + z * (L[4] + z * (L[5] + z * (L[6] +
        z * L[7])))))));
    de = (double)e;
    c = s * (hf + R) + de * NH_LN2[1];
    a = nhm_two_sum(de * NH_LN2[0], f, &ea);
    b = nhm_two_sum(a, -hf, &eb);
    l = (ea + eb) + c;
    return nhm_two_sum(b, l, lo);
}

static inline double nh_log(double x)
{
    double lo;
    if (x != x) return x + x;                        /* nan */
    if (x < 0.0) return NAN;                         /* C99: a domain error */
    if (x == 0.0) return -HUGE_VAL;                  /* C99: a pole error */
    if (x > 1.7976931348623157e308) return x;        /* +inf */
    return nhm_log2(x, &lo) + lo;
}

/* x^y for finite x > 0, finite y: e^(y log x) with log x and the product in double-double */
static inline double nhm_pow_pos(double x, double y)
{
    double lhi, llo, phi, plo;
    if (y == 1.0) return x;
    if (y == 2.0) return x * x;
    if (y == 0.5) return sqrt(x);
    lhi = nhm_log2(x, &llo);
    phi = y * lhi;
    if (!(fabs(phi) <= 746.0)) return nhm_exp2(phi, 0.0);   /* overflow / underflow */
    phi = nhm_two_prod(y, lhi, &plo);
    plo += y * llo;
    phi = nhm_two_sum(phi, plo, &plo);
    return nhm_exp2(phi, plo);
}

static inline double nh_pow(double x, double y)
{
    if (y == 0.0 || x == 1.0) return 1.0;            /* C99: even for a nan y or x */
    if (x != x || y != y) return x + y;
    if (fabs(y) > 1.7976931348623157e308 || x == 0.0 || fabs(x) > 1.7976931348623157e308)
        return pow(x, y);                            /* exact special values (C99 F.9.4.4) */
    if (x > 0.0) return nhm_pow_pos(x, y);
    /* negative x: every |y| >= 2^53 is an even integer; below, (long long) truncates exactly */
    if (fabs(y) >= 0x1p53) return nhm_pow_pos(-x, y);
    if ((double)(long long)y != y) return NAN;       /* non-integer y */
    if ((long long)y % 2 != 0) return -nhm_pow_pos(-x, y);   /* odd y keeps the sign */
    return nhm_pow_pos(-x, y);
}

/* ---- sinh, cosh, tanh ------------------------------------------------------------------- */

/* sinh x = x + x^3 P(x^2) for |x| < 1 */
static inline double nhm_sinh_small(double x)
{
    const double *P = NH_SINH;
    double z = x * x;
    double p = P[0] + z * (P[1] + z * (P[2] + z * (P[3] + z * (P[4] + z * (P[5] + z * (P[6] +
        z * P[7]))))));
    return x + x * z * p;
}

static inline double nh_sinh(double x)
{
    double a = fabs(x), e, r;
    if (a < 1.0) return nhm_sinh_small(x);           /* +-0 too */
    if (a != a) return x + x;
    if (a <= 22.0) {
        e = nh_exp(a);
        r = 0.5 * (e - 1.0 / e);
    } else r = nhm_exp2(a - NH_LN2[0], -NH_LN2[1]);  /* e^a / 2 = e^(a - ln 2) (a - L0 exact) */
    return x < 0.0 ? -r : r;
}

static inline double nh_cosh(double x)
{
    double a = fabs(x), e;
    if (a != a) return x + x;
    if (a <= 22.0) {
        e = nh_exp(a);
        return 0.5 * (e + 1.0 / e);
    }
    return nhm_exp2(a - NH_LN2[0], -NH_LN2[1]);     /* e^a / 2, e^-a below half an ulp */
}

static inline double nh_tanh(double x)
{
    double a = fabs(x), s, e, r;
    if (a != a) return x + x;
    if (a < 1.0) {                                   /* sinh / cosh, cosh = sqrt(1 + sinh^2) */
        s = nhm_sinh_small(x);
        return s / sqrt(1.0 + s * s);
    }
    if (a > 22.0) r = 1.0;                           /* 1 - 2 e^-2a rounds to 1 */
    else {
        e = nh_exp(-2.0 * a);
        r = (1.0 - e) / (1.0 + e);
    }
    return x < 0.0 ? -r : r;
}

/* ---- the names -------------------------------------------------------------------------- */

#ifndef NH_LIBM
#undef sin
#undef cos
#undef tan
#undef sinh
#undef cosh
#undef tanh
#undef exp
#undef log
#undef pow
#define sin(x) nh_sin(x)
#define cos(x) nh_cos(x)
#define tan(x) nh_tan(x)
#define sinh(x) nh_sinh(x)
#define cosh(x) nh_cosh(x)
#define tanh(x) nh_tanh(x)
#define exp(x) nh_exp(x)
#define log(x) nh_log(x)
#define pow(x, y) nh_pow(x, y)
#endif

#endif /* NH_MATH_H */
