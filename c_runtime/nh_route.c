/* nh_route.c -- a route around the obstacles (issue 34, item 4), #included by
 * nhmpc_runtime.c for a controller with obstacles (NH_OBS).  Vehicle-independent: it sees the
 * vehicle only through G(x) (the model's xdot), its input box, its path rows, its domain and
 * the footprint's collision check of the obstacle rows (nh_obs_hit_at).  docs/parking.md
 * has the measurements behind every choice below.
 *
 * The search (nh_route_plan, called by nh_prepare): hybrid A* over motion primitives, from
 * the goal back to the start (a driftless vehicle runs a primitive backwards with -u, so the
 * route ends exactly at the goal, among the obstacles, and begins within route_goal of the
 * start, in the open; searched forwards it had to hit a box around a goal in a slot, and 3
 * of 5 lane starts found none in 200000 nodes with a box small enough to park from).  With
 * NH_ROUTE_TREES 3 a second tree runs from the start to the goal, and the two take turns (a
 * route then begins exactly at x0, which may be as tight as the goal: TPCAP case 20's start
 * is 0.01 m from an obstacle, and the goal's tree alone uses up its pool without reaching
 * it); measured, it found more routes but parked no more cases, so it is not the default.
 *   - A primitive is a constant input held for one sampling interval dt: every u with u_j in
 *     {lbu_j, 0, ubu_j} but u = 0 (3^nu - 1 of them), integrated with RK4 on x' = G(x) u
 *     (NH_ROUTE_SUB steps).  Every substep state must be inside the domain and the planned
 *     path rows (lbx, ubx: the margins kept, e.g. the hitch limits) and its footprint,
 *     grown by the rows' clearance (margin + sag), off every obstacle: a warm start from the
 *     route then keeps every obstacle row (nh_obs_lines).
 *   - Nodes keep the exact continuous state they were reached with (deviations xi = x - d
 *     from the goal d, so a site's 1e10 m never enter); the search closes cells of a grid
 *     over xi: the position states by half a primitive's reach, every other state by
 *     NH_ROUTE_CELL_ANGLE.  A cell keeps its cheapest node.
 *   - Cost: time, plus NH_ROUTE_SWITCH dt for changing the primitive and NH_ROUTE_CUSP s for
 *     reversing a drive input (an input that moves the position: v, not the steering rate).
 *   - Heuristic: the largest of distance / reach rate (the position, and every state with a
 *     finite route_goal), rates from primitives held NH_ROUTE_RATE_T dt from the start;
 *     weighted by NH_ROUTE_EPS (weighted A*: not the shortest route, a route found fast).
 *     The position's distance is also taken around the obstacles (nh_route_field: hybrid
 *     A*'s "holonomic with obstacles" heuristic, a grid distance to the start; to the goal
 *     its difference from the goal's value, a lower bound by the triangle inequality).
 *   - The end: a node of one tree within route_goal of the other's root (the model;
 *     position: one cell, every other state 0.15), or a new node in a cell of the other
 *     tree near that cell's node.
 *   The search has a pool of route_nodes nodes (no malloc) and stops at the time budget.
 *
 * Following it (nh_route_follow, at the start of every nh_solve): cusps (drive reversals)
 * split the route into legs.  The progress is the route node nearest to the measured state
 * (weighted by the cells) on the current leg, never going back; the solve's setpoint is the
 * node route_ahead nodes further on, at most the leg's cusp, and the goal itself once that
 * is the route's end.  Whenever the target moves on, the warm start is the route's inputs
 * from the progress, rolled out from the measured state (nh_route_guess).  The MPC drives
 * to that pose with its tailored cost and its obstacle rows, which keep it off the
 * obstacles whatever the route says: the route picks the side of every obstacle and the
 * order of the manoeuvres, the MPC parks. */

#ifndef NH_ROUTE_SUB
#define NH_ROUTE_SUB 4            /* RK4 steps (and collision checks) per primitive */
#endif
#ifndef NH_ROUTE_CELL_ANGLE
#define NH_ROUTE_CELL_ANGLE 0.1   /* radians: the grid of every state but the position */
#endif
#ifndef NH_ROUTE_EPS
#define NH_ROUTE_EPS 2.0          /* weight of the heuristic (weighted A*) */
#endif
#ifndef NH_ROUTE_SWITCH
#define NH_ROUTE_SWITCH 0.2       /* extra cost of a changed primitive, in dt */
#endif
#ifndef NH_ROUTE_CUSP
#define NH_ROUTE_CUSP 1.0         /* extra cost of a reversed drive input, in seconds */
#endif
#ifndef NH_ROUTE_RATE_T
#define NH_ROUTE_RATE_T 8         /* dt the heuristic's rate primitives are held */
#endif
#ifndef NH_ROUTE_GOAL_CELLS
#define NH_ROUTE_GOAL_CELLS 1.0   /* the route's end: within this many position cells of the goal */
#endif
#ifndef NH_ROUTE_REPLAN
#define NH_ROUTE_REPLAN 4         /* failed steps standing still before the route is planned anew */
#endif
#ifndef NH_ROUTE_TREES
#define NH_ROUTE_TREES 1          /* the search's trees (nh_route_run): 1 from the goal back to
                                   * the start, 2 from the start to the goal, 3 both (measured
                                   * in bench/tpcap/README.md: it finds more routes, not more
                                   * parked cases) */
