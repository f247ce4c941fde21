"""The vehicle's footprint in the world (issue 34): the spec's outlines (``footprint:``, in
controller.json) placed at a state as ``drawing`` places the vehicle, grown by the margin,
and their clearance to polygon obstacles, along a closed loop's fine path (every plant
substep, ``sim.simulate``'s ``x_fine``).  Host side only: the generated controller does not
see obstacles yet.

Placement (shared with plots.draw_vehicle): the body's frame has its origin at the
reference point P = (drawing.position) and its x axis along drawing.heading; trailer i's
axle is hitch length l_i behind the previous axle (P for the first) along its own heading
theta_i, and its frame has its origin there, x along theta_i.  A vertex (a, b) of a frame at
(p_x, p_y, psi) is at (p_x + a cos psi - b sin psi, p_y + a sin psi + b cos psi).

Clearance is the Euclidean distance between the vehicle's outlines (without the margin) and
the obstacles, 0 where they touch or overlap (shapely); the margin is kept where the
clearance is >= margin.  Obstacles are simple polygons (convex or not), checked as the C
side will check them: finite, >= 3 vertices, simple, at most ``max_obstacles`` of at most
``max_vertices`` vertices each.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..derive.footprint_check import check_simple_polygon

# the sizing the issue proposes for the controller (obstacles: {max: 64, max_vertices: 16});
# the checks use it until the spec has the field
MAX_OBSTACLES = 64
MAX_VERTICES = 16


@dataclass(frozen=True)
class Footprint:
    """controller.json's ``footprint`` with the drawing that places it."""
    body: np.ndarray               # (k, 2) in the body's frame about P
    trailers: tuple                # per trailer: (k_i, 2) in its frame about its axle
    margin: float
    position: tuple                # the state names of P (drawing.position)
    heading: str                   # the body's heading state
    hitches: tuple                 # ((trailer heading state, hitch length), ...)

    @classmethod
    def from_meta(cls, meta: dict) -> Optional["Footprint"]:
        """The footprint of a controller (controller.json's meta), None without one."""
        fp, dr = meta.get("footprint"), meta.get("drawing")
        if fp is None or dr is None:
            return None
        return cls(body=np.asarray(fp["body"], float),
                   trailers=tuple(np.asarray(t, float) for t in fp.get("trailers", ())),
                   margin=float(fp.get("margin", 0.0)), position=tuple(dr["position"]),
                   heading=dr["heading"],
                   hitches=tuple((name, float(length)) for name, length in dr.get("trailers", ())))

    @property
    def outlines(self) -> tuple:
        """(body, trailer 1, ...) outlines in their own frames."""
        return (self.body,) + self.trailers


def frames(drawing: dict, states, xs) -> np.ndarray:
    """(N, 1 + n_trailers, 3): the frames (p_x, p_y, psi) of the body and of each trailer at
    the states ``xs`` ((N, n_x) or one state), as ``drawing`` (controller.json's drawing, a
    DrawingSpec as a dict) places them; without a heading, psi = 0 and no trailers."""
    xs = np.atleast_2d(np.asarray(xs, dtype=float))
    idx = {n: i for i, n in enumerate(states)}
    px, py = xs[:, idx[drawing["position"][0]]], xs[:, idx[drawing["position"][1]]]
    heading = drawing.get("heading")
    psi = xs[:, idx[heading]] if heading is not None else np.zeros(len(xs))
    out = [np.column_stack([px, py, psi])]
    hx, hy = px, py
    for name, length in (drawing.get("trailers") or ()) if heading is not None else ():
        ti = xs[:, idx[name]]
        hx, hy = hx - length * np.cos(ti), hy - length * np.sin(ti)
        out.append(np.column_stack([hx, hy, ti]))
    return np.stack(out, axis=1)


def place(outline, frame) -> np.ndarray:
    """The outline's vertices ((k, 2), own frame) in the world at ``frame`` = (p_x, p_y, psi),
    one frame (3,) -> (k, 2) or many (N, 3) -> (N, k, 2)."""
    outline = np.asarray(outline, dtype=float)
    f = np.asarray(frame, dtype=float)
    c, s = np.cos(f[..., 2])[..., None], np.sin(f[..., 2])[..., None]
    a, b = outline[:, 0], outline[:, 1]
    return np.stack([f[..., 0:1] + c * a - s * b, f[..., 1:2] + s * a + c * b], axis=-1)


def world_outlines(fp: Footprint, states, x) -> list:
    """The body's and each trailer's outline at the state ``x`` as world vertex arrays."""
    fr = frames(_drawing(fp), states, x)[0]
    return [place(o, fr[i]) for i, o in enumerate(fp.outlines)]


