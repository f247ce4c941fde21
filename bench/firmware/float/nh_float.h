/* nh_float.h -- bench/firmware/float (issue 35, item 4): force-included (gcc -include) into
 * every translation unit of a COPY of a generated OUTDIR to make a single-precision build.
 * Not part of the product.  The system headers come first, with their double prototypes;
 * then every later `double` of the controller, its CasADi functions, the demo and the board
 * file is a float, and the C library's double functions are replaced by their float
 * versions (newlib's sinf, cosf, ...; the OUTDIR is compiled with -DNH_LIBM, so nh_math.h's
 * double kernels are not used).  Floating constants are single precision
 * (-fsingle-precision-constant on the command line). */
#ifndef NH_FLOAT_H
#define NH_FLOAT_H
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define double float

#define sin sinf
#define cos cosf
#define tan tanf
#define asin asinf
#define acos acosf
#define atan atanf
#define atan2 atan2f
#define sinh sinhf
#define cosh coshf
#define tanh tanhf
#define exp expf
#define expm1 expm1f
#define log logf
#define log1p log1pf
#define log10 log10f
#undef log2
#define log2 log2f
#define pow powf
#define sqrt sqrtf
#define cbrt cbrtf
#define hypot hypotf
#define fabs fabsf
#define fmax fmaxf
#define fmin fminf
#define floor floorf
#define ceil ceilf
#define round roundf
#define trunc truncf
#define fmod fmodf
#define copysign copysignf
#define ldexp ldexpf
#define frexp frexpf
#define erf erff

/* the double-precision limits the runtime uses, as float's */
#undef DBL_EPSILON
#define DBL_EPSILON FLT_EPSILON
#undef DBL_MAX
#define DBL_MAX FLT_MAX
#undef DBL_MIN
#define DBL_MIN FLT_MIN
#endif