#endif
#ifndef NH_ROUTE_STALL
#define NH_ROUTE_STALL 16         /* steps without progress along the route before a re-plan */
#endif
#ifndef NH_ROUTE_GUESS
#define NH_ROUTE_GUESS 1          /* a new target's warm start: the route to it (nh_route_guess) */
#endif
#ifndef NH_ROUTE_FIELD
#define NH_ROUTE_FIELD 1          /* the heuristic knows the way round the obstacles (nh_route_field) */
#endif
#define NH_ROUTE_MAX_PRIM 243     /* 3^5 - 1: up to five inputs */
#define NH_ROUTE_NONE (-1)
#define NH_ROUTE_CLOSED (-2)

/* primitive p's input (p = 0 .. 3^nu - 2, the all-zero input skipped) */
static void nh_route_input(const nh_solver *s, int p, double *u)
{
    int j, c = p + 1;   /* base-3 digits of 1 .. 3^nu - 1: 0 -> 0, 1 -> ubu, 2 -> lbu */
    for (j = 0; j < s->m.nu; ++j, c /= 3)
        u[j] = c % 3 == 0 ? 0.0 : (c % 3 == 1 ? s->m.ubu[j] : s->m.lbu[j]);
}

static int nh_route_nprim(const nh_solver *s)
{
    int j, n = 1;
    for (j = 0; j < s->m.nu; ++j) n *= 3;
    return n - 1;
}

/* the sign of primitive p's drive inputs (+1, -1; 0: none drives) */
static int nh_route_dir(const nh_solver *s, int p)
{
    int j, c = p + 1;
    if (p < 0) return 0;
    for (j = 0; j < s->m.nu; ++j, c /= 3)
        if ((s->rdrive >> j) & 1) {
            if (c % 3 == 1) return s->m.ubu[j] > 0.0 ? 1 : -1;
            if (c % 3 == 2) return s->m.lbu[j] > 0.0 ? 1 : -1;
        }
    return 0;
}

/* integrate xi (a deviation from the goal) with input u for n dt/NH_ROUTE_SUB steps; with
 * check, 0 as soon as a substep state leaves the domain or the rows or its footprint meets
 * an obstacle.  G(x) is taken at goal + xi with the position states left out (G does not
 * depend on the position: nh_route_ok) */
static int nh_route_move(nh_solver *s, double *xi, const double *u, int n, int check)
{
    int i, k, nx = s->m.nx;
    double *y = s->rbuf, *yn = s->rbuf + nx, *xa = s->rbuf + 2 * nx, *k4 = s->rbuf + 3 * nx;
    for (i = 0; i < nx; ++i) y[i] = xi[i] + s->rdnp[i];
    for (k = 0; k < n; ++k) {
        nh_rk4(&s->m.xdot, y, u, s->m.dt / NH_ROUTE_SUB, 1, yn, nx, s->arg, s->res, s->iw, s->cw, k4);
        memcpy(y, yn, (size_t)nx * sizeof(double));
        for (i = 0; i < nx; ++i) xi[i] = y[i] - s->rdnp[i];
        if (!check) continue;
        for (i = 0; i < nx; ++i) {
            xa[i] = s->goal[i] + xi[i];
            if (!isfinite(xi[i])) return 0;
        }
        if (!nh_in_domain(s, xa) || nh_row_status(s, xa, 1)) return 0;
        for (i = 0; i < nx; ++i) xa[i] = xi[i] - (s->d[i] - s->goal[i]);   /* from the solve's d */
        if (nh_obs_hit_at(s, xa, s->m.margin + s->m.sag)) return 0;
    }
    return 1;
}

static int64_t nh_route_q(double v, double cell)
{
    double q = floor(v / cell);
    return q > 4e15 ? (int64_t)4e15 : (q < -4e15 ? (int64_t)-4e15 : (int64_t)q);
}

/* the cell of deviation xi in tree t (0: from the goal, 1: from the start): a 64-bit hash
 * of its grid indices (FNV-1a over them), its lowest bit t (each tree has its own cells) */
static uint64_t nh_route_key(const nh_solver *s, const double *xi, int t)
{
    uint64_t h = 1469598103934665603ULL;
    int i, b;
    for (i = 0; i < s->m.nx; ++i) {
        uint64_t q = (uint64_t)nh_route_q(xi[i], s->rcell[i]);
        for (b = 0; b < 8; ++b) { h ^= (q >> (8 * b)) & 0xffu; h *= 1099511628211ULL; }
    }
    return (h & ~(uint64_t)1) | (uint64_t)t;
}

