/* nh_obstacles.h -- run-time polygon obstacles for the nhmpc runtime (issue 34), #included by
 * nhmpc_runtime.c when NH_OBS is 1.  Plain C99 + libm, no allocation, no global state: one
 * nh_obstacles struct (fixed arrays sized by NH_OBS_MAX obstacles of NH_OBS_MAX_V vertices)
 * lives in the controller's handle.
 *
 * - nh_obs_set: checks and stores simple polygons (convex or not, either orientation) given
 *   in absolute coordinates (a site's own, up to 1e12), and splits each into triangles by ear
 *   clipping (no vertex is added: a piece is three vertex indices).
 * - nh_obs_frame: the working coordinates, relative to an origin (the setpoint's position):
 *   raw - origin, exact for nearby numbers, so rows far from the origin see only differences.
 * - nh_obs_separation / nh_obs_nearest / nh_obs_overlap: the signed distance between the
 *   convex hull of a point set (a body's hull vertices at one or more poses) and a piece, the
 *   line that has the piece on its far side, the K nearest pieces, any overlap.
 * All geometric predicates are evaluated in coordinates relative to a polygon's first vertex
 * (validation) or in the working frame (distances). */
#ifndef NH_OBSTACLES_H
#define NH_OBSTACLES_H

#include <math.h>
#include <string.h>

#ifndef NH_OBS_MAX
#define NH_OBS_MAX 64
#endif
#ifndef NH_OBS_MAX_V
#define NH_OBS_MAX_V 16
#endif
#define NH_OBS_MAX_PIECES (NH_OBS_MAX * (NH_OBS_MAX_V - 2))
#ifndef NH_OBS_MAX_A
#define NH_OBS_MAX_A 64             /* points of one hull query (a body over an interval) */
#endif
#define NH_OBS_MAX_PTS NH_OBS_MAX_A

enum {
    NH_OBS_E_TOO_MANY = 1,          /* n < 0 or n > NH_OBS_MAX */
    NH_OBS_E_FEW_VERTICES,          /* fewer than 3 vertices (or NULL arrays with n > 0) */
    NH_OBS_E_MANY_VERTICES,         /* more than NH_OBS_MAX_V */
    NH_OBS_E_NOT_FINITE,            /* a coordinate NaN or infinite (or beyond 1e12) */
    NH_OBS_E_SELF_INTERSECTING,     /* two edges cross or touch (repeated vertices too) */
    NH_OBS_E_DEGENERATE             /* zero area */
};

typedef struct {
    int n;                                  /* obstacles */
    int nv[NH_OBS_MAX];                     /* their vertices */
    int first[NH_OBS_MAX];                  /* index of obstacle i's first vertex */
    double raw[2 * NH_OBS_MAX * NH_OBS_MAX_V];   /* as given, counter-clockwise */
    double w[2 * NH_OBS_MAX * NH_OBS_MAX_V];     /* raw - origin */
    int np;                                 /* pieces (triangles) */
    int tri[3 * NH_OBS_MAX_PIECES];         /* vertex indices (into raw / w), counter-clockwise */
    double circ[3 * NH_OBS_MAX_PIECES];     /* bounding circle (x, y, r), working frame */
} nh_obstacles;

static double nh_obs_cross(double ax, double ay, double bx, double by) { return ax * by - ay * bx; }

/* orientation of (a, b, c): > 0 counter-clockwise */
static double nh_obs_orient(const double *a, const double *b, const double *c)
{
    return nh_obs_cross(b[0] - a[0], b[1] - a[1], c[0] - a[0], c[1] - a[1]);
}

static int nh_obs_on_segment(const double *a, const double *b, const double *p)
{
    return fmin(a[0], b[0]) <= p[0] && p[0] <= fmax(a[0], b[0])
        && fmin(a[1], b[1]) <= p[1] && p[1] <= fmax(a[1], b[1]);
}

/* 1 if segments ab and cd share a point */
static int nh_obs_segments_meet(const double *a, const double *b, const double *c, const double *d)
{
    double o1 = nh_obs_orient(a, b, c), o2 = nh_obs_orient(a, b, d);
    double o3 = nh_obs_orient(c, d, a), o4 = nh_obs_orient(c, d, b);
    if (((o1 > 0 && o2 < 0) || (o1 < 0 && o2 > 0)) && ((o3 > 0 && o4 < 0) || (o3 < 0 && o4 > 0)))
        return 1;
    return (o1 == 0 && nh_obs_on_segment(a, b, c)) || (o2 == 0 && nh_obs_on_segment(a, b, d))
        || (o3 == 0 && nh_obs_on_segment(c, d, a)) || (o4 == 0 && nh_obs_on_segment(c, d, b));
}

