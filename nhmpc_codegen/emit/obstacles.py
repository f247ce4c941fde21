"""The obstacle rows of the OCP (issue 34, items 2-3): the footprint kept off run-time
obstacles, at and between the sampling instants.

Formulation (docs/parking.md says why this one): the footprint's outlines are
replaced by their convex hulls (the body's and each trailer's, in their own frames:
``hulls``), the obstacles by convex pieces (the runtime splits them, nh_obstacles.h).  For
every interval k of a plan and every body b the runtime picks the ``nearest`` pieces to
the body in the plan before (the previous solve's, shifted) and a line n.y = c that has the
piece on its side n.y <= c; the rows of stage k then keep every hull vertex v on the
other side with the clearance:

    n . v(t) - c - clearance >= 0    for t in the evaluated times of interval k

with v(t) the vertex at the state t/m of the way through the interval (the RK4 substep
states of the prediction, t = 0 and m: x_k and x_{k+1}; in between those of
ocp.intersample_substeps).  The same line at two consecutive times keeps the chord between
them off the piece; the vertex path leaves its chord by at most h^2/8 max|v''| (h the time
between them), so ``clearance`` = margin + that sag (``max_vertex_acceleration``) keeps the margin all
along the interval.  The rows are rows of (x_k, u_k): nh_riccati's mixed rows.

Everything is in the frame whose origin is the setpoint's position (x - d for the position
states, the headings absolute): a site's coordinates of 1e10 m never meet the rows.

    <name>_orows(zh, uh, p, P)            -> the rows (``row_count``) of one stage
    <name>_orows_jac(zh, uh, p, P)        -> d/dzh, d/duh
    <name>_orows_hess(zh, uh, nuo, p, P)  -> tril Hessian wrt [zh; uh] of nuo^T rows
    <name>_vertices(zh, uh, p)            -> the hull vertices at every evaluated time
                                             (t, body, vertex, [x, y]), setpoint frame

P = (n_x, n_y, c) per evaluated time, body and slot (time-major, then body), 3 * times *
bodies * nearest numbers per stage.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np


# the sampled maximum of |v''| is taken this much larger: a sample can miss the true maximum
# (by how much was not measured)
SAG_SAFETY = 1.25
SAG_SAMPLES = 4096


@dataclass(frozen=True)
class ObstacleRows:
    """What the runtime needs to know about the obstacle rows of a controller."""
    hulls: tuple            # per body (body, trailer 1, ...): ((a, b), ...) CCW, own frame
    times: tuple            # substep indices t (0..m) of an interval whose states get rows
    nearest: int            # slots per body and interval
    max: int                # obstacles at most
    max_vertices: int       # vertices per obstacle at most
    margin: float           # the footprint's margin
    sag: float              # the intersample allowance (metres)
    route_nodes: int = 0    # the route search's node pool (nh_route.c; 0: no route)
    route_ahead: int = 2    # route nodes from the progress to the solve's setpoint
    route_goal: tuple = ()  # per state: how far the route's first node may be from the
                            # start (position: 0, one cell of the search; 1e20: free, the
                            # steering angle; the search runs from the goal back, nh_route.c)

    @property
    def clearance(self) -> float:
        return self.margin + self.sag

    @property
    def vertices(self) -> int:
        """hull vertices of all bodies"""
        return sum(len(h) for h in self.hulls)

    @property
    def row_count(self) -> int:
        return len(self.times) * self.nearest * self.vertices

    @property
    def line_count(self) -> int:
        """lines (n_x, n_y, c) per stage: one per evaluated time, body and slot (the runtime
        gives the times of an interval the same line, except where a row would repeat one of
        the interval before on the same state: nh_obs_lines)"""
        return len(self.times) * len(self.hulls) * self.nearest


def convex_hull(points) -> tuple:
    """The convex hull of 2-D points, counter-clockwise, without collinear points
    (Andrew's monotone chain)."""
    pts = sorted(set((float(a), float(b)) for a, b in points))
    if len(pts) < 3:
        return tuple(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return tuple(lower[:-1] + upper[:-1])


def frames_casadi(spec, pos, heading):
    """(p_x, p_y, psi) of the body and of each trailer, as run/footprint.frames places them:
    ``pos`` the reference point, ``heading`` state name -> CasADi value of the headings."""
    dr = spec.drawing
    px, py = pos
    out = [(px, py, heading(dr.heading))]
    for name, length in dr.trailers:
        th = heading(name)
        px, py = px - float(length) * ca.cos(th), py - float(length) * ca.sin(th)
        out.append((px, py, th))
    return out


def place_casadi(hull, frame):
    """The hull's vertices at ``frame`` = (p_x, p_y, psi): a list of (x, y) CasADi values."""
    px, py, psi = frame
    c, s = ca.cos(psi), ca.sin(psi)
    return [(px + a * c - b * s, py + a * s + b * c) for a, b in hull]


def design(spec, times: tuple, vehicle_xdot) -> ObstacleRows | None:
    """The obstacle rows' data of ``spec`` (None without `obstacles:`): ``times`` the substeps
    0..m of an interval that get rows, ``vehicle_xdot`` ocp's builder of x' = G(x) u
    (ocp.obstacle_rows passes both)."""
    if getattr(spec, "obstacles", None) is None:
        return None
    fp = spec.footprint
    hulls = tuple(convex_hull(o) for o in (fp.body,) + tuple(fp.trailers))
    m = int(spec.mpc.substeps)
    times = tuple(times)
    gap = max(b - a for a, b in zip(times, times[1:])) * float(spec.mpc.sampling_time) / m
    sag = gap ** 2 / 8.0 * max_vertex_acceleration(spec, hulls, vehicle_xdot) * SAG_SAFETY
    ob = spec.obstacles
    return ObstacleRows(hulls=hulls, times=times, nearest=int(ob.nearest), max=int(ob.max),
                        max_vertices=int(ob.max_vertices), margin=float(fp.margin), sag=sag,
                        route_nodes=int(ob.route_nodes) if spec.runtime_setpoint else 0,
                        route_ahead=int(ob.route_ahead), route_goal=route_goal(spec))


# the route's first node may be this far from the start in every heading (radians): the MPC
# steers onto it in the open
ROUTE_GOAL_ANGLE = 0.15


def route_goal(spec) -> tuple:
    """Per state, how far the route's first node may be from the start (nh_route.c searches
    from the goal back to the start): the position states 0 (the search's cell), every other
    state (headings, the steering angle) ROUTE_GOAL_ANGLE.  The steering angle was free
    (1e20) before the search's distance field: then a route could begin 0.4 rad of steering
    away from the car's, whose first turn the car, steering at its rate, could not follow
    (it stalled at the front car's corner from the parallel-parking scene's start (0, 0.16);
    tests/test_route.py)."""
    return tuple(0.0 if s in spec.drawing.position else ROUTE_GOAL_ANGLE for s in spec.states)


def max_vertex_acceleration(spec, hulls, vehicle_xdot) -> float:
    """max |v''| of a hull vertex along x' = G(x) u with u constant in the input box:
    v'' = d/dx (dv/dx G u) G u, sampled (SAG_SAMPLES states, deterministic) with the
    states in their state_bounds, the position states at 0 (v'' does not depend on them:
    G is invariant under translation) and every other state in [-pi, pi] (headings,
    steering angles), the inputs on the faces of their box."""
    nx, nu = spec.n_x, spec.n_u
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    xs = {s: x[i] for i, s in enumerate(spec.states)}
    xdot = vehicle_xdot(spec, xs, u)
    pos = tuple(xs[n] for n in spec.drawing.position)
    verts = [v for h, f in zip(hulls, frames_casadi(spec, pos, lambda n: xs[n]))
             for v in place_casadi(h, f)]
    acc = []
    for vx, vy in verts:
        for comp in (vx, vy):
            vel = ca.mtimes(ca.jacobian(comp, x), xdot)
            acc.append(ca.mtimes(ca.jacobian(vel, x), xdot))
    f = ca.Function("vacc", [x, u], [ca.vertcat(*acc)])
    rng = np.random.default_rng(34)
    lo = np.full(nx, -math.pi)
    hi = np.full(nx, math.pi)
    for i in range(nx):
        b = spec.state_bounds[i] if spec.state_bounds else (-math.inf, math.inf)
        if math.isfinite(b[0]) and math.isfinite(b[1]):
            lo[i], hi[i] = b
    for n in spec.drawing.position:
        lo[spec.states.index(n)] = hi[spec.states.index(n)] = 0.0
    X = lo + (hi - lo) * rng.random((SAG_SAMPLES, nx))
    ub = np.array([b for b in spec.input_bounds], float)
    U = ub[:, 0] + (ub[:, 1] - ub[:, 0]) * rng.random((SAG_SAMPLES, nu))
    face = rng.integers(0, nu, SAG_SAMPLES)
    side = rng.integers(0, 2, SAG_SAMPLES)
    U[np.arange(SAG_SAMPLES), face] = ub[face, side]
    A = np.asarray(f.map(SAG_SAMPLES)(X.T, U.T)).reshape(-1, 2, SAG_SAMPLES)
    return float(np.max(np.hypot(A[:, 0, :], A[:, 1, :])))


def stage_functions(spec, rows: ObstacleRows, zh, uh, p, d, states) -> list:
    """The CasADi functions of the module docstring; ``states`` are the deviations xi = x - d
    at the substeps 0..m of the interval from zh with uh (ocp.stage_functions)."""
    name = spec.name
    idx = {s: i for i, s in enumerate(spec.states)}
    ipx, ipy = (idx[n] for n in spec.drawing.position)
    K = rows.nearest
    P = ca.SX.sym("P", 3 * rows.line_count)

    def vertices_at(xi):
        fr = frames_casadi(spec, (xi[ipx], xi[ipy]), lambda n: d[idx[n]] + xi[idx[n]])
        return [place_casadi(h, f) for h, f in zip(rows.hulls, fr)]

    placed = [vertices_at(states[t]) for t in rows.times]
    g, verts = [], []
    nb = len(rows.hulls)
    for ti, per_body in enumerate(placed):
        for b, vs in enumerate(per_body):
            for j in range(K):
                o = 3 * ((ti * nb + b) * K + j)
                g += [P[o] * vx + P[o + 1] * vy - P[o + 2] - rows.clearance for vx, vy in vs]
            verts += [c for v in vs for c in v]
    g = ca.vertcat(*g)
    w = ca.vertcat(zh, uh)
    nuo = ca.SX.sym("nuo", rows.row_count)
    return [ca.Function(f"{name}_orows", [zh, uh, p, P], [g], ["zh", "uh", "p", "P"], ["g"],
                        {"cse": True}),
            ca.Function(f"{name}_orows_jac", [zh, uh, p, P], [ca.jacobian(g, zh), ca.jacobian(g, uh)],
                        ["zh", "uh", "p", "P"], ["G_zh", "G_uh"], {"cse": True}),
            ca.Function(f"{name}_orows_hess", [zh, uh, nuo, p, P],
                        [ca.tril(ca.hessian(ca.dot(nuo, g), w)[0])],
                        ["zh", "uh", "nuo", "p", "P"], ["hess"], {"cse": True}),
            ca.Function(f"{name}_vertices", [zh, uh, p], [ca.vertcat(*verts)],
                        ["zh", "uh", "p"], ["v"], {"cse": True})]