/* the tree node j belongs to (nh_route_key) */
static int nh_route_tree(const nh_solver *s, int j) { return (int)(s->rkey[j] & 1u); }

/* the start x0 - d the search began from (the goal is 0) */
static const double *nh_route_end(const nh_solver *s) { return s->rbuf + 9 * s->m.nx; }

/* where tree t heads: the start (t = 0, from the goal) or the goal (t = 1, from the start) */
static const double *nh_route_aim(const nh_solver *s, int t) { return t ? s->rbuf + 10 * s->m.nx : nh_route_end(s); }

static double nh_route_fat(const nh_solver *s, const double *xi);

/* the heuristic of a node at xi heading for e (the start, or the goal: t): the time to cover
 * the largest of the straight distance, the distance field's (to the start; to the goal its
 * difference from the goal's value, a lower bound by the triangle inequality) and every
 * state with a finite route_goal at the primitives' rates */
static double nh_route_h(const nh_solver *s, const double *xi, const double *e, int t)
{
    int i, a = s->m.ipos[0], b = s->m.ipos[1];
    double h = hypot(xi[a] - e[a], xi[b] - e[b]), fh = nh_route_fat(s, xi);
    if (t) fh = isfinite(s->rfgoal) && isfinite(fh) ? fabs(s->rfgoal - fh) : NAN;
    if (fh > h) h = fh;           /* (NAN: the field says nothing) */
    h /= s->rrate[a];
    for (i = 0; i < s->m.nx; ++i)
        if (i != a && i != b && s->m.route_goal[i] < 1e19 && s->rrate[i] > 0.0
            && fabs(xi[i] - e[i]) / s->rrate[i] > h)
            h = fabs(xi[i] - e[i]) / s->rrate[i];
    return h;
}

/* xi is near e: the position within NH_ROUTE_GOAL_CELLS cells, every other state within
 * route_goal (a tree's end at the other's root, or where the two trees meet) */
static int nh_route_near(const nh_solver *s, const double *xi, const double *e)
{
    int i, a = s->m.ipos[0], b = s->m.ipos[1];
    if (hypot(xi[a] - e[a], xi[b] - e[b]) > NH_ROUTE_GOAL_CELLS * s->rcell[a]) return 0;
    for (i = 0; i < s->m.nx; ++i)
        if (i != a && i != b && !(fabs(xi[i] - e[i]) <= s->m.route_goal[i])) return 0;
    return 1;
}

/* a binary heap hp of n entries by key (ties: the lower index first, for the same bits
 * everywhere), pos[j] entry j's place in it: the search's open nodes by f (one heap per
 * tree: rheap, rpath) and the distance field's cells by distance (rheap) */
static int nh_heap_less(const double *key, int a, int b)
{
    return key[a] < key[b] || (key[a] == key[b] && a < b);
}

static void nh_heap_place(int *hp, int *pos, int at, int j)
{
    hp[at] = j;
    pos[j] = at;
}

static void nh_heap_up(int *hp, int *pos, const double *key, int at)
{
    int j = hp[at];
    while (at > 0 && nh_heap_less(key, j, hp[(at - 1) / 2])) {
        nh_heap_place(hp, pos, at, hp[(at - 1) / 2]);
        at = (at - 1) / 2;
    }
    nh_heap_place(hp, pos, at, j);
}

/* add j (not in the heap) */
static void nh_heap_push(int *hp, int *pos, const double *key, int *n, int j)
{
    nh_heap_place(hp, pos, *n, j);
    nh_heap_up(hp, pos, key, (*n)++);
}

/* take the least entry out (pos: NH_ROUTE_CLOSED) */
static int nh_heap_pop(int *hp, int *pos, const double *key, int *n)
{
    int top = hp[0], at = 0, j = hp[--*n];
    while (2 * at + 1 < *n) {
        int c = 2 * at + 1;
        if (c + 1 < *n && nh_heap_less(key, hp[c + 1], hp[c])) ++c;
        if (!nh_heap_less(key, hp[c], j)) break;
        nh_heap_place(hp, pos, at, hp[c]);
        at = c;
    }
    if (*n > 0) nh_heap_place(hp, pos, at, j);
    pos[top] = NH_ROUTE_CLOSED;
    return top;
}

/* tree t's heap of open nodes */
static int *nh_route_heap(nh_solver *s, int t) { return t ? s->rpath : s->rheap; }

/* the hash table slot of key (open addressing): the node there, or NH_ROUTE_NONE and *slot
 * the free slot */
static int nh_route_find(const nh_solver *s, uint64_t key, int *slot)
{
    int i = (int)(key & (uint64_t)(s->nhash - 1));
    while (s->rhash[i] != NH_ROUTE_NONE && s->rkey[s->rhash[i]] != key) i = (i + 1) & (s->nhash - 1);
    *slot = i;
    return s->rhash[i];
}