/* 0 if the k vertices p (relative to the first) bound a simple polygon, else the error */
static int nh_obs_check_simple(const double *p, int k)
{
    int i, j;
    double area = 0.0;
    for (i = 0; i < k; ++i) {
        const double *a = p + 2 * i, *b = p + 2 * ((i + 1) % k);
        area += nh_obs_cross(a[0], a[1], b[0], b[1]);
        if (a[0] == b[0] && a[1] == b[1]) return NH_OBS_E_SELF_INTERSECTING;
        for (j = i + 1; j < k; ++j) {
            const double *c = p + 2 * j, *d = p + 2 * ((j + 1) % k);
            if (j == i + 1 || (i == 0 && j == k - 1)) {   /* adjacent: only the shared vertex */
                const double *sh = j == i + 1 ? b : a, *o1 = j == i + 1 ? a : b;
                const double *o2 = j == i + 1 ? d : c;
                if (nh_obs_orient(o1, sh, o2) == 0.0
                    && (o2[0] - sh[0]) * (o1[0] - sh[0]) + (o2[1] - sh[1]) * (o1[1] - sh[1]) > 0.0)
                    return NH_OBS_E_SELF_INTERSECTING;    /* folds back onto itself */
                continue;
            }
            if (nh_obs_segments_meet(a, b, c, d)) return NH_OBS_E_SELF_INTERSECTING;
        }
    }
    if (!(fabs(area) > 0.0)) return NH_OBS_E_DEGENERATE;
    return 0;
}

/* ear clipping of the simple counter-clockwise polygon of obstacle i into o->tri */
static void nh_obs_triangulate(nh_obstacles *o, int i)
{
    int idx[NH_OBS_MAX_V], m = o->nv[i], j, guard = 0, f = o->first[i];
    double p[2 * NH_OBS_MAX_V];
    for (j = 0; j < m; ++j) {   /* relative to the first vertex */
        idx[j] = f + j;
        p[2 * j] = o->raw[2 * (f + j)] - o->raw[2 * f];
        p[2 * j + 1] = o->raw[2 * (f + j) + 1] - o->raw[2 * f + 1];
    }
    while (m > 3 && guard++ < 4 * NH_OBS_MAX_V * NH_OBS_MAX_V) {
        int found = 0;
        for (j = 0; j < m && !found; ++j) {
            int a = (j + m - 1) % m, c = (j + 1) % m, q, ear = 1;
            const double *pa = p + 2 * (idx[a] - f), *pb = p + 2 * (idx[j] - f), *pc = p + 2 * (idx[c] - f);
            if (!(nh_obs_orient(pa, pb, pc) > 0.0)) continue;     /* reflex or flat */
            for (q = 0; q < m && ear; ++q) {
                const double *pq = p + 2 * (idx[q] - f);
                if (q == a || q == j || q == c) continue;
                if (nh_obs_orient(pa, pb, pq) >= 0.0 && nh_obs_orient(pb, pc, pq) >= 0.0
                    && nh_obs_orient(pc, pa, pq) >= 0.0) ear = 0;
            }
            if (!ear) continue;
            o->tri[3 * o->np] = idx[a]; o->tri[3 * o->np + 1] = idx[j]; o->tri[3 * o->np + 2] = idx[c];
            ++o->np;
            memmove(idx + j, idx + j + 1, (size_t)(m - j - 1) * sizeof(int));
            --m;
            found = 1;
        }
        if (!found) break;    /* only flat ears left (collinear runs): clip the flattest */
    }
    while (m > 3) {           /* remaining collinear vertices: a fan (zero-area pieces dropped) */
        int a = idx[m - 1], b = idx[0], c = idx[1];
        if (nh_obs_orient(p + 2 * (a - f), p + 2 * (b - f), p + 2 * (c - f)) > 0.0) {
            o->tri[3 * o->np] = a; o->tri[3 * o->np + 1] = b; o->tri[3 * o->np + 2] = c;
            ++o->np;
        }
        memmove(idx, idx + 1, (size_t)(m - 1) * sizeof(int));
        --m;
    }
    if (m == 3 && nh_obs_orient(p + 2 * (idx[0] - f), p + 2 * (idx[1] - f), p + 2 * (idx[2] - f)) > 0.0) {
        o->tri[3 * o->np] = idx[0]; o->tri[3 * o->np + 1] = idx[1]; o->tri[3 * o->np + 2] = idx[2];
        ++o->np;
    }
}

