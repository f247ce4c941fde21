"""Paper-style pictures of a closed loop (cf. Fig. 3): the path in the plane with
the vehicle drawn at selected instants, the value function on a log scale, the
inputs with their bounds, and the solver's effort per step."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from .footprint import frames  # noqa: E402

COLORS = ("#2c7bb6", "#fdae61")  # the paper's colorPlot and colorPlot2


@dataclass(frozen=True)
class Run:
    """One closed loop, sampled at the controller's steps (t[k], x[k], u[k], ...)."""
    label: str
    states: tuple
    inputs: tuple
    input_bounds: tuple
    setpoint: tuple
    drawing: Optional[dict]        # DrawingSpec fields as a dict, or None
    t: np.ndarray
    x: np.ndarray                  # (N, n_x)
    u: np.ndarray                  # (N, n_u)
    value: np.ndarray
    solve_ms: np.ndarray
    iterations: np.ndarray
    x_fine: Optional[np.ndarray] = None   # plant states between samples (smooth path)
    path_constraints: tuple = ()   # controller.json's path_constraints: {name, expr, bounds, margin}
    tolerance: Optional[tuple] = None     # the spec's parking tolerance per state (issue 20)
    rate_bounds: Optional[tuple] = None   # the spec's input rate limits per input, units/s
                                          # (inf: none; None without input_rate_bounds, issue 21)
    footprint: Optional[object] = None    # a footprint.Footprint (spec `footprint:`), or None
    obstacles: tuple = ()                 # polygon obstacles of a scene, (k, 2) arrays (issue 34)
    first_overlap: Optional[np.ndarray] = None   # the state where the footprint first overlaps


def _rect(cx, cy, heading, x0, x1, half_w):
    c, s = np.cos(heading), np.sin(heading)
    pts = np.array([[x0, -half_w], [x1, -half_w], [x1, half_w], [x0, half_w]])
    return np.column_stack([cx + c * pts[:, 0] - s * pts[:, 1], cy + s * pts[:, 0] + c * pts[:, 1]])


def draw_vehicle(ax, run: Run, state, alpha: float, color: str) -> None:
    """Body (with wheels), steered front axle and trailers in the given state."""
    dr = run.drawing
    idx = {n: i for i, n in enumerate(run.states)}
    if dr is None:
        return
    fr = frames(dr, run.states, state)[0]     # body, trailers: the footprint's placement
    px, py, th = fr[0]
    if dr.get("heading") is None:
        ax.plot(px, py, "o", color=color, alpha=alpha)
        return
    L, W = dr["body_length"], dr["body_width"]
    wheel = dict(facecolor="black", edgecolor="black", alpha=alpha)
    body = dict(facecolor="#e6e6e6", edgecolor="black", alpha=alpha, lw=0.8)
    ax.add_patch(Polygon(_rect(px, py, th, -0.2 * L, 0.8 * L, W / 2), **body))
    for side in (-1, 1):   # rear wheels on the axle through P
        cx, cy = px - side * 0.45 * W * np.sin(th), py + side * 0.45 * W * np.cos(th)
        ax.add_patch(Polygon(_rect(cx, cy, th, -0.1 * L, 0.1 * L, 0.06 * W), **wheel))
    if dr.get("steering"):
        phi_name, wb = dr["steering"]
        phi = state[idx[phi_name]]
        fx, fy = px + wb * np.cos(th), py + wb * np.sin(th)
        ax.plot([px, fx], [py, fy], color="black", lw=0.5, alpha=alpha)
        for side in (-1, 1):
            cx, cy = fx - side * 0.45 * W * np.sin(th), fy + side * 0.45 * W * np.cos(th)
            ax.add_patch(Polygon(_rect(cx, cy, th + phi, -0.1 * L, 0.1 * L, 0.06 * W), **wheel))
    ax.annotate("", xy=(px + 0.5 * L * np.cos(th), py + 0.5 * L * np.sin(th)), xytext=(px, py),
                arrowprops=dict(arrowstyle="-|>", color=color, alpha=alpha, lw=1.5))
    if run.footprint is not None:
        draw_footprint(ax, run, state, alpha, color)
    hx, hy = px, py
    for ax_, ay_, ti in fr[1:]:
        ax.plot([hx, ax_], [hy, ay_], color="black", lw=0.6, alpha=alpha)
        ax.add_patch(Polygon(_rect(ax_, ay_, ti, -0.2 * L, 0.3 * L, W / 2), **body))
        for side in (-1, 1):
            cx, cy = ax_ - side * 0.45 * W * np.sin(ti), ay_ + side * 0.45 * W * np.cos(ti)
            ax.add_patch(Polygon(_rect(cx, cy, ti, -0.1 * L, 0.1 * L, 0.06 * W), **wheel))
        hx, hy = ax_, ay_