/* 1 if the route search may run for this vehicle: a run-time setpoint (the route's poses
 * become the solve's setpoints), a node pool, and G independent of the position (checked by
 * emit: the model's route_nodes is 0 otherwise) */
static int nh_route_ok(const nh_solver *s)
{
    return s->m.runtime_setpoint && s->rcap > 0;
}

/* the reach rates of the heuristic and the position cell, from the start xi0 */
static void nh_route_rates(nh_solver *s, const double *xi0)
{
    int p, i, nx = s->m.nx, a = s->m.ipos[0], b = s->m.ipos[1], np = nh_route_nprim(s);
    double *xi = s->rbuf + 8 * nx, u[8], reach = 0.0, T = NH_ROUTE_RATE_T * s->m.dt;
    for (i = 0; i < nx; ++i) s->rrate[i] = 0.0;
    s->rdrive = 0;
    for (p = 0; p < np; ++p) {
        double dp;
        nh_route_input(s, p, u);
        memcpy(xi, xi0, (size_t)nx * sizeof(double));
        nh_route_move(s, xi, u, NH_ROUTE_SUB, 0);    /* one primitive: the position's reach */
        dp = hypot(xi[a] - xi0[a], xi[b] - xi0[b]);
        if (dp > reach) reach = dp;
        if (dp > 1e-12) {      /* the inputs of a moving single-input primitive drive */
            int j, c = p + 1, nz = 0, jz = 0;
            for (j = 0; j < s->m.nu; ++j, c /= 3) if (c % 3) { ++nz; jz = j; }
            if (nz == 1) s->rdrive |= 1 << jz;
        }
        memcpy(xi, xi0, (size_t)nx * sizeof(double));
        nh_route_move(s, xi, u, NH_ROUTE_RATE_T * NH_ROUTE_SUB, 0);
        for (i = 0; i < nx; ++i)
            if (fabs(xi[i] - xi0[i]) / T > s->rrate[i]) s->rrate[i] = fabs(xi[i] - xi0[i]) / T;
    }
    s->rrate[a] = s->rrate[b] = reach / s->m.dt;
    for (i = 0; i < nx; ++i) s->rcell[i] = NH_ROUTE_CELL_ANGLE;
    s->rcell[a] = s->rcell[b] = 0.5 * reach;
}

/* ---- the distance field: the heuristic around the obstacles ------------------------------
 * (hybrid A*'s "holonomic with obstacles" heuristic).  On a grid over the position (goal
 * deviations, around the goal and the start) the shortest 8-connected distance from every
 * cell to the start's cell, through the cells whose centre is farther from every obstacle
 * than the footprint's in-radius about the position (body 0 at the goal: every pose with
 * the position in a blocked cell meets an obstacle), plus the margin, less half a cell's
 * diagonal.  A free path of the position therefore runs through free cells: the field is
 * a lower bound (up to the grid) that knows the way round an obstacle.  Dijkstra's algorithm
 * in the route's heap arrays, at the begin of every search (a re-plan has another start). */