/* the working coordinates relative to (ox, oy) and the pieces' bounding circles */
static void nh_obs_frame(nh_obstacles *o, double ox, double oy)
{
    int i, j, total = o->n > 0 ? o->first[o->n - 1] + o->nv[o->n - 1] : 0;
    for (i = 0; i < total; ++i) {
        o->w[2 * i] = o->raw[2 * i] - ox;
        o->w[2 * i + 1] = o->raw[2 * i + 1] - oy;
    }
    for (i = 0; i < o->np; ++i) {
        double cx = 0.0, cy = 0.0, r = 0.0;
        for (j = 0; j < 3; ++j) { cx += o->w[2 * o->tri[3 * i + j]] / 3.0; cy += o->w[2 * o->tri[3 * i + j] + 1] / 3.0; }
        for (j = 0; j < 3; ++j) {
            double d = hypot(o->w[2 * o->tri[3 * i + j]] - cx, o->w[2 * o->tri[3 * i + j] + 1] - cy);
            if (d > r) r = d;
        }
        o->circ[3 * i] = cx; o->circ[3 * i + 1] = cy; o->circ[3 * i + 2] = r * (1.0 + 1e-12);
    }
}

/* n polygons, n_vertices[i] each, their (x, y) pairs one after the other in xy; 0 or an
 * NH_OBS_E_* code with *bad = the first offending obstacle (-1: n itself).  Checks all
 * before storing: on an error the obstacles are unchanged. */
static int nh_obs_set(nh_obstacles *o, int n, const int *n_vertices, const double *xy,
                      double ox, double oy, int *bad)
{
    int i, j, off = 0, e;
    double p[2 * NH_OBS_MAX_V];
    if (bad) *bad = -1;
    if (n < 0 || n > NH_OBS_MAX) return NH_OBS_E_TOO_MANY;
    if (n > 0 && (n_vertices == NULL || xy == NULL)) return NH_OBS_E_FEW_VERTICES;
    for (i = 0; i < n; ++i) {
        int k = n_vertices[i];
        if (bad) *bad = i;
        if (k < 3) return NH_OBS_E_FEW_VERTICES;
        if (k > NH_OBS_MAX_V) return NH_OBS_E_MANY_VERTICES;
        for (j = 0; j < 2 * k; ++j)
            if (!isfinite(xy[2 * off + j]) || fabs(xy[2 * off + j]) > 1e12) return NH_OBS_E_NOT_FINITE;
        for (j = 0; j < k; ++j) {
            p[2 * j] = xy[2 * (off + j)] - xy[2 * off];
            p[2 * j + 1] = xy[2 * (off + j) + 1] - xy[2 * off + 1];
        }
        if ((e = nh_obs_check_simple(p, k)) != 0) return e;
        off += k;
    }
    if (bad) *bad = -1;
    o->n = n;
    o->np = 0;
    for (i = 0, off = 0; i < n; ++i) {
        int k = n_vertices[i];
        double area = 0.0;
        for (j = 0; j < k; ++j)
            area += nh_obs_cross(xy[2 * (off + j)] - xy[2 * off], xy[2 * (off + j) + 1] - xy[2 * off + 1],
                                 xy[2 * (off + (j + 1) % k)] - xy[2 * off],
                                 xy[2 * (off + (j + 1) % k) + 1] - xy[2 * off + 1]);
        o->nv[i] = k;
        o->first[i] = off;
        for (j = 0; j < k; ++j) {   /* counter-clockwise */
            int s = area > 0.0 ? j : (k - j) % k;
            o->raw[2 * (off + j)] = xy[2 * (off + s)];
            o->raw[2 * (off + j) + 1] = xy[2 * (off + s) + 1];
        }
        nh_obs_triangulate(o, i);
        off += k;
    }
    nh_obs_frame(o, ox, oy);
    return 0;
}

