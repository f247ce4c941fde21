/* nh_obstacles.h -- polygonal obstacles for the controller's collision rows (C99 + libm).
 *
 * Obstacles are simple polygons in a site's own frame (coordinates up to ~1e10 m), split
 * into convex pieces (ear clipping, then Hertel-Mehlhorn merging: no new vertices; a piece
 * is a list of indices into its polygon).  Queries run in working coordinates
 * w = raw - (ox, oy), which nh_obs_frame re-bases when the setpoint moves; near the origin
 * they carry the polygon's full precision.  A query body is a set of points a (working
 * frame, e.g. a vehicle outline at one or two poses) taken as its convex hull.
 *
 * Separation of hull(a) and a piece: the Euclidean distance when disjoint (> 0), else the
 * largest gap over the separating-axis candidates (the edge normals of both: minus the
 * smallest penetration depth, <= 0).  With it a line nrm.y = c, nrm a unit vector,
 * c = max over the piece's vertices of nrm.v (the piece is in nrm.y <= c) and
 * min over a of nrm.a - c = the separation.
 *
 * #included by c_runtime/nhmpc_runtime.c: every function is static, every name nh_obs_ /
 * NH_OBS_; no malloc, no global mutable state; same inputs -> same bits (build without
 * floating-point contraction, as nh_math.h asks).  A zeroed nh_obstacles is the empty set.
 * Sizes: NH_OBS_MAX obstacles of at most NH_OBS_MAX_V vertices; queries take at most
 * NH_OBS_MAX_A points (query scratch on the stack: about 56 * NH_OBS_MAX_A + 48 *
 * NH_OBS_MAX_V + 9 * NH_OBS_MAX bytes). */
#ifndef NH_OBSTACLES_H
#define NH_OBSTACLES_H

#include <math.h>
#include <stddef.h>

#ifndef NH_OBS_MAX
#define NH_OBS_MAX 64
#endif
#ifndef NH_OBS_MAX_V
#define NH_OBS_MAX_V 16
#endif
#ifndef NH_OBS_MAX_A
#define NH_OBS_MAX_A 64         /* points of one query body */
#endif
#if NH_OBS_MAX < 1 || NH_OBS_MAX_V < 3 || NH_OBS_MAX_V > 255 || NH_OBS_MAX_A < 1
#error "nh_obstacles.h: need NH_OBS_MAX >= 1, 3 <= NH_OBS_MAX_V <= 255, NH_OBS_MAX_A >= 1"
#endif
/* a polygon of n vertices has at most n - 2 pieces of 3 (n - 2) vertex indices in all */
#define NH_OBS_MAX_PIECES (NH_OBS_MAX * (NH_OBS_MAX_V - 2))
#define NH_OBS_POOL (3 * NH_OBS_MAX_PIECES)

/* work counters for tests and benchmarks (k: 0 obstacle circles, 1 piece circles, 2 axis
 * tests of a piece, 3 exact distances); nothing by default */
#ifndef NH_OBS_COUNT
#define NH_OBS_COUNT(k) ((void)0)
#endif

#ifdef __GNUC__
#define NH_OBS_FN static __attribute__((unused))
#else
#define NH_OBS_FN static
#endif

/* nh_obs_set's results; *bad names the obstacle (-1: the call as a whole) */
enum {
    NH_OBS_OK = 0,
    NH_OBS_E_TOO_MANY,          /* n < 0 or n > NH_OBS_MAX (bad = -1) */
    NH_OBS_E_FEW_VERTICES,      /* fewer than 3 vertices */
    NH_OBS_E_MANY_VERTICES,     /* more than NH_OBS_MAX_V */
    NH_OBS_E_NOT_FINITE,        /* inf/nan coordinate, or a polygon wider than 1e150 (bad = -1:
                                 * the origin) */
    NH_OBS_E_SELF_INTERSECTING, /* a repeated vertex, an edge folding back on the previous
                                 * one, or two non-adjacent edges that meet (touching counts) */
    NH_OBS_E_DEGENERATE,        /* all vertices on one line, zero area, or no decomposition
                                 * (numerically degenerate) */
    NH_OBS_E_NULL               /* n > 0 with a NULL array (bad = -1) */
};