static void nh_route_field(nh_solver *s, const double *xi0)
{
    int i, j, c, n, nheap = 0, a = s->m.ipos[0], b = s->m.ipos[1], gn, nv;
    double *f = s->rfield, rin = INFINITY, rout = 0.0, lo[2], hi[2], pad, hc, r, pt[2];
    nh_obs_hull h;
    s->rfx = s->rfy = 0;
    for (gn = 1; (gn + 1) * (gn + 1) <= s->rgcap; ++gn) {}
    if (s->rgcap < 16) return;
    memset(s->rbuf + 8 * s->m.nx, 0, (size_t)s->m.nx * sizeof(double));
    nh_obs_hit_at(s, s->rbuf + 8 * s->m.nx, 0.0);    /* the footprint at the goal (s->vert) */
    nv = nh_obs_points(s, 0, 0, 1);
    nh_obs_hull_build(&h, s->opts, nv);
    for (i = 0; i < h.m; ++i) {
        double e = h.m > 2 ? h.n[i][0] * h.v[i][0] + h.n[i][1] * h.v[i][1] : 0.0;
        if (e < rin) rin = e;
        if (hypot(h.v[i][0], h.v[i][1]) > rout) rout = hypot(h.v[i][0], h.v[i][1]);
    }
    if (!(rin > 0.0)) rin = 0.0;
    for (i = 0; i < 2; ++i) {
        double p0 = 0.0, p1 = xi0[i ? b : a];
        lo[i] = p0 < p1 ? p0 : p1;
        hi[i] = p0 < p1 ? p1 : p0;
    }
    pad = 0.5 * hypot(hi[0] - lo[0], hi[1] - lo[1]);
    if (pad < 3.0 * rout) pad = 3.0 * rout;
    hc = s->rcell[a];
    for (i = 0; i < 2; ++i) {
        lo[i] -= pad;
        hi[i] += pad;
        if ((hi[i] - lo[i]) / gn > hc) hc = (hi[i] - lo[i]) / gn;
    }
    s->rfx = (int)ceil((hi[0] - lo[0]) / hc);
    s->rfy = (int)ceil((hi[1] - lo[1]) / hc);
    if (s->rfx > gn) s->rfx = gn;
    if (s->rfy > gn) s->rfy = gn;
    s->rflo[0] = lo[0];
    s->rflo[1] = lo[1];
    s->rfcell = hc;
    n = s->rfx * s->rfy;
    r = rin + s->m.margin - 0.5 * sqrt(2.0) * hc;
    for (c = 0; c < n; ++c) {      /* blocked: NAN; free: not reached yet */
        pt[0] = lo[0] + (c % s->rfx + 0.5) * hc;
        pt[1] = lo[1] + (c / s->rfx + 0.5) * hc;
        f[c] = nh_obs_overlap(&s->obs[s->cur], pt, 1, r > 0.0 ? r : 0.0) ? NAN : INFINITY;
        s->rpos[c] = NH_ROUTE_NONE;
    }
    i = (int)floor((xi0[a] - lo[0]) / hc);
    j = (int)floor((xi0[b] - lo[1]) / hc);
    if (i < 0 || j < 0 || i >= s->rfx || j >= s->rfy) { s->rfx = 0; return; }
    c = j * s->rfx + i;            /* the start's cell */
    f[c] = 0.0;
    nh_heap_push(s->rheap, s->rpos, f, &nheap, c);
    while (nheap > 0) {
        int top = nh_heap_pop(s->rheap, s->rpos, f, &nheap), ci, cj, di, dj;
        ci = top % s->rfx;
        cj = top / s->rfx;
        for (dj = -1; dj <= 1; ++dj)
            for (di = -1; di <= 1; ++di) {
                int ni = ci + di, nj = cj + dj, m;
                double g;
                if ((!di && !dj) || ni < 0 || nj < 0 || ni >= s->rfx || nj >= s->rfy) continue;
                m = nj * s->rfx + ni;
                if (isnan(f[m]) || s->rpos[m] == NH_ROUTE_CLOSED) continue;
                g = f[top] + hc * (di && dj ? sqrt(2.0) : 1.0);
                if (!(g < f[m])) continue;
                f[m] = g;
                if (s->rpos[m] == NH_ROUTE_NONE) nh_heap_push(s->rheap, s->rpos, f, &nheap, m);
                else nh_heap_up(s->rheap, s->rpos, f, s->rpos[m]);
            }
    }
}

/* the field at deviation xi: the distance to the start around the obstacles (INFINITY: no
 * way there; NAN off the grid or in a blocked cell, where the field says nothing) */
static double nh_route_fat(const nh_solver *s, const double *xi)
{
    double x, y;
    if (s->rfx <= 0) return NAN;
    x = (xi[s->m.ipos[0]] - s->rflo[0]) / s->rfcell;
    y = (xi[s->m.ipos[1]] - s->rflo[1]) / s->rfcell;
    if (!(x >= 0.0 && y >= 0.0 && x < s->rfx && y < s->rfy)) return NAN;
    return s->rfield[(int)y * s->rfx + (int)x];
}

/* the weighted distance of deviations a and b (in cells) */
static double nh_route_dist(const nh_solver *s, const double *a, const double *b)
{
    int i;
    double d = 0.0;
    for (i = 0; i < s->m.nx; ++i) d += fabs(a[i] - b[i]) / s->rcell[i];
    return d;
}

/* Begin a search for a route from x0 to the goal: 0 if none can be searched (the vehicle,
 * the goal as the frame, x0 not finite).  nh_route_run goes on with it. */