def polygons(fp: Footprint, states, x, inflated: bool = False) -> list:
    """The same as shapely Polygons; ``inflated``: grown by the margin (the Minkowski sum
    with a disk of that radius: every point within the margin of the outline)."""
    import shapely
    polys = [shapely.Polygon(v) for v in world_outlines(fp, states, x)]
    if inflated and fp.margin > 0:
        polys = [p.buffer(fp.margin, quad_segs=16) for p in polys]
    return polys


def _drawing(fp: Footprint) -> dict:
    return {"position": fp.position, "heading": fp.heading, "trailers": fp.hitches}


def check_obstacles(obstacles, max_obstacles: int = MAX_OBSTACLES,
                    max_vertices: int = MAX_VERTICES, field: str = "obstacles") -> tuple:
    """The obstacles as a tuple of (k, 2) float arrays, or ValueError naming the first bad
    one (``field[i]``): too many, too many or too few vertices, not [x, y] pairs, not finite,
    not a simple polygon."""
    if not isinstance(obstacles, (list, tuple)):
        raise ValueError(f"{field}: expected a list of polygons [[x, y], ...]")
    if len(obstacles) > max_obstacles:
        raise ValueError(f"{field}: {len(obstacles)} obstacles, at most {max_obstacles}")
    out = []
    for i, ob in enumerate(obstacles):
        where = f"{field}[{i}]"
        if not isinstance(ob, (list, tuple, np.ndarray)) or len(ob) < 3:
            n = len(ob) if isinstance(ob, (list, tuple, np.ndarray)) else None
            raise ValueError(f"{where}: expected a polygon of at least 3 vertices [x, y]"
                             + ("" if n is None else f", got {n}"))
        if len(ob) > max_vertices:
            raise ValueError(f"{where}: {len(ob)} vertices, at most {max_vertices}")
        verts = []
        for j, v in enumerate(ob):
            if not isinstance(v, (list, tuple, np.ndarray)) or len(v) != 2:
                raise ValueError(f"{where}[{j}]: expected a vertex [x, y]")
            pair = []
            for k, c in enumerate(v):
                if isinstance(c, (bool, np.bool_)) or not isinstance(c, (int, float, np.number)):
                    raise ValueError(f"{where}[{j}][{k}]: expected a number, got {c!r}")
                if not np.isfinite(c):
                    raise ValueError(f"{where}[{j}][{k}]: must be finite, got {c!r}")
                pair.append(float(c))
            verts.append(pair)
        problem = check_simple_polygon([tuple(v) for v in verts])
        if problem:
            raise ValueError(f"{where}: {problem}")
        out.append(np.array(verts))
    return tuple(out)


@dataclass(frozen=True)
class Clearance:
    """Clearance of the outlines to the obstacles along states ``xs`` (one row per state)."""
    distance: np.ndarray           # (N,) min over outlines and obstacles, 0 = touch/overlap
    part: np.ndarray               # (N,) which outline is nearest (0 body, i trailer i)
    obstacle: np.ndarray           # (N,) which obstacle is nearest (-1: none)

    @property
    def minimum(self) -> float:
        return float(np.min(self.distance)) if len(self.distance) else float("inf")

    @property
    def overlap(self) -> np.ndarray:
        """(N,) bool: an outline touches or overlaps an obstacle."""
        return self.distance <= 0.0


def clearance(fp: Footprint, states, xs, obstacles) -> Clearance:
    """Distance of the body and trailers (without the margin) to the obstacles ((k, 2)
    arrays) at each state of ``xs`` ((N, n_x)): shapely's vectorised distance, 0 where an
    outline intersects an obstacle (its boundary or inside).  Without obstacles: inf."""
    import shapely
    xs = np.atleast_2d(np.asarray(xs, dtype=float))
    n = len(xs)
    if not obstacles:
        return Clearance(np.full(n, np.inf), np.zeros(n, int), np.full(n, -1))
    obs = np.array([shapely.Polygon(o) for o in obstacles], dtype=object)
    fr = frames(_drawing(fp), states, xs)
    per_part = []
    for i, outline in enumerate(fp.outlines):
        polys = shapely.polygons(place(outline, fr[:, i]))             # (N,)
        per_part.append(shapely.distance(polys[:, None], obs[None, :]))  # (N, M)
    d = np.stack(per_part, axis=1)                                        # (N, P, M)
    flat = d.reshape(n, -1)
    k = np.argmin(flat, axis=1)
    return Clearance(distance=flat[np.arange(n), k], part=k // len(obstacles),
                     obstacle=k % len(obstacles))


def overlaps(fp: Footprint, states, x, obstacles, inflated: bool = False) -> bool:
    """Does the footprint at the state ``x`` touch or overlap an obstacle?  ``inflated``:
    the outlines grown by the margin (clearance < margin counts)."""
    d = clearance(fp, states, x, obstacles).minimum
    return bool(d <= (fp.margin if inflated else 0.0))