/* the convex hull of the na points a (na <= NH_OBS_MAX_PTS), counter-clockwise, into h;
 * returns its vertex count (Andrew's monotone chain on an insertion-sorted copy) */
static int nh_obs_hull(const double *a, int na, double *h)
{
    double p[2 * NH_OBS_MAX_PTS];
    int i, j, k = 0, t;
    if (na > NH_OBS_MAX_PTS) na = NH_OBS_MAX_PTS;
    for (i = 0; i < na; ++i) {   /* sort by x, then y */
        double x = a[2 * i], y = a[2 * i + 1];
        for (j = i; j > 0 && (p[2 * (j - 1)] > x || (p[2 * (j - 1)] == x && p[2 * (j - 1) + 1] > y)); --j) {
            p[2 * j] = p[2 * (j - 1)]; p[2 * j + 1] = p[2 * (j - 1) + 1];
        }
        p[2 * j] = x; p[2 * j + 1] = y;
    }
    if (na < 3) { memcpy(h, p, (size_t)(2 * na) * sizeof(double)); return na; }
    for (i = 0; i < na; ++i) {
        while (k >= 2 && nh_obs_orient(h + 2 * (k - 2), h + 2 * (k - 1), p + 2 * i) <= 0.0) --k;
        h[2 * k] = p[2 * i]; h[2 * k + 1] = p[2 * i + 1]; ++k;
    }
    for (i = na - 2, t = k + 1; i >= 0; --i) {
        while (k >= t && nh_obs_orient(h + 2 * (k - 2), h + 2 * (k - 1), p + 2 * i) <= 0.0) --k;
        h[2 * k] = p[2 * i]; h[2 * k + 1] = p[2 * i + 1]; ++k;
    }
    return k - 1;
}

/* squared distance from p to segment ab, and the closest point q */
static double nh_obs_point_segment(const double *p, const double *a, const double *b, double *q)
{
    double ex = b[0] - a[0], ey = b[1] - a[1], L = ex * ex + ey * ey, t = 0.0;
    if (L > 0.0) t = ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / L;
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    q[0] = a[0] + t * ex; q[1] = a[1] + t * ey;
    return (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]);
}

/* signed distance between the convex polygons A (ha vertices, counter-clockwise) and B (hb);
 * nrm, c: a line with B in {y : nrm . y <= c}: through B's closest point, normal to A's
 * (disjoint) or the separating axis of the least overlap (overlapping) */
static double nh_obs_convex_separation(const double *A, int ha, const double *B, int hb,
                                       double *nrm, double *c)
{
    int side, i, j;
    double best = -INFINITY, bn[2] = {1.0, 0.0};
    for (side = 0; side < 2; ++side) {     /* SAT: the edge normals of both */
        const double *P = side ? B : A;
        int hp = side ? hb : ha;
        for (i = 0; i < hp; ++i) {
            const double *a = P + 2 * i, *b = P + 2 * ((i + 1) % hp);
            double nx = b[1] - a[1], ny = a[0] - b[0], L = hypot(nx, ny), mina = INFINITY, maxb = -INFINITY;
            if (!(L > 0.0)) continue;
            nx /= L; ny /= L;                  /* outward normal of P's edge */
            if (!side) { nx = -nx; ny = -ny; } /* A's edges: B beyond means n . (a - b) > 0 */
            for (j = 0; j < ha; ++j) { double v = nx * A[2 * j] + ny * A[2 * j + 1]; if (v < mina) mina = v; }
            for (j = 0; j < hb; ++j) { double v = nx * B[2 * j] + ny * B[2 * j + 1]; if (v > maxb) maxb = v; }
            if (mina - maxb > best) { best = mina - maxb; bn[0] = nx; bn[1] = ny; }
        }
    }
    if (best > 0.0) {   /* disjoint: the closest pair among vertex-edge pairs */
        double d2 = INFINITY, pa[2] = {0.0, 0.0}, pb[2] = {0.0, 0.0}, q[2];
        for (i = 0; i < ha; ++i)
            for (j = 0; j < hb; ++j) {
                double e = nh_obs_point_segment(A + 2 * i, B + 2 * j, B + 2 * ((j + 1) % hb), q);
                if (e < d2) { d2 = e; pa[0] = A[2 * i]; pa[1] = A[2 * i + 1]; pb[0] = q[0]; pb[1] = q[1]; }
            }
        for (j = 0; j < hb; ++j)
            for (i = 0; i < ha; ++i) {
                double e = nh_obs_point_segment(B + 2 * j, A + 2 * i, A + 2 * ((i + 1) % ha), q);
                if (e < d2) { d2 = e; pa[0] = q[0]; pa[1] = q[1]; pb[0] = B[2 * j]; pb[1] = B[2 * j + 1]; }
            }
        if (d2 > 0.0) {
            double d = sqrt(d2);
            bn[0] = (pa[0] - pb[0]) / d; bn[1] = (pa[1] - pb[1]) / d;
            best = d;
        }
    }
    nrm[0] = bn[0]; nrm[1] = bn[1];
    *c = -INFINITY;
    for (j = 0; j < hb; ++j) { double v = bn[0] * B[2 * j] + bn[1] * B[2 * j + 1]; if (v > *c) *c = v; }
    return best;
}