static int nh_route_begin(nh_solver *s, const double *x0)
{
    int i, t, nx = s->m.nx, slot;
    s->rlen = 0;
    s->rprog = 0;
    s->rtgt = -1;
    s->rfails = 0;
    s->rstall = 0;
    s->rsearch = 0;
    if (!nh_route_ok(s) || nh_route_nprim(s) > NH_ROUTE_MAX_PRIM) return 0;
    if (nh_set_target(s, s->goal)) return 0;     /* the goal is the frame again */
    for (i = 0; i < nx; ++i) {
        s->rdnp[i] = s->goal[i];
        s->rx[i] = x0[i] - s->goal[i];
        if (!isfinite(s->rx[i])) return 0;
    }
    s->rdnp[s->m.ipos[0]] = s->rdnp[s->m.ipos[1]] = 0.0;
    nh_route_rates(s, s->rx);
    if (!(s->rrate[s->m.ipos[0]] > 0.0)) return 0;
#if NH_ROUTE_FIELD
    nh_route_field(s, s->rx);
#else
    s->rfx = 0;
#endif
    memset(s->rbuf + 10 * nx, 0, (size_t)nx * sizeof(double));   /* the goal (nh_route_aim) */
    s->rfgoal = nh_route_fat(s, s->rbuf + 10 * nx);
    /* the roots: node 0 the goal (the tree that runs back to the start: a driftless vehicle
     * runs a primitive backwards with -u, so the route ends exactly at the goal, where the
     * obstacles are close), node 1 the start (the tree that runs to the goal: the route
     * begins exactly at x0, which may be as close to an obstacle as the goal) */
    memcpy(s->rbuf + 9 * nx, s->rx, (size_t)nx * sizeof(double));
    for (i = 0; i < s->nhash; ++i) s->rhash[i] = NH_ROUTE_NONE;
    s->ropen[0] = s->ropen[1] = s->rnodes = s->rturn = 0;
    for (t = 0; t < 2; ++t) {
        int m = s->rnodes;
        s->rroot[t] = -1;
        if (!((NH_ROUTE_TREES >> t) & 1)) continue;
        s->rroot[t] = m;
        memcpy(s->rx + m * nx, t ? nh_route_end(s) : nh_route_aim(s, 1), (size_t)nx * sizeof(double));
        s->rg[m] = 0.0;
        s->rf[m] = NH_ROUTE_EPS * nh_route_h(s, s->rx + m * nx, nh_route_aim(s, t), t);
        s->rpar[m] = NH_ROUTE_NONE;
        s->rprim[m] = NH_ROUTE_NONE;
        s->rkey[m] = nh_route_key(s, s->rx + m * nx, t);
        nh_route_find(s, s->rkey[m], &slot);
        s->rhash[slot] = m;
        nh_heap_push(nh_route_heap(s, t), s->rpos, s->rf, &s->ropen[t], m);
        ++s->rnodes;
    }
    s->rsearch = 1;
    return 1;
}

/* the route found: the start tree's chain from its root to node f, then the goal tree's
 * chain from node b to the goal (either may be absent: -1); rstep the primitive of every
 * step, NH_ROUTE_NONE (u = 0: nh_route_input) from f to b, which are within a cell
 * (nh_route_near): the solve closes that gap */
static void nh_route_take(nh_solver *s, int f, int b)
{
    int i, n = 0, nf = 0;
    for (i = f; i >= 0; i = s->rpar[i]) ++nf;
    for (i = f, n = nf; i >= 0; i = s->rpar[i]) s->rpath[--n] = i;
    for (n = 1; n < nf; ++n) s->rstep[n - 1] = s->rprim[s->rpath[n]];   /* forwards: the child's */
    if (nf > 0) s->rstep[nf - 1] = NH_ROUTE_NONE;
    for (i = b, n = nf; i >= 0; i = s->rpar[i]) {   /* backwards: the node's own primitive */
        s->rpath[n] = i;
        s->rstep[n++] = s->rprim[i];
    }
    s->rlen = n;
}

/* Go on with the search nh_route_begin began, until the time t_end (nh_now): 1 when the
 * route is found (s->rlen nodes, the start included), 0 while it goes on (the time is up;
 * the next call continues it), -1 when it failed (pool exhausted, no collision-free
 * primitive left).  Each tree has its heap of open nodes, and they take turns; a tree ends
 * at the other's root, or where a new node lands in a cell of the other tree near that
 * cell's node. */
