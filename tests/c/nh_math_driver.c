/* tests/test_nh_math.py's driver: reads pairs of doubles (x, y) from stdin, writes f(x) (or
 * pow(x, y)) for the function named by argv[1] to stdout, as raw doubles. */
#include <stdio.h>
#include <string.h>
#include "nh_math.h"

static double f_sin(double x, double y) { (void)y; return sin(x); }
static double f_cos(double x, double y) { (void)y; return cos(x); }
static double f_tan(double x, double y) { (void)y; return tan(x); }
static double f_sinh(double x, double y) { (void)y; return sinh(x); }
static double f_cosh(double x, double y) { (void)y; return cosh(x); }
static double f_tanh(double x, double y) { (void)y; return tanh(x); }
static double f_exp(double x, double y) { (void)y; return exp(x); }
static double f_log(double x, double y) { (void)y; return log(x); }
static double f_pow(double x, double y) { return pow(x, y); }

int main(int argc, char **argv)
{
    static const struct { const char *name; double (*f)(double, double); } fs[] = {
        {"sin", f_sin}, {"cos", f_cos}, {"tan", f_tan}, {"sinh", f_sinh}, {"cosh", f_cosh},
        {"tanh", f_tanh}, {"exp", f_exp}, {"log", f_log}, {"pow", f_pow}};
    double (*f)(double, double) = NULL;
    double a[2];
    size_t i;
    for (i = 0; argc == 2 && i < sizeof fs / sizeof fs[0]; ++i)
        if (strcmp(argv[1], fs[i].name) == 0) f = fs[i].f;
    if (f == NULL) {
        fprintf(stderr, "usage: nh_math_driver sin|cos|tan|sinh|cosh|tanh|exp|log|pow\n");
        return 2;
    }
    while (fread(a, sizeof a[0], 2, stdin) == 2) {
        double r = f(a[0], a[1]);
        if (fwrite(&r, sizeof r, 1, stdout) != 1) return 1;
    }
    return 0;
}