def draw_footprint(ax, run: Run, state, alpha: float, color: str) -> None:
    """The footprint's outlines at ``state`` (solid) and, with a margin, grown by it
    (dotted): what nhmpc-sim --scene measures the clearance of."""
    from .footprint import polygons
    for poly in polygons(run.footprint, run.states, state):
        ax.add_patch(Polygon(np.asarray(poly.exterior.coords), fill=False, edgecolor=color,
                             lw=1.2, alpha=alpha))
    if run.footprint.margin > 0:
        for poly in polygons(run.footprint, run.states, state, inflated=True):
            ax.add_patch(Polygon(np.asarray(poly.exterior.coords), fill=False, edgecolor=color,
                                 lw=0.6, ls=":", alpha=alpha))


def draw_obstacles(ax, run: Run) -> list:
    """A scene's obstacles as dark grey polygons, and where the footprint first overlaps
    one (a red outline of the vehicle there); returns the patches."""
    patches = []
    for i, ob in enumerate(run.obstacles):
        patches.append(ax.add_patch(Polygon(np.asarray(ob), facecolor="#636363",
                                            edgecolor="black", lw=0.8, alpha=0.85,
                                            label="obstacles" if i == 0 else None)))
    if run.first_overlap is not None and run.footprint is not None:
        from .footprint import polygons
        for j, poly in enumerate(polygons(run.footprint, run.states, run.first_overlap)):
            patches.append(ax.add_patch(Polygon(np.asarray(poly.exterior.coords), fill=False,
                                                edgecolor="red", lw=1.8,
                                                label="first overlap" if j == 0 else None)))
    return patches


def snapshot_states(run: Run, count: int = 6) -> list:
    """Start, end and instants between, evenly spaced in distance travelled by P (so
    the manoeuvre, not the final creeping, is shown)."""
    xs = run.x_fine if run.x_fine is not None else run.x
    px, py = path_xy(run, xs)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    if arc[-1] <= 0:
        return [xs[0], xs[-1]]
    idx = [int(np.searchsorted(arc, a)) for a in np.linspace(0, arc[-1], count)]
    return [xs[min(i, len(xs) - 1)] for i in sorted(set(idx))]


def path_xy(run: Run, xs=None) -> tuple:
    xs = (run.x_fine if run.x_fine is not None else run.x) if xs is None else xs
    dr = run.drawing or {"position": run.states[:2]}
    idx = {n: i for i, n in enumerate(run.states)}
    return xs[:, idx[dr["position"][0]]], xs[:, idx[dr["position"][1]]]


def constraint_expressions(run: Run) -> list:
    """(constraint, its expression in the state symbols, those symbols), per path constraint."""
    import sympy as sp

    from ..derive.expressions import parse_expression
    syms = {n: sp.Symbol(n, real=True) for n in run.states}
    return [(pc, parse_expression(pc["expr"], syms, pc["name"]), syms)
            for pc in run.path_constraints]


def constraint_values(run: Run, xs, exprs=None) -> list:
    """(constraint, values of its expression along the states xs), per path constraint
    (``exprs``: constraint_expressions(run), when the caller has them)."""
    import sympy as sp
    out = []
    for pc, e, syms in (constraint_expressions(run) if exprs is None else exprs):
        f = sp.lambdify([syms[n] for n in run.states], e, "numpy")
        out.append((pc, np.broadcast_to(np.asarray(f(*xs.T), dtype=float), (len(xs),))))
    return out


def planned_bounds(pc: dict) -> tuple:
    """(lower, upper) the OCP plans within: a path constraint's bounds less its margin
    (controller.json; -inf / inf for a missing side, which keeps no margin)."""
    m = float(pc.get("margin") or 0.0)
    lo, hi = pc["bounds"]
    return (-np.inf if lo is None else lo + m, np.inf if hi is None else hi - m)


def _wall_line(coef, level, box) -> tuple:
    """(xs, ys): the segment where a x + b y + c0 = level (coef = (a, b, c0)) crosses the
    drawn box (x0, x1, y0, y1), as y over x where |b| >= |a|, else as x over y."""
    a, b, c0 = coef
    x0, x1, y0, y1 = box
    if abs(b) >= abs(a):
        xs = np.array([x0, x1])
        return xs, (level - c0 - a * xs) / b
    ys = np.array([y0, y1])
    return (level - c0 - b * ys) / a, ys