typedef struct {
    int n;                                      /* obstacles */
    int npieces;                                /* convex pieces of all obstacles */
    double ox, oy;                              /* working-frame origin (site frame) */
    int nv[NH_OBS_MAX];                         /* vertices of obstacle j */
    double raw[NH_OBS_MAX][NH_OBS_MAX_V][2];    /* as given, counter-clockwise (a clockwise
                                                 * input is stored reversed from vertex 0) */
    double w[NH_OBS_MAX][NH_OBS_MAX_V][2];      /* raw - (ox, oy) */
    int first[NH_OBS_MAX], count[NH_OBS_MAX];   /* obstacle j's pieces: first .. + count - 1 */
    double ocx[NH_OBS_MAX], ocy[NH_OBS_MAX], orad[NH_OBS_MAX];  /* obstacle circle (working) */
    int p_obs[NH_OBS_MAX_PIECES];               /* piece -> obstacle */
    int p_off[NH_OBS_MAX_PIECES];               /* piece -> its first entry of vi */
    unsigned char p_nv[NH_OBS_MAX_PIECES];      /* vertices of the piece (counter-clockwise) */
    unsigned char vi[NH_OBS_POOL];              /* vertex indices into w[p_obs] */
    double pcx[NH_OBS_MAX_PIECES], pcy[NH_OBS_MAX_PIECES], prad[NH_OBS_MAX_PIECES];
} nh_obstacles;

/* ---- predicates (coordinates relative to a nearby point) -------------------------------- */
/* min and max without libm's fmin/fmax (a call on the Cortex-M7) */
NH_OBS_FN double nh_obs_min(double x, double y) { return y < x ? y : x; }
NH_OBS_FN double nh_obs_max(double x, double y) { return y > x ? y : x; }

NH_OBS_FN double nh_obs_orient(const double *a, const double *b, const double *c)
{
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
}

NH_OBS_FN int nh_obs_sgn(double x) { return (x > 0.0) - (x < 0.0); }

/* p within the bounding box of segment [r, s] (for p collinear with it) */
NH_OBS_FN int nh_obs_in_box(const double *r, const double *s, const double *p)
{
    return nh_obs_min(r[0], s[0]) <= p[0] && p[0] <= nh_obs_max(r[0], s[0])
        && nh_obs_min(r[1], s[1]) <= p[1] && p[1] <= nh_obs_max(r[1], s[1]);
}

/* closed segments [p, q] and [r, s] have a point in common */
NH_OBS_FN int nh_obs_seg_meet(const double *p, const double *q, const double *r, const double *s)
{
    int d1 = nh_obs_sgn(nh_obs_orient(r, s, p)), d2 = nh_obs_sgn(nh_obs_orient(r, s, q));
    int d3 = nh_obs_sgn(nh_obs_orient(p, q, r)), d4 = nh_obs_sgn(nh_obs_orient(p, q, s));
    if (d1 * d2 < 0 && d3 * d4 < 0) return 1;
    return (d1 == 0 && nh_obs_in_box(r, s, p)) || (d2 == 0 && nh_obs_in_box(r, s, q))
        || (d3 == 0 && nh_obs_in_box(p, q, r)) || (d4 == 0 && nh_obs_in_box(p, q, s));
}

/* ---- convex decomposition -------------------------------------------------------------- */
typedef struct {
    int np;                                     /* pieces */
    int nv[NH_OBS_MAX_V];                       /* their vertex counts */
    unsigned char v[NH_OBS_MAX_V][NH_OBS_MAX_V];  /* their vertex indices, counter-clockwise */
} nh_obs_parts;

/* p in the closed triangle (a, b, c), counter-clockwise */
NH_OBS_FN int nh_obs_in_tri(const double *a, const double *b, const double *c, const double *p)
{
    return nh_obs_orient(a, b, p) >= 0.0 && nh_obs_orient(b, c, p) >= 0.0
        && nh_obs_orient(c, a, p) >= 0.0;
}

/* Ear clipping of the simple counter-clockwise polygon r[0..n-1] (first ear in index order;
 * straight vertices dropped), then Hertel-Mehlhorn: remove a diagonal whenever the two pieces
 * it joins stay convex, until none can go.  0, or -1 when no ear is found (rounding).
 * Cost O(n^3) for the ears, O(n^4) worst for the merging: set-up time only. */