static int nh_route_run(nh_solver *s, double t_end)
{
    int i, p, nx = s->m.nx, np = nh_route_nprim(s), n = s->rnodes, slot;
    int found = -1, other = -1, pops = 0;
    double u[8], *xi;
    if (!s->rsearch) return -1;
    while (s->ropen[0] + s->ropen[1] > 0 && found < 0) {
        int cur, t;
        if ((++pops & 15) == 0 && nh_now() > t_end) break;
        t = s->ropen[s->rturn] > 0 ? s->rturn : 1 - s->rturn;   /* the trees take turns */
        s->rturn = 1 - t;
        cur = nh_heap_pop(nh_route_heap(s, t), s->rpos, s->rf, &s->ropen[t]);
        if (nh_route_near(s, s->rx + cur * nx, nh_route_aim(s, t))) { found = cur; break; }
        for (p = 0; p < np && found < 0; ++p) {
            int m, o, dc = nh_route_dir(s, s->rprim[cur]), dp = nh_route_dir(s, p);
            double g;
            uint64_t key;
            if (n >= s->rcap) break;
            xi = s->rx + n * nx;           /* the next free node is the scratch */
            memcpy(xi, s->rx + cur * nx, (size_t)nx * sizeof(double));
            nh_route_input(s, p, u);
            for (i = 0; i < s->m.nu && !t; ++i) u[i] = -u[i];   /* back from the goal: -u */
            if (!nh_route_move(s, xi, u, NH_ROUTE_SUB, 1)) continue;
            g = s->rg[cur] + s->m.dt * (1.0 + (s->rprim[cur] != p && s->rprim[cur] >= 0 ? NH_ROUTE_SWITCH : 0.0))
                + (dc * dp < 0 ? NH_ROUTE_CUSP : 0.0);
            key = nh_route_key(s, xi, t);
            m = nh_route_find(s, key, &slot);
            if (m == NH_ROUTE_NONE) {
                m = n++;
                s->rhash[slot] = m;
                s->rkey[m] = key;
                s->rpos[m] = NH_ROUTE_NONE;
            } else {
                if (s->rpos[m] == NH_ROUTE_CLOSED || g >= s->rg[m]) continue;
                memcpy(s->rx + m * nx, xi, (size_t)nx * sizeof(double));   /* the cheaper one */
            }
            s->rg[m] = g;
            s->rf[m] = g + NH_ROUTE_EPS * nh_route_h(s, s->rx + m * nx, nh_route_aim(s, t), t);
            s->rpar[m] = cur;
            s->rprim[m] = p;
            if (s->rpos[m] == NH_ROUTE_NONE) nh_heap_push(nh_route_heap(s, t), s->rpos, s->rf, &s->ropen[t], m);
            else nh_heap_up(nh_route_heap(s, t), s->rpos, s->rf, s->rpos[m]);
            o = nh_route_find(s, key ^ 1u, &slot);          /* the other tree's node there */
            if (o != NH_ROUTE_NONE && nh_route_near(s, s->rx + m * nx, s->rx + o * nx)) {
                found = m;
                other = o;
            }
        }
        if (n >= s->rcap && found < 0) s->ropen[0] = s->ropen[1] = 0;   /* the pool is exhausted */
    }
    s->rnodes = n;
    if (found < 0) {
        if (s->ropen[0] + s->ropen[1] > 0) return 0;   /* the time is up: it goes on */
        s->rsearch = 0;
        return -1;
    }
    s->rsearch = 0;
    if (other < 0) other = s->rroot[1 - nh_route_tree(s, found)];   /* at the other's root */
    if (nh_route_tree(s, found)) nh_route_take(s, found, other);
    else nh_route_take(s, other, found);
    return 1;
}

/* the route from x0 to the goal within the time t_end (nh_now): its length in nodes (the
 * start included), 0 if none was found (pool exhausted, time out, no collision-free
 * primitive, or the search is not available for this vehicle) */
static int nh_route_plan(nh_solver *s, const double *x0, double t_end)
{
    if (!nh_route_begin(s, x0)) return 0;
    if (nh_route_run(s, t_end) < 1) {
        s->rsearch = 0;
        return 0;
    }
    return s->rlen;
}

/* the primitive of the route's step from node j to node j + 1 */
static int nh_route_step(const nh_solver *s, int j) { return s->rstep[j]; }

/* the route node j's deviation, and whether it is a cusp (the drive reverses after it) */
static const double *nh_route_node(const nh_solver *s, int j) { return s->rx + s->rpath[j] * s->m.nx; }

static int nh_route_cusp(const nh_solver *s, int j)
{
    int k, d = j > 0 ? nh_route_dir(s, nh_route_step(s, j - 1)) : 0;
    if (d == 0) return 0;
    for (k = j; k < s->rlen - 1; ++k) {
        int e = nh_route_dir(s, nh_route_step(s, k));
        if (e != 0) return e != d;
    }
    return 0;
}

/* the end of the leg from node j: the next cusp after it, or the route's last node */
static int nh_route_leg_end(const nh_solver *s, int j)
{
    int k;
    for (k = j + 1; k < s->rlen - 1; ++k)
        if (nh_route_cusp(s, k)) return k;
    return s->rlen - 1;
}

/* the route from the measured state x to node 'to' as the warm start (the stored plan, in
 * the coordinates of the target d = goal + dn and the scale rho_prev): the route's
 * primitives from node 'from' on, rolled out from x, then standing still (also from where
 * the rollout would leave the rows or meet an obstacle grown by the rows' clearance); no
 * multipliers.  The primitives sit on the input box: they are taken a thousandth inside it.
 * (The route's own states as the guess instead, its dynamics rows then not met in the first
 * interval, parked 4 of the scene's 5 lane starts, against 5.) */