def draw_path_constraints(ax, run: Run) -> None:
    """Walls (path constraints affine in the drawn position, e.g. y >= -0.5) as lines with
    the forbidden side hatched, a wall's margin as a dashed line where the plan stops, and
    the samples where a constraint is active (within 1 % of the bound the OCP plans with,
    the margin included) as red dots."""
    if not run.path_constraints:
        return
    import sympy as sp
    exprs = constraint_expressions(run)
    dr = run.drawing or {"position": run.states[:2]}
    pxn, pyn = dr["position"]
    px, py = sp.Symbol(pxn, real=True), sp.Symbol(pyn, real=True)
    pxs, pys = path_xy(run)      # walls drawn over the path's extent, and a margin
    m = 0.15 * max(np.ptp(pxs), np.ptp(pys), 0.2)
    x0, x1, y0, y1 = pxs.min() - m, pxs.max() + m, pys.min() - m, pys.max() + m
    for pc, e, _ in exprs:
        if not e.free_symbols <= {px, py} or sp.Poly(e, px, py).total_degree() != 1:
            continue
        coef = (float(e.coeff(px)), float(e.coeff(py)), float(e.subs({px: 0, py: 0})))
        a, b, _ = coef
        margin = float(pc.get("margin") or 0.0)
        for k, bound in enumerate(pc["bounds"]):
            if bound is None:
                continue
            xs, ys = _wall_line(coef, bound, (x0, x1, y0, y1))
            if abs(b) >= abs(a):
                far = y0 if (k == 0) == (b > 0) else y1
                ax.fill_between(xs, ys, far, color="grey", alpha=0.15, hatch="//", lw=0)
            else:
                far = x0 if (k == 0) == (a > 0) else x1
                ax.fill_betweenx(ys, xs, far, color="grey", alpha=0.15, hatch="//", lw=0)
            ax.plot(xs, ys, color="black", lw=1.2,
                    label=f"{pc['name']} {'>=' if k == 0 else '<='} {bound:g}")
            if margin > 0:     # the same line moved by the margin into the allowed side
                planned = planned_bounds(pc)[k]
                ax.plot(*_wall_line(coef, planned, (x0, x1, y0, y1)), color="black", lw=0.8,
                        ls=(0, (4, 3)),
                        label=f"{pc['name']} planned within {planned:g} (margin {margin:g})")
    active = np.zeros(len(run.x), dtype=bool)
    for pc, v in constraint_values(run, run.x, exprs):
        lo, hi = planned_bounds(pc)
        size = hi - lo if np.isfinite(hi - lo) else max(1.0, abs(lo if np.isfinite(lo) else hi))
        active |= (v - lo < 0.01 * size) | (hi - v < 0.01 * size)
    if active.any():
        px_, py_ = path_xy(run, run.x)
        ax.plot(px_[active], py_[active], ".", color="red", ms=5, label="constraint active")


def rate_active(run: Run) -> np.ndarray:
    """(N, n_u): the samples whose input stepped by its rate bound x dt (to 1e-6 relative)
    from the one before (u = 0 before the first)."""
    u = np.asarray(run.u, dtype=float)
    dt = float(run.t[1] - run.t[0]) if len(run.t) > 1 else 1.0
    du = np.abs(np.diff(np.vstack([np.zeros((1, u.shape[1])), u]), axis=0))
    bound = np.asarray(run.rate_bounds, dtype=float) * dt
    return du >= (1 - 1e-6) * bound


def mark_rate_limits(ax, run: Run, color) -> None:
    """Open circles on the input steps where the rate limit is active."""
    active = rate_active(run)
    for j, name in enumerate(run.inputs):
        if active[:, j].any():
            ax.plot(np.asarray(run.t)[active[:, j]], np.asarray(run.u)[active[:, j], j], "o",
                    mfc="none", color=color, ms=4,
                    label=f"{name} at its rate limit {run.rate_bounds[j]:g}/s")