NH_OBS_FN int nh_obs_decompose(const double (*r)[2], int n, nh_obs_parts *pp)
{
    unsigned char l[NH_OBS_MAX_V], tmp[NH_OBS_MAX_V];
    int m = n, t, u, a, b, ea, eb, k, merged;
    for (k = 0; k < n; ++k) l[k] = (unsigned char)k;
    pp->np = 0;
    while (m > 3) {
        int found = 0;
        for (t = 0; t < m && !found; ++t) {
            int ip = l[(t + m - 1) % m], i = l[t], iq = l[(t + 1) % m], ear = 1;
            double o = nh_obs_orient(r[ip], r[i], r[iq]);
            if (o < 0.0) continue;
            if (o > 0.0) {
                for (u = 0; u < m && ear; ++u) {
                    int v = l[u];
                    if (v != ip && v != i && v != iq && nh_obs_in_tri(r[ip], r[i], r[iq], r[v]))
                        ear = 0;
                }
                if (!ear) continue;
                pp->nv[pp->np] = 3;
                pp->v[pp->np][0] = (unsigned char)ip;
                pp->v[pp->np][1] = (unsigned char)i;
                pp->v[pp->np][2] = (unsigned char)iq;
                ++pp->np;
            }
            for (u = t; u + 1 < m; ++u) l[u] = l[u + 1];   /* clip the ear (or straight vertex) */
            --m;
            found = 1;
        }
        if (!found) return -1;
    }
    {
        double o = nh_obs_orient(r[l[0]], r[l[1]], r[l[2]]);
        if (o < 0.0) return -1;
        if (o > 0.0) {
            pp->nv[pp->np] = 3;
            for (k = 0; k < 3; ++k) pp->v[pp->np][k] = l[k];
            ++pp->np;
        }
    }
    if (pp->np == 0) return -1;
    /* Hertel-Mehlhorn: piece a's edge i->j is piece b's j->i; the union is
     * j .. i (a, forwards) then b's vertices after i up to before j */
    do {
        merged = 0;
        for (a = 0; a < pp->np && !merged; ++a)
            for (ea = 0; ea < pp->nv[a] && !merged; ++ea) {
                int na = pp->nv[a], i = pp->v[a][ea], j = pp->v[a][(ea + 1) % na];
                for (b = a + 1; b < pp->np && !merged; ++b) {
                    int nb = pp->nv[b];
                    for (eb = 0; eb < nb; ++eb)
                        if (pp->v[b][eb] == j && pp->v[b][(eb + 1) % nb] == i) break;
                    if (eb == nb) continue;
                    /* convex at i: a's vertex before i, i, b's after i; at j likewise */
                    if (nh_obs_orient(r[pp->v[a][(ea + na - 1) % na]], r[i],
                                      r[pp->v[b][(eb + 2) % nb]]) < 0.0
                        || nh_obs_orient(r[pp->v[b][(eb + nb - 1) % nb]], r[j],
                                         r[pp->v[a][(ea + 2) % na]]) < 0.0)
                        continue;
                    for (k = 0; k < na; ++k) tmp[k] = pp->v[a][(ea + 1 + k) % na];
                    for (k = 0; k < nb - 2; ++k) tmp[na + k] = pp->v[b][(eb + 2 + k) % nb];
                    pp->nv[a] = na + nb - 2;
                    for (k = 0; k < pp->nv[a]; ++k) pp->v[a][k] = tmp[k];
                    for (k = b; k + 1 < pp->np; ++k) {
                        pp->nv[k] = pp->nv[k + 1];
                        for (u = 0; u < pp->nv[k]; ++u) pp->v[k][u] = pp->v[k + 1][u];
                    }
                    --pp->np;
                    merged = 1;
                }
            }
    } while (merged);
    return 0;
}

/* ---- validation ------------------------------------------------------------------------- */
/* Checks polygon xy[0..2n-1] and writes its coordinates relative to vertex 0 in r, in
 * counter-clockwise order (a clockwise input reversed from vertex 0: *cw = 1). */
NH_OBS_FN int nh_obs_check(const double *xy, int n, double (*r)[2], int *cw)
{
    int i, j, far = 0, line = 1;
    double area2 = 0.0, best = 0.0;
    if (n < 3) return NH_OBS_E_FEW_VERTICES;
    if (n > NH_OBS_MAX_V) return NH_OBS_E_MANY_VERTICES;
    for (i = 0; i < 2 * n; ++i)
        if (!isfinite(xy[i])) return NH_OBS_E_NOT_FINITE;
    for (i = 0; i < n; ++i) {
        r[i][0] = xy[2 * i] - xy[0];
        r[i][1] = xy[2 * i + 1] - xy[1];
        if (!(fabs(r[i][0]) <= 1e150 && fabs(r[i][1]) <= 1e150)) return NH_OBS_E_NOT_FINITE;
    }
    for (i = 0; i < n; ++i) {                   /* repeated consecutive vertices */
        const double *p = r[i], *q = r[(i + 1) % n];
        if (p[0] == q[0] && p[1] == q[1]) return NH_OBS_E_SELF_INTERSECTING;
    }
    for (i = 1; i < n; ++i) {                   /* all on the line through r[0] and r[far] */
        double d2 = r[i][0] * r[i][0] + r[i][1] * r[i][1];
        if (d2 > best) { best = d2; far = i; }
    }
    for (i = 1; i < n && line; ++i)
        if (r[far][0] * r[i][1] - r[far][1] * r[i][0] != 0.0) line = 0;
    if (line) return NH_OBS_E_DEGENERATE;
    for (i = 0; i < n; ++i) {                   /* an edge folding back on the previous one */
        const double *p = r[(i + n - 1) % n], *v = r[i], *q = r[(i + 1) % n];
        if (nh_obs_orient(p, v, q) == 0.0
            && (p[0] - v[0]) * (q[0] - v[0]) + (p[1] - v[1]) * (q[1] - v[1]) > 0.0)
            return NH_OBS_E_SELF_INTERSECTING;
    }
    for (i = 0; i < n; ++i)                     /* non-adjacent edges i, j */
        for (j = i + 2; j < n; ++j) {
            if (i == 0 && j == n - 1) continue;
            if (nh_obs_seg_meet(r[i], r[i + 1], r[j], r[(j + 1) % n]))
                return NH_OBS_E_SELF_INTERSECTING;
        }
    for (i = 0; i < n; ++i) {
        const double *p = r[i], *q = r[(i + 1) % n];
        area2 += p[0] * q[1] - p[1] * q[0];
    }
    if (!(area2 != 0.0)) return NH_OBS_E_DEGENERATE;
    *cw = area2 < 0.0;
    if (*cw)
        for (i = 1, j = n - 1; i < j; ++i, --j) {
            double t0 = r[i][0], t1 = r[i][1];
            r[i][0] = r[j][0]; r[i][1] = r[j][1];
            r[j][0] = t0; r[j][1] = t1;
        }
    return NH_OBS_OK;
}

