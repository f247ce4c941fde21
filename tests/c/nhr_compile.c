/* Translation unit for the portability tests: the solver core alone (as the generated
 * <vehicle>.c includes it), plus one exported entry point so nothing is optimised away. */
#include "nh_riccati.c"

int nhr_compile_entry(void *mem, size_t bytes, const nhr_dims *d, const nhr_problem *p,
                      const double *x0, const nhr_options *o, nhr_info *info);

int nhr_compile_entry(void *mem, size_t bytes, const nhr_dims *d, const nhr_problem *p,
                      const double *x0, const nhr_options *o, nhr_info *info)
{
    nhr_solver *s;
    if (bytes < nhr_work_size(d)) return -1;
    s = nhr_init(mem, bytes, d);
    if (s == NULL) return -1;
    return nhr_solve(s, p, x0, o, info);
}