static void nh_route_guess(nh_solver *s, const double *x, int from, int to, const double *dn)
{
    int i, j, k, nx = s->m.nx, nu = s->m.nu, nb = s->nb;
    double *xg = s->rbuf + 8 * nx, *xt = s->aux, u[8], rho = s->p[nx];
    for (i = 0; i < nx; ++i) xg[i] = x[i] - s->goal[i];
    s->p[nx] = s->rho_prev;
    for (k = 0; k < s->m.H; ++k) {
        double *uk = s->pw + k * nb, *zk = uk + nu;
        if (from + 1 + k <= to) {
            nh_route_input(s, nh_route_step(s, from + k), u);
            for (j = 0; j < nu; ++j) u[j] *= 1.0 - 1e-3;
            memcpy(xt, xg, (size_t)nx * sizeof(double));
            if (!nh_route_move(s, xg, u, NH_ROUTE_SUB, 1)) {   /* it would meet an obstacle */
                memcpy(xg, xt, (size_t)nx * sizeof(double));  /* (or leave the rows): */
                for (j = 0; j < nu; ++j) u[j] = 0.0;           /* stand still from here */
                to = from + k;
            }
        } else
            for (j = 0; j < nu; ++j) u[j] = 0.0;
        for (j = 0; j < nu; ++j) uk[j] = u[j] / nh_powi(s->rho_prev, s->m.s_deg[j]);
        for (i = 0; i < nx; ++i) xt[i] = xg[i] - dn[i];
        nh_call(s, &s->m.chart, xt, s->p, NULL, NULL, zk, NULL);
    }
    s->p[nx] = rho;
    memset(s->pmg, 0, (size_t)s->ncon * sizeof(double));
    memset(s->pml, 0, (size_t)s->n * sizeof(double));
    memset(s->pmu, 0, (size_t)s->n * sizeof(double));
    s->have_prev = 1;
    s->unshifted = 1;
    s->plan_valid = 1;
}

/* the solve's setpoint from the measured state x (nh_solve, before anything else) */
static void nh_route_follow(nh_solver *s, const double *x)
{
    int i, j, end, best, tgt, nx = s->m.nx;
    double *xi = s->rbuf, *d = s->rbuf + nx, bd = INFINITY;
    int stalled = s->rlen > 0 && s->rstall >= NH_ROUTE_STALL;
    if (s->rwant && ((s->rsearch && (s->rfails > 0 || s->rstuck)) || s->rfails >= NH_ROUTE_REPLAN
                     || stalled)) {
        /* the solves fail and the vehicle stands still (the same failure step after step,
         * the state does not change), or it makes no progress along the route for
         * NH_ROUTE_STALL steps (the solves converge to a pose short of the route's: a local
         * minimum among the obstacle rows): a new route from here, searched for half of each
         * step's deadline over as many steps as it takes while the vehicle stands (begun
         * anew if it moved by half a cell) or until it ends after a stall, meanwhile to the
         * goal itself; found, its rollout is the warm start; none: another search after
         * NH_ROUTE_REPLAN such steps */
        int r;
        for (i = 0; i < nx; ++i) xi[i] = x[i] - s->goal[i];
        if (stalled) s->rstuck = 1;
        if (!s->rsearch || stalled || (!s->rstuck && nh_route_dist(s, xi, nh_route_end(s)) > 0.5))
            if (!nh_route_begin(s, x)) { s->rwant = 0; s->rstuck = 0; return; }
        r = nh_route_run(s, nh_now() + 0.5 * s->opt.max_time);
        s->rfails = 0;
        if (r != 0) s->rstuck = 0;   /* the search ended */
        if (r < 1) return;
    }
    if (s->rsearch && s->rfails == 0 && !s->rstuck) s->rsearch = 0;   /* it moves again: not needed */
    if (s->rlen == 0) return;
    for (i = 0; i < nx; ++i) xi[i] = x[i] - s->goal[i];
    end = nh_route_leg_end(s, s->rprog);
    for (j = s->rprog, best = s->rprog; j <= end; ++j) {
        double dj = nh_route_dist(s, xi, nh_route_node(s, j));
        if (dj < bd) { bd = dj; best = j; }
    }
    s->rstall = best > s->rprog ? 0 : s->rstall + 1;
    s->rprog = best;
    if (best == end && end < s->rlen - 1) end = nh_route_leg_end(s, best);   /* at the cusp */
    tgt = s->rprog + s->m.route_ahead;
    if (tgt > end) tgt = end;
    if (tgt >= s->rlen - 1) {      /* the last leg: the goal itself, and the route is done */
        nh_set_target(s, s->goal);
#if NH_ROUTE_GUESS
        memset(d, 0, (size_t)nx * sizeof(double));
        nh_route_guess(s, x, s->rprog, s->rlen - 1, d);
#endif
        s->rlen = 0;
        return;
    }
    if (tgt == s->rtgt) return;   /* the warm start is the plan before (a guess every step:
                                   * 3 of the scene's 5 lane starts parked, against 5) */
    for (i = 0; i < nx; ++i) d[i] = s->goal[i] + nh_route_node(s, tgt)[i];
    if (nh_set_target(s, d)) {   /* refused (not regular): straight to the goal */
        s->rlen = 0;
        nh_set_target(s, s->goal);
        return;
    }
    s->rtgt = tgt;
#if NH_ROUTE_GUESS
    nh_route_guess(s, x, s->rprog, tgt, nh_route_node(s, tgt));
#endif
}