/* ---- frame ------------------------------------------------------------------------------ */
/* Re-bases the working coordinates to origin (ox, oy): w = raw - origin, and the circles'
 * centres (bounding-box midpoints in w; the radii, from set time, do not change).
 * Cost: 2 subtractions per stored vertex, 4 comparisons per piece vertex. */
NH_OBS_FN void nh_obs_frame(nh_obstacles *o, double ox, double oy)
{
    int j, k, p;
    o->ox = ox;
    o->oy = oy;
    for (j = 0; j < o->n; ++j) {
        double x0 = HUGE_VAL, x1 = -HUGE_VAL, y0 = HUGE_VAL, y1 = -HUGE_VAL;
        for (k = 0; k < o->nv[j]; ++k) {
            double x = o->raw[j][k][0] - ox, y = o->raw[j][k][1] - oy;
            o->w[j][k][0] = x;
            o->w[j][k][1] = y;
            x0 = nh_obs_min(x0, x); x1 = nh_obs_max(x1, x); y0 = nh_obs_min(y0, y); y1 = nh_obs_max(y1, y);
        }
        o->ocx[j] = 0.5 * (x0 + x1);
        o->ocy[j] = 0.5 * (y0 + y1);
    }
    for (p = 0; p < o->npieces; ++p) {
        const double (*w)[2] = (const double (*)[2])o->w[o->p_obs[p]];
        const unsigned char *vi = o->vi + o->p_off[p];
        double x0 = HUGE_VAL, x1 = -HUGE_VAL, y0 = HUGE_VAL, y1 = -HUGE_VAL;
        for (k = 0; k < o->p_nv[p]; ++k) {
            double x = w[vi[k]][0], y = w[vi[k]][1];
            x0 = nh_obs_min(x0, x); x1 = nh_obs_max(x1, x); y0 = nh_obs_min(y0, y); y1 = nh_obs_max(y1, y);
        }
        o->pcx[p] = 0.5 * (x0 + x1);
        o->pcy[p] = 0.5 * (y0 + y1);
    }
}

/* radius about the bounding-box midpoint of r[idx[0..n-1]] (idx NULL: 0..n-1), inflated so
 * that the re-based centres' rounding stays inside */
NH_OBS_FN double nh_obs_radius(const double (*r)[2], const unsigned char *idx, int n)
{
    double x0 = HUGE_VAL, x1 = -HUGE_VAL, y0 = HUGE_VAL, y1 = -HUGE_VAL, cx, cy, m = 0.0;
    int k;
    for (k = 0; k < n; ++k) {
        const double *v = r[idx ? idx[k] : k];
        x0 = nh_obs_min(x0, v[0]); x1 = nh_obs_max(x1, v[0]); y0 = nh_obs_min(y0, v[1]); y1 = nh_obs_max(y1, v[1]);
    }
    cx = 0.5 * (x0 + x1);
    cy = 0.5 * (y0 + y1);
    for (k = 0; k < n; ++k) {
        const double *v = r[idx ? idx[k] : k];
        double dx = v[0] - cx, dy = v[1] - cy;
        m = nh_obs_max(m, dx * dx + dy * dy);
    }
    return sqrt(m) * (1.0 + 1e-12);
}

/* ---- set -------------------------------------------------------------------------------- */
/* Validates n polygons (n_vertices[j] vertices each; xy all of them, x,y pairs, site frame)
 * and, only if all are valid, replaces the stored set and re-bases it to (ox, oy).  Returns
 * NH_OBS_OK or NH_OBS_E_*, the first failing obstacle in *bad (-1 for the call as a whole;
 * bad may be NULL).  n = 0 clears.  Checks in order: count, finite, repeated vertex,
 * collinear, fold-back, crossing edges, area, decomposition.  Cost: O(n_v^2) per polygon
 * for the crossings, O(n_v^4) worst for the decomposition (done twice: in the validation,
 * then when stored); 64 random non-convex polygons of 16 vertices: ~5.8 M instructions on the
 * Cortex-M7 (set-up, not per step). */