def figure(run: Run, compare: Optional[Run] = None):
    """The four-panel figure; ``compare`` overlays a second controller."""
    runs = [run] + ([compare] if compare is not None else [])
    fig = plt.figure(figsize=(12, 8), constrained_layout=True)
    gs = fig.add_gridspec(3, 2, width_ratios=(1.25, 1))
    ax_path = fig.add_subplot(gs[:, 0])
    ax_val = fig.add_subplot(gs[0, 1])
    ax_u = fig.add_subplot(gs[1, 1], sharex=ax_val)
    ax_cpu = fig.add_subplot(gs[2, 1], sharex=ax_val)
    ax_it = ax_cpu.twinx()
    for r, color in zip(runs, COLORS):
        px, py = path_xy(r)
        ax_path.plot(px, py, color=color, lw=1.8, label=r.label)
        snaps = snapshot_states(r)
        for j, state in enumerate(snaps):
            draw_vehicle(ax_path, r, state, alpha=0.2 + 0.6 * j / max(1, len(snaps) - 1), color=color)
        v = np.where(r.value > 0, r.value, np.nan)
        ax_val.semilogy(r.t, v, color=color, label=r.label)
        for j, name in enumerate(r.inputs):
            ax_u.step(r.t, r.u[:, j], where="post", color=color, ls=("-", "--", ":", "-.")[j % 4],
                      label=f"{name} ({r.label})")
        if r.rate_bounds is not None:
            mark_rate_limits(ax_u, r, color)
        ax_cpu.plot(r.t, r.solve_ms, color=color, label=f"solve ms ({r.label})")
        ax_it.plot(r.t, r.iterations, color=color, ls=":", label=f"iterations ({r.label})")
    for j, (lo, hi) in enumerate(run.input_bounds):
        for b in (lo, hi):
            ax_u.axhline(b, color="grey", lw=0.6, ls=(0, (4, 4)))
    dr = run.drawing or {"position": run.states[:2]}
    idx = {n: i for i, n in enumerate(run.states)}
    ax_path.plot(run.setpoint[idx[dr["position"][0]]], run.setpoint[idx[dr["position"][1]]],
                 "x", color="red", ms=10, mew=2, label="setpoint")
    draw_path_constraints(ax_path, run)
    draw_obstacles(ax_path, run)
    if run.tolerance is not None:
        draw_tolerance_box(ax_path, run, idx[dr["position"][0]], idx[dr["position"][1]])
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.grid(True, lw=0.3)
    ax_path.set_xlabel(f"{dr['position'][0]} in m")
    ax_path.set_ylabel(f"{dr['position'][1]} in m")
    ax_path.set_title("(a) path of the reference point P")
    ax_path.legend(loc="best", fontsize=8)
    ax_val.set_title("(b) value function (unscaled)")
    ax_val.grid(True, which="both", lw=0.3)
    ax_u.set_title("(c) inputs and bounds")
    ax_u.grid(True, lw=0.3)
    ax_u.legend(fontsize=7, ncol=2, loc="upper right")
    ax_cpu.set_title("(d) solver effort per step")
    ax_cpu.set_xlabel("t in s")
    ax_cpu.set_ylabel("solve time in ms")
    ax_it.set_ylabel("iterations")
    ax_cpu.grid(True, lw=0.3)
    return fig


def draw_tolerance_box(ax, run: Run, ix: int, iy: int, exit_factor: float = 2.0) -> None:
    """The parking tolerance of the position states around the setpoint (solid: rest is
    entered inside it; dashed: ``exit_factor`` times it, where a rest ends).  A position
    state without a tolerance (0, as precise as possible) draws as a line."""
    from matplotlib.patches import Rectangle
    cx, cy = run.setpoint[ix], run.setpoint[iy]
    tx, ty = run.tolerance[ix], run.tolerance[iy]
    for f, ls, label in ((1.0, "-", "tolerance box"), (exit_factor, "--", f"{exit_factor:g}x (rest ends)")):
        ax.add_patch(Rectangle((cx - f * tx, cy - f * ty), 2 * f * tx, 2 * f * ty, fill=False,
                               edgecolor="red", lw=0.9, ls=ls, label=label))


def save_figure(run: Run, path, compare: Optional[Run] = None) -> None:
    fig = figure(run, compare)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_animation(run: Run, path, fps: int = 8) -> str:
    """A moving picture of the manoeuvre: .gif (Pillow), or .mp4 when ffmpeg is present."""
    from matplotlib import animation

    path = str(path)
    fig, ax = plt.subplots(figsize=(6, 6))
    px, py = path_xy(run)
    pad = 0.3
    xs = np.concatenate([px] + [np.asarray(o)[:, 0] for o in run.obstacles])
    ys = np.concatenate([py] + [np.asarray(o)[:, 1] for o in run.obstacles])
    ax.set_xlim(xs.min() - pad, xs.max() + pad)
    ax.set_ylim(ys.min() - pad, ys.max() + pad)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    (line,) = ax.plot([], [], color=COLORS[0])
    sx, sy = path_xy(run, run.x)
    still = set(map(id, draw_obstacles(ax, run)))     # drawn once, kept in every frame

    def update(k):
        for artist in list(ax.patches) + list(ax.texts) + list(ax.lines)[1:]:
            if id(artist) not in still:
                artist.remove()
        line.set_data(sx[:k + 1], sy[:k + 1])
        draw_vehicle(ax, run, run.x[k], alpha=0.8, color=COLORS[0])
        ax.set_title(f"{run.label}: t = {run.t[k]:.2f} s")
        return [line]

    anim = animation.FuncAnimation(fig, update, frames=len(run.t), blit=False)
    if path.endswith(".mp4") and animation.writers.is_available("ffmpeg"):
        anim.save(path, writer=animation.FFMpegWriter(fps=fps))
    else:
        if path.endswith(".mp4"):
            path = path[:-4] + ".gif"
        anim.save(path, writer=animation.PillowWriter(fps=fps))
    plt.close(fig)
    return path
