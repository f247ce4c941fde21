/* tests/test_obstacle_geometry.py's driver: non-static wrappers of c_runtime/nh_obstacles.h,
 * built as a shared library and called through cffi.  The obstacle set is caller memory of
 * obs_size() bytes; obs_counts reads the work counters (NH_OBS_COUNT) since the last call. */
#include <stddef.h>

static long obs_counter[4];
#define NH_OBS_COUNT(k) (++obs_counter[k])
#include "nh_obstacles.h"

size_t obs_size(void) { return sizeof(nh_obstacles); }
int obs_max(void) { return NH_OBS_MAX; }
int obs_max_v(void) { return NH_OBS_MAX_V; }
int obs_max_a(void) { return NH_OBS_MAX_A; }

int obs_set(void *o, int n, const int *nv, const double *xy, double ox, double oy, int *bad)
{
    return nh_obs_set((nh_obstacles *)o, n, nv, xy, ox, oy, bad);
}

void obs_frame(void *o, double ox, double oy) { nh_obs_frame((nh_obstacles *)o, ox, oy); }

int obs_n(const void *o) { return ((const nh_obstacles *)o)->n; }
int obs_npieces(const void *o) { return ((const nh_obstacles *)o)->npieces; }

/* obstacle j as stored (raw, counter-clockwise) in xy; its vertex count */
int obs_polygon(const void *o, int j, double *raw, double *w)
{
    const nh_obstacles *s = (const nh_obstacles *)o;
    int k;
    for (k = 0; k < s->nv[j]; ++k) {
        raw[2 * k] = s->raw[j][k][0];
        raw[2 * k + 1] = s->raw[j][k][1];
        w[2 * k] = s->w[j][k][0];
        w[2 * k + 1] = s->w[j][k][1];
    }
    return s->nv[j];
}

/* piece p: owner in *owner, vertex indices in vi, working coordinates in xy, circle in
 * circle[3]; its vertex count */
int obs_piece(const void *o, int p, int *owner, int *vi, double *xy, double *circle)
{
    const nh_obstacles *s = (const nh_obstacles *)o;
    int k, j = s->p_obs[p];
    *owner = j;
    for (k = 0; k < s->p_nv[p]; ++k) {
        int v = s->vi[s->p_off[p] + k];
        vi[k] = v;
        xy[2 * k] = s->w[j][v][0];
        xy[2 * k + 1] = s->w[j][v][1];
    }
    circle[0] = s->pcx[p];
    circle[1] = s->pcy[p];
    circle[2] = s->prad[p];
    return s->p_nv[p];
}

void obs_circle(const void *o, int j, double *circle)
{
    const nh_obstacles *s = (const nh_obstacles *)o;
    circle[0] = s->ocx[j];
    circle[1] = s->ocy[j];
    circle[2] = s->orad[j];
}

double obs_separation(const void *o, int piece, const double *a, int na, double *nrm,
                      double *c)
{
    return nh_obs_separation((const nh_obstacles *)o, piece, a, na, nrm, c);
}

int obs_nearest(const void *o, const double *a, int na, int k, int *idx, double *nrm,
                double *c, double *dist)
{
    return nh_obs_nearest((const nh_obstacles *)o, a, na, k, idx, nrm, c, dist);
}

int obs_overlap(const void *o, const double *a, int na, double margin)
{
    return nh_obs_overlap((const nh_obstacles *)o, a, na, margin);
}

double obs_min_distance(const void *o, const double *a, int na, int *piece)
{
    return nh_obs_min_distance((const nh_obstacles *)o, a, na, piece);
}

/* the hull the queries use, for the tests: its vertex count, vertices in xy */
int obs_hull(const double *a, int na, double *xy)
{
    nh_obs_hull h;
    int k;
    nh_obs_hull_build(&h, a, na);
    for (k = 0; k < h.m; ++k) {
        xy[2 * k] = h.v[k][0];
        xy[2 * k + 1] = h.v[k][1];
    }
    return h.m;
}

void obs_counts(long *out)
{
    int k;
    for (k = 0; k < 4; ++k) {
        out[k] = obs_counter[k];
        obs_counter[k] = 0;
    }
}