NH_OBS_FN int nh_obs_set(nh_obstacles *o, int n, const int *n_vertices, const double *xy,
                         double ox, double oy, int *bad)
{
    double r[NH_OBS_MAX_V][2];
    nh_obs_parts parts;
    int j, k, p, off, cw, e;
    if (bad) *bad = -1;
    if (n < 0 || n > NH_OBS_MAX) return NH_OBS_E_TOO_MANY;
    if (n > 0 && (n_vertices == NULL || xy == NULL)) return NH_OBS_E_NULL;
    if (!isfinite(ox) || !isfinite(oy)) return NH_OBS_E_NOT_FINITE;
    for (j = 0, off = 0; j < n; off += 2 * n_vertices[j], ++j) {
        e = nh_obs_check(xy + off, n_vertices[j], r, &cw);
        if (e == NH_OBS_OK && nh_obs_decompose((const double (*)[2])r, n_vertices[j], &parts) != 0)
            e = NH_OBS_E_DEGENERATE;
        if (e != NH_OBS_OK) {
            if (bad) *bad = j;
            return e;
        }
    }
    o->n = n;
    o->npieces = 0;
    for (j = 0, off = 0, p = 0; j < n; off += 2 * n_vertices[j], ++j) {
        const double *v = xy + off;
        int nv = n_vertices[j];
        (void)nh_obs_check(v, nv, r, &cw);      /* valid: r counter-clockwise */
        (void)nh_obs_decompose((const double (*)[2])r, nv, &parts);
        o->nv[j] = nv;
        for (k = 0; k < nv; ++k) {
            int s = (cw && k > 0) ? nv - k : k;
            o->raw[j][k][0] = v[2 * s];
            o->raw[j][k][1] = v[2 * s + 1];
        }
        o->orad[j] = nh_obs_radius((const double (*)[2])r, NULL, nv);
        o->first[j] = o->npieces;
        o->count[j] = parts.np;
        for (k = 0; k < parts.np; ++k, ++o->npieces) {
            int q = o->npieces, u;
            o->p_obs[q] = j;
            o->p_off[q] = p;
            o->p_nv[q] = (unsigned char)parts.nv[k];
            for (u = 0; u < parts.nv[k]; ++u) o->vi[p++] = parts.v[k][u];
            o->prad[q] = nh_obs_radius((const double (*)[2])r, parts.v[k], parts.nv[k]);
        }
    }
    nh_obs_frame(o, ox, oy);
    return NH_OBS_OK;
}

/* ---- query body ------------------------------------------------------------------------- */
typedef struct {
    int m;                                      /* hull vertices (1: a point, 2: a segment) */
    double v[NH_OBS_MAX_A][2];                  /* counter-clockwise */
    double n[NH_OBS_MAX_A][2];                  /* outward unit normal of edge v[k] -> v[k+1] */
    double len[NH_OBS_MAX_A];                   /* its length */
    double cx, cy, r, mag;                      /* bounding circle; |cx| + |cy| */
} nh_obs_hull;

/* Convex hull of a[0..2na-1], 1 <= na <= NH_OBS_MAX_A (Andrew's monotone chain, collinear
 * points dropped), its edge normals and circle.  Cost for 8 points: ~30 comparisons to sort, ~16 orientation tests,
 * m square roots and divisions. */