static void nh_obs_piece(const nh_obstacles *o, int p, double *B)
{
    int j;
    for (j = 0; j < 3; ++j) { B[2 * j] = o->w[2 * o->tri[3 * p + j]]; B[2 * j + 1] = o->w[2 * o->tri[3 * p + j] + 1]; }
}

/* the signed distance between the convex hull of the na points a and piece p (> 0: their
 * distance; <= 0: overlap, minus the least penetration along an edge normal), and a line
 * nrm . y = c with the piece on its side nrm . y <= c */
#ifdef __GNUC__
__attribute__((unused))
#endif
static double nh_obs_separation(const nh_obstacles *o, int piece, const double *a, int na,
                                double *nrm, double *c)
{
    double h[2 * NH_OBS_MAX_PTS + 2], B[6];
    int ha = nh_obs_hull(a, na, h);
    nh_obs_piece(o, piece, B);
    return nh_obs_convex_separation(h, ha, B, 3, nrm, c);
}

/* the K pieces nearest to the hull of the points a (ascending; ties: lower index first),
 * their lines and distances; returns how many (<= K).  The bounding circles skip pieces that
 * cannot be among them: cost ~ np circle tests + (pieces tested) * 6 ha point-segment
 * distances */
static int nh_obs_nearest(const nh_obstacles *o, const double *a, int na, int K, int *idx,
                          double *nrm, double *c, double *dist)
{
    double h[2 * NH_OBS_MAX_PTS + 2], B[6], cx = 0.0, cy = 0.0, r = 0.0;
    int ha = nh_obs_hull(a, na, h), p, j, cnt = 0;
    if (ha <= 0) return 0;
    for (j = 0; j < ha; ++j) { cx += h[2 * j] / ha; cy += h[2 * j + 1] / ha; }
    for (j = 0; j < ha; ++j) { double d = hypot(h[2 * j] - cx, h[2 * j + 1] - cy); if (d > r) r = d; }
    for (p = 0; p < o->np; ++p) {
        double lb = hypot(o->circ[3 * p] - cx, o->circ[3 * p + 1] - cy) - r - o->circ[3 * p + 2];
        double n2[2], cc, d;
        if (cnt == K && lb > dist[K - 1]) continue;
        nh_obs_piece(o, p, B);
        d = nh_obs_convex_separation(h, ha, B, 3, n2, &cc);
        if (cnt == K && !(d < dist[K - 1])) continue;
        j = cnt < K ? cnt++ : K - 1;
        for (; j > 0 && dist[j - 1] > d; --j) {
            idx[j] = idx[j - 1]; dist[j] = dist[j - 1]; c[j] = c[j - 1];
            nrm[2 * j] = nrm[2 * (j - 1)]; nrm[2 * j + 1] = nrm[2 * (j - 1) + 1];
        }
        idx[j] = p; dist[j] = d; c[j] = cc; nrm[2 * j] = n2[0]; nrm[2 * j + 1] = n2[1];
    }
    return cnt;
}

/* 1 if the hull of the na points a, grown by margin, meets an obstacle (distance < margin) */
static int nh_obs_overlap(const nh_obstacles *o, const double *a, int na, double margin)
{
    int idx[1];
    double nrm[2], c[1], d[1];
    return nh_obs_nearest(o, a, na, 1, idx, nrm, c, d) == 1 && d[0] < margin;
}

#endif