NH_OBS_FN void nh_obs_hull_build(nh_obs_hull *h, const double *a, int na)
{
    double s[NH_OBS_MAX_A][2], c[2 * NH_OBS_MAX_A + 1][2];
    double x0 = HUGE_VAL, x1 = -HUGE_VAL, y0 = HUGE_VAL, y1 = -HUGE_VAL, m2 = 0.0;
    int i, j, k = 0, t, same = 1;
    h->m = 0;
    if (na < 1) return;                         /* (the callers check) */
    for (i = 0; i < na; ++i) {                  /* insertion sort by (x, y) */
        double x = a[2 * i], y = a[2 * i + 1];
        same = same && x == a[0] && y == a[1];
        for (j = i; j > 0 && (s[j - 1][0] > x || (s[j - 1][0] == x && s[j - 1][1] > y)); --j) {
            s[j][0] = s[j - 1][0];
            s[j][1] = s[j - 1][1];
        }
        s[j][0] = x;
        s[j][1] = y;
    }
    if (same) {                                 /* one point (na = 1 or all equal) */
        h->m = 1;
        h->v[0][0] = a[0];
        h->v[0][1] = a[1];
    } else {
        for (i = 0; i < na; ++i) {
            while (k >= 2 && nh_obs_orient(c[k - 2], c[k - 1], s[i]) <= 0.0) --k;
            c[k][0] = s[i][0]; c[k][1] = s[i][1]; ++k;
        }
        for (i = na - 2, t = k + 1; i >= 0; --i) {
            while (k >= t && nh_obs_orient(c[k - 2], c[k - 1], s[i]) <= 0.0) --k;
            c[k][0] = s[i][0]; c[k][1] = s[i][1]; ++k;
        }
        h->m = k - 1;
        for (i = 0; i < h->m; ++i) {
            h->v[i][0] = c[i][0];
            h->v[i][1] = c[i][1];
        }
    }
    for (i = 0; i < h->m && h->m > 1; ++i) {
        const double *p = h->v[i], *q = h->v[(i + 1) % h->m];
        double dx = q[0] - p[0], dy = q[1] - p[1], l = sqrt(dx * dx + dy * dy), il = 1.0 / l;
        h->n[i][0] = dy * il;
        h->n[i][1] = -dx * il;
        h->len[i] = l;
    }
    for (i = 0; i < h->m; ++i) {
        x0 = nh_obs_min(x0, h->v[i][0]); x1 = nh_obs_max(x1, h->v[i][0]);
        y0 = nh_obs_min(y0, h->v[i][1]); y1 = nh_obs_max(y1, h->v[i][1]);
    }
    h->cx = 0.5 * (x0 + x1);
    h->cy = 0.5 * (y0 + y1);
    for (i = 0; i < h->m; ++i) {
        double dx = h->v[i][0] - h->cx, dy = h->v[i][1] - h->cy;
        m2 = nh_obs_max(m2, dx * dx + dy * dy);
    }
    h->r = sqrt(m2) * (1.0 + 1e-12);
    h->mag = fabs(h->cx) + fabs(h->cy);
}

/* A lower bound of the separation of hull h and anything inside the circle (cx, cy, r):
 * the circles' gap when they are apart, else -(distance + radii) (no axis overlaps more),
 * less a margin for rounding. */
NH_OBS_FN double nh_obs_bound(const nh_obs_hull *h, double cx, double cy, double r)
{
    double dx = cx - h->cx, dy = cy - h->cy, d = sqrt(dx * dx + dy * dy), rr = r + h->r;
    return (d >= rr ? d - rr : -(d + rr)) - 1e-9 * (1.0 + d + rr + h->mag);
}

/* ---- separation ------------------------------------------------------------------------- */
/* Separation of hull h and piece p (see the top), its line in nrm, c.  When the best axis
 * gap already exceeds thr (the caller's cut-off) it returns that gap at once, nrm and c
 * untouched: a lower bound of the separation.
 * Cost, k piece vertices, m hull vertices: k square roots and divisions, 2 k m dot products
 * for the axes; if disjoint 2 k m more (each pair first tested against the edge's line) and
 * a square root per vertex-vertex candidate; k for c. */
NH_OBS_FN double nh_obs_sep_core(const nh_obstacles *o, int p, const nh_obs_hull *h,
                                 double thr, double *nrm, double *c)
{
    double v[NH_OBS_MAX_V][2], pn[NH_OBS_MAX_V][2], pl[NH_OBS_MAX_V], pc[NH_OBS_MAX_V];
    double best = -HUGE_VAL, bn0 = 1.0, bn1 = 0.0, d = HUGE_VAL, cc, lo;
    const double (*w)[2] = (const double (*)[2])o->w[o->p_obs[p]];
    const unsigned char *vi = o->vi + o->p_off[p];
    int k = o->p_nv[p], m = h->m, f, i, e;
    NH_OBS_COUNT(2);
    for (f = 0; f < k; ++f) {
        v[f][0] = w[vi[f]][0];
        v[f][1] = w[vi[f]][1];
    }
    for (f = 0; f < k; ++f) {                   /* the piece's axes */
        const double *q = v[(f + 1) % k];
        double dx = q[0] - v[f][0], dy = q[1] - v[f][1], l = sqrt(dx * dx + dy * dy);
        double il = 1.0 / l;
        pn[f][0] = dy * il;
        pn[f][1] = -dx * il;
        pl[f] = l;
        pc[f] = pn[f][0] * v[f][0] + pn[f][1] * v[f][1];
        lo = HUGE_VAL;
        for (i = 0; i < m; ++i) lo = nh_obs_min(lo, pn[f][0] * h->v[i][0] + pn[f][1] * h->v[i][1]);
        if (lo - pc[f] > best) { best = lo - pc[f]; bn0 = pn[f][0]; bn1 = pn[f][1]; }
    }
    for (e = 0; e < m && m > 1; ++e) {          /* the hull's axes, turned to point at it */
        double he = h->n[e][0] * h->v[e][0] + h->n[e][1] * h->v[e][1];
        lo = HUGE_VAL;
        for (f = 0; f < k; ++f) lo = nh_obs_min(lo, h->n[e][0] * v[f][0] + h->n[e][1] * v[f][1]);
        if (lo - he > best) { best = lo - he; bn0 = -h->n[e][0]; bn1 = -h->n[e][1]; }
    }
    if (best > thr) return best;
    if (best > 0.0) {                           /* disjoint: closest vertex-edge pair */
        double t0 = bn0, t1 = bn1;
        NH_OBS_COUNT(3);
        for (f = 0; f < k; ++f) {               /* hull vertex i, piece edge f */
            const double *q = v[(f + 1) % k];
            for (i = 0; i < m; ++i) {
                const double *a = h->v[i];
                double s = pn[f][0] * a[0] + pn[f][1] * a[1] - pc[f], tt, dx, dy, dd;
                if (!(s > 0.0 && s < d)) continue;
                dx = a[0] - v[f][0];
                dy = a[1] - v[f][1];
                tt = -pn[f][1] * dx + pn[f][0] * dy;    /* along the edge */
                if (tt > pl[f]) { dx = a[0] - q[0]; dy = a[1] - q[1]; }
                if (tt >= 0.0 && tt <= pl[f]) { d = s; t0 = pn[f][0]; t1 = pn[f][1]; continue; }
                dd = sqrt(dx * dx + dy * dy);
                if (dd < d) { d = dd; t0 = dx / dd; t1 = dy / dd; }
            }
        }
        for (e = 0; e < m && m > 1; ++e) {      /* piece vertex f, hull edge e */
            const double *a = h->v[e], *b = h->v[(e + 1) % m];
            double he = h->n[e][0] * a[0] + h->n[e][1] * a[1];
            for (f = 0; f < k; ++f) {
                double s = h->n[e][0] * v[f][0] + h->n[e][1] * v[f][1] - he, tt, dx, dy, dd;
                if (!(s > 0.0 && s < d)) continue;
                dx = a[0] - v[f][0];            /* from the piece to the hull */
                dy = a[1] - v[f][1];
                tt = h->n[e][1] * dx - h->n[e][0] * dy;     /* along the edge, from a */
                if (tt > h->len[e]) { dx = b[0] - v[f][0]; dy = b[1] - v[f][1]; }
                if (tt >= 0.0 && tt <= h->len[e]) {
                    d = s; t0 = -h->n[e][0]; t1 = -h->n[e][1];
                    continue;
                }
                dd = sqrt(dx * dx + dy * dy);
                if (dd < d) { d = dd; t0 = dx / dd; t1 = dy / dd; }
            }
        }
        if (d < HUGE_VAL) { best = d; bn0 = t0; bn1 = t1; }
    }
    cc = -HUGE_VAL;
    for (f = 0; f < k; ++f) cc = nh_obs_max(cc, bn0 * v[f][0] + bn1 * v[f][1]);
    nrm[0] = bn0;
    nrm[1] = bn1;
    *c = cc;
    if (best <= 0.0) {                          /* overlap: the gap along the line itself */
        lo = HUGE_VAL;
        for (i = 0; i < m; ++i) lo = nh_obs_min(lo, bn0 * h->v[i][0] + bn1 * h->v[i][1]);
        best = nh_obs_min(lo - cc, 0.0);
    }
    return best;
}

/* Separation of hull(a[0..2na-1]) and piece `piece`, with its line (see the top).
 * NAN (nrm = 0, c = 0) for a piece out of range or na outside 1..NH_OBS_MAX_A. */
NH_OBS_FN double nh_obs_separation(const nh_obstacles *o, int piece, const double *a, int na,
                                   double *nrm, double *c)
{
    nh_obs_hull h;
    if (piece < 0 || piece >= o->npieces || na < 1 || na > NH_OBS_MAX_A) {
        nrm[0] = nrm[1] = *c = 0.0;
        return NAN;
    }
    nh_obs_hull_build(&h, a, na);
    return nh_obs_sep_core(o, piece, &h, HUGE_VAL, nrm, c);
}

/* ---- nearest pieces --------------------------------------------------------------------- */
/* The K pieces nearest hull(a[0..2na-1]) (smallest separation first, ties: lower piece
 * index), their lines nrm[2K], c[K] and separations dist[K].  Returns how many (K, or the
 * number of pieces if fewer), -1 for na outside 1..NH_OBS_MAX_A.
 * Obstacles are visited in order of their circles' lower bound and stop once it exceeds
 * the K-th separation found; a piece is skipped when its circle's bound, or its best axis
 * gap, exceeds it.  The result is the same as testing every piece.
 * Cost: the hull (8 points: ~30 comparisons, ~16 orientation tests, m square roots), 64
 * obstacle circles (~12 flops and a square root each), per visited obstacle 64 comparisons
 * to pick it, per visited piece a circle test and the axes (k square roots, 2 k m dot
 * products), per candidate the exact distance (2 k m more).  Measured on the Cortex-M7
 * (qemu mps2-an500 -icount, -O3, fpv5-d16): 64 random non-convex obstacles of 16 vertices
 * (495 pieces) 15 m apart, a 4.5 m x 2 m rectangle at two poses 0.8 m apart: K = 1 ~15 k
 * instructions mean (33 k max; 6 pieces' axes, 3 exact distances), K = 4 ~22 k (50 k max;
 * 9 and 6.5), K = 8 ~30 k.  One nh_obs_separation (hull and one piece) ~3.6 k. */
NH_OBS_FN int nh_obs_nearest(const nh_obstacles *o, const double *a, int na, int K, int *idx,
                             double *nrm, double *c, double *dist)
{
    nh_obs_hull h;
    double lb[NH_OBS_MAX];
    unsigned char done[NH_OBS_MAX];
    int j, cnt = 0;
    if (na < 1 || na > NH_OBS_MAX_A) return -1;
    if (K <= 0 || o->npieces == 0) return 0;
    nh_obs_hull_build(&h, a, na);
    for (j = 0; j < o->n; ++j) {
        NH_OBS_COUNT(0);
        lb[j] = nh_obs_bound(&h, o->ocx[j], o->ocy[j], o->orad[j]);
        done[j] = 0;
    }
    for (;;) {
        int q, p, b = -1;
        for (q = 0; q < o->n; ++q)
            if (!done[q] && (b < 0 || lb[q] < lb[b])) b = q;
        if (b < 0 || (cnt == K && lb[b] > dist[K - 1])) break;
        done[b] = 1;
        for (p = o->first[b]; p < o->first[b] + o->count[b]; ++p) {
            double s, nl[2], cl, thr = HUGE_VAL;
            int pos;
            if (cnt == K) {
                thr = dist[K - 1];
                if (o->count[b] > 1) {
                    NH_OBS_COUNT(1);
                    if (nh_obs_bound(&h, o->pcx[p], o->pcy[p], o->prad[p]) > thr) continue;
                }
                thr += 1e-9 * (1.0 + fabs(thr) + h.mag + h.r);
            }
            s = nh_obs_sep_core(o, p, &h, thr, nl, &cl);
            if (s > thr) continue;
            if (cnt == K && !(s < dist[K - 1] || (s == dist[K - 1] && p < idx[K - 1]))) continue;
            pos = cnt < K ? cnt++ : K - 1;
            for (; pos > 0 && (dist[pos - 1] > s || (dist[pos - 1] == s && idx[pos - 1] > p));
                 --pos) {
                idx[pos] = idx[pos - 1];
                dist[pos] = dist[pos - 1];
                nrm[2 * pos] = nrm[2 * pos - 2];
                nrm[2 * pos + 1] = nrm[2 * pos - 1];
                c[pos] = c[pos - 1];
            }
            idx[pos] = p;
            dist[pos] = s;
            nrm[2 * pos] = nl[0];
            nrm[2 * pos + 1] = nl[1];
            c[pos] = cl;
        }
    }
    return cnt;
}

/* The smallest separation over all pieces (HUGE_VAL with none), its piece in *piece (-1
 * with none); NAN for na outside 1..NH_OBS_MAX_A.  nh_obs_nearest with K = 1. */
NH_OBS_FN double nh_obs_min_distance(const nh_obstacles *o, const double *a, int na,
                                     int *piece)
{
    double nrm[2], c, d;
    int q, r = nh_obs_nearest(o, a, na, 1, &q, nrm, &c, &d);
    *piece = r == 1 ? q : -1;
    return r == 1 ? d : r == 0 ? HUGE_VAL : NAN;
}

/* 1 if hull(a[0..2na-1]) grown by margin meets an obstacle (a separation < margin), else
 * 0; 1 for na outside 1..NH_OBS_MAX_A.  Stops at the first; circles and axis gaps skip
 * the rest. */
NH_OBS_FN int nh_obs_overlap(const nh_obstacles *o, const double *a, int na, double margin)
{
    nh_obs_hull h;
    int j, p;
    double thr;
    if (na < 1 || na > NH_OBS_MAX_A) return 1;
    nh_obs_hull_build(&h, a, na);
    thr = margin + 1e-9 * (1.0 + fabs(margin) + h.mag + h.r);
    for (j = 0; j < o->n; ++j) {
        if (nh_obs_bound(&h, o->ocx[j], o->ocy[j], o->orad[j]) >= margin) continue;
        for (p = o->first[j]; p < o->first[j] + o->count[j]; ++p) {
            double nl[2], cl;
            if (o->count[j] > 1 && nh_obs_bound(&h, o->pcx[p], o->pcy[p], o->prad[p]) >= margin)
                continue;
            if (nh_obs_sep_core(o, p, &h, thr, nl, &cl) < margin) return 1;
        }
    }
    return 0;
}

#endif /* NH_OBSTACLES_H */
