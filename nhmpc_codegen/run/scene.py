"""Scenes (issue 34, item 6): a start, a goal and polygon obstacles in one YAML file, run as a
closed loop from start to goal, with the footprint's clearance to the obstacles measured at
every plant substep (``sim.simulate``'s fine path) and reported.

    start: [0.6, 0.25, 0, 0]          # the vehicle's state, one entry per state
    goal: [0, 0, 0, 0]                # the setpoint (a run-time-setpoint controller), optional
                                      # with a fixed setpoint (then it must be that setpoint)
    obstacles:                        # simple polygons [[x, y], ...], convex or not
      - [[-0.48, -0.07], [-0.15, -0.07], [-0.15, 0.07], [-0.48, 0.07]]
    duration: 30                      # seconds, optional (default 30)
    description: free text            # optional

A controller generated with `obstacles:` gets the scene's obstacles (apply_scene) and keeps
its footprint off them; one without sees none, and the scene measures what its outline does
among them (the baseline).  Entries of start and goal may
be constant expressions as in the vehicle YAML (``pi/2``); never eval.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ..derive.expressions import SpecError, parse_expression
from .footprint import Footprint, check_obstacles, clearance

FIELDS = ("description", "start", "goal", "obstacles", "duration")
DEFAULT_DURATION = 30.0
PARK_TOL = 1e-3          # parked: max |x - goal| <= this at the samples from then on


class SceneError(ValueError):
    """A bad scene file: one line naming the file and the field."""


@dataclass(frozen=True)
class Scene:
    name: str                       # the file's stem
    path: str
    start: tuple
    goal: Optional[tuple]           # None: the controller's (fixed) setpoint
    obstacles: tuple                # (k, 2) float arrays
    duration: float
    description: str = ""


def _vector(value, n: int, states, field: str) -> tuple:
    if not isinstance(value, list):
        raise SceneError(f"{field}: expected a list of {n} numbers ({', '.join(states)}), "
                         f"got {type(value).__name__}")
    if len(value) != n:
        raise SceneError(f"{field}: expected {n} numbers ({', '.join(states)}), got {len(value)}")
    out = []
    for i, v in enumerate(value):
        where = f"{field}[{i}]"
        if isinstance(v, bool) or not isinstance(v, (int, float, str)):
            raise SceneError(f"{where}: expected a number, got {type(v).__name__}")
        try:
            f = float(parse_expression(v, {}, where)) if isinstance(v, str) else float(v)
        except SpecError as exc:
            raise SceneError(str(exc)) from None
        except TypeError:
            raise SceneError(f"{where}: {v!r} is not a number") from None
        if not math.isfinite(f):
            raise SceneError(f"{where}: must be finite, got {v!r}")
        out.append(f)
    return tuple(out)


def load_scene(path, states) -> Scene:
    """The scene file at ``path`` for a controller with these ``states``; SceneError naming
    the file and the field (``FILE: obstacles[2]: ...``) for anything wrong."""
    import yaml
    path = Path(path)
    label = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise SceneError(f"{label}: not a text file") from None
    except OSError as exc:
        raise SceneError(f"{label}: cannot read it ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise SceneError(f"{label}: yaml: not a YAML file{where}") from None
    try:
        return _scene(data, path, states)
    except SceneError as exc:
        raise SceneError(f"{label}: {exc}") from None
    except ValueError as exc:          # footprint.check_obstacles: "obstacles[i]: ..."
        raise SceneError(f"{label}: {exc}") from None


def _scene(data, path: Path, states) -> Scene:
    if not isinstance(data, dict):
        raise SceneError(f"expected a mapping with start, goal, obstacles, got "
                         f"{type(data).__name__}")
    for key in data:
        if key not in FIELDS:
            raise SceneError(f"{key}: unknown field (allowed: {', '.join(FIELDS)})")
    for key in ("start", "obstacles"):
        if key not in data:
            raise SceneError(f"{key}: required field is missing")
    n = len(states)
    start = _vector(data["start"], n, states, "start")
    goal = None if data.get("goal") is None else _vector(data["goal"], n, states, "goal")
    obstacles = check_obstacles(data["obstacles"])
    duration = data.get("duration", DEFAULT_DURATION)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) \
            or not math.isfinite(duration) or duration <= 0:
        raise SceneError(f"duration: must be a number of seconds > 0, got {duration!r}")
    desc = data.get("description") or ""
    if not isinstance(desc, str):
        raise SceneError(f"description: expected text, got {type(desc).__name__}")
    return Scene(name=path.stem, path=str(path), start=start, goal=goal, obstacles=obstacles,
                 duration=float(duration), description=desc)


def scene_files(folder) -> list:
    """The scene files of a folder (*.yaml and *.yml, sorted by name); ValueError if none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SceneError(f"--scenes: {folder} is not a directory")
    files = sorted(p for p in folder.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file())
    if not files:
        raise SceneError(f"--scenes: {folder} holds no scene files (*.yaml)")
    return files


def check_scene(meta: dict, scene: Scene, outdir="OUTDIR") -> Footprint:
    """The scene against a controller's controller.json (``meta``), before anything runs:
    the footprint the clearance is measured for (the spec's ``footprint:``), a goal for a
    run-time setpoint or none different from the fixed one, neither the start nor the goal
    overlapping an obstacle.  SceneError naming the file and the field."""
    fp = Footprint.from_meta(meta)
    if fp is None:
        raise SceneError(f"{outdir}: the controller has no footprint to measure clearance "
                         f"with (add footprint: to its spec and generate it again)")
    label = scene.path
    runtime = bool(meta.get("runtime_setpoint"))
    if runtime and scene.goal is None:
        raise SceneError(f"{label}: goal: required for a run-time-setpoint controller")
    if not runtime and scene.goal is not None \
            and not np.allclose(scene.goal, meta["setpoint"], rtol=0, atol=1e-12):
        fixed = ", ".join(f"{v:g}" for v in meta["setpoint"])
        raise SceneError(f"{label}: goal: this controller's setpoint is fixed at ({fixed}); "
                         f"generate it with 'setpoint: runtime' to park at another goal")
    goal = scene.goal if scene.goal is not None else tuple(meta["setpoint"])
    for what, x in (("start", scene.start), ("goal", goal)):
        c = clearance(fp, meta["states"], x, scene.obstacles)
        if c.overlap[0]:
            raise SceneError(f"{label}: {what}: the footprint there overlaps "
                             f"obstacles[{int(c.obstacle[0])}]")
    return fp


def apply_scene(controller, scene: Scene) -> None:
    """The scene's goal as the controller's run-time setpoint and, for a controller with
    obstacle rows (`obstacles:`), its obstacles (refused: SceneError)."""
    if controller.has_obstacles:       # another scene's obstacles must not judge this goal
        controller.set_obstacles([])
    if scene.goal is not None and controller.meta.get("runtime_setpoint"):
        try:
            controller.set_setpoint(scene.goal)
        except ValueError as exc:
            raise SceneError(f"{scene.path}: goal: {exc}") from None
    if controller.has_obstacles:
        try:
            controller.set_obstacles(list(scene.obstacles))
        except ValueError as exc:
            raise SceneError(f"{scene.path}: obstacles: {exc}") from None


@dataclass(frozen=True)
class SceneReport:
    """What a scene's closed loop did (clearance at every plant substep)."""
    name: str
    parked: bool                    # max |x - goal| <= tol from time_to_park to the end
    time_to_park: Optional[float]
    final_dev: float                # max |x_N - goal|
    min_clearance: float            # m, body and trailers without the margin (0 = overlap)
    min_clearance_t: float
    nearest: tuple                  # (part, obstacle index) at the minimum
    margin: float
    first_overlap_t: Optional[float]
    overlap_fraction: float         # of the substeps
    non_ok: int
    median_solve_ms: float
    max_solve_ms: float
    first_overlap_state: Optional[tuple] = None
    tol: float = PARK_TOL
    path_length: float = 0.0        # m, of the reference point P over the plant substeps
    direction_changes: int = 0      # reversals between legs >= MIN_LEG of P's motion (cusps)
    prepare_s: float = 0.0          # wall time of prepare (route and first solve)

    @property
    def overlap(self) -> bool:
        return self.first_overlap_t is not None

    @property
    def margin_kept(self) -> bool:
        return self.min_clearance >= self.margin


MIN_LEG = 1e-3   # m: a leg of one drive direction shorter than this (the parking tolerance)
                 # is not counted as a manoeuvre (the final approach's shrinking wiggles)


def path_measures(fp: Footprint, states, fine) -> tuple:
    """(path length of P, direction changes) along the plant substeps ``fine``.  The motion
    along the heading splits the path into legs of one sign (standing still in between does
    not end a leg); legs shorter than MIN_LEG are left out and neighbours of the same sign
    merged; the changes are the legs left, minus one."""
    idx = {n: i for i, n in enumerate(states)}
    p = fine[:, [idx[fp.position[0]], idx[fp.position[1]]]]
    dp = np.diff(p, axis=0)
    length = float(np.sum(np.hypot(dp[:, 0], dp[:, 1])))
    if fp.heading is None or len(dp) == 0:
        return length, 0
    psi = fine[:-1, idx[fp.heading]]
    along = dp[:, 0] * np.cos(psi) + dp[:, 1] * np.sin(psi)
    legs = []                                   # [sign, length along]
    for a in along[np.abs(along) > 1e-12]:
        sign = 1 if a > 0 else -1
        if legs and legs[-1][0] == sign:
            legs[-1][1] += abs(a)
        else:
            legs.append([sign, abs(a)])
    kept = []
    for sign, size in legs:
        if size < MIN_LEG:
            continue
        if kept and kept[-1] == sign:
            continue
        kept.append(sign)
    return length, max(0, len(kept) - 1)


def report(result: dict, controller, scene: Scene, fp: Footprint,
           tol: float = PARK_TOL) -> SceneReport:
    """Clearance and collisions along the fine path (every plant substep; its times spread
    evenly over the run, which is exact for the plant's uniform substeps), parking at the
    samples (max |x - goal| <= ``tol``)."""
    t = np.asarray(result["t"], float)
    x = np.asarray(result["x"], float)
    fine = np.asarray(result["x_fine"], float)
    tf = np.linspace(0.0, float(t[-1]), len(fine))
    c = clearance(fp, controller.states, fine, scene.obstacles)
    k = int(np.argmin(c.distance))
    hits = np.flatnonzero(c.overlap)
    err = np.max(np.abs(x - np.asarray(controller.setpoint)), axis=1)
    within = err <= tol
    parked = bool(within[-1])
    t_park = None
    if parked:
        outside = np.flatnonzero(~within)
        t_park = float(t[outside[-1] + 1]) if len(outside) else 0.0
    ms = np.asarray(result["solve_ms"], float)
    length, changes = path_measures(fp, controller.states, fine)
    return SceneReport(
        name=scene.name, parked=parked, time_to_park=t_park, final_dev=float(err[-1]),
        min_clearance=float(c.distance[k]), min_clearance_t=float(tf[k]),
        nearest=(int(c.part[k]), int(c.obstacle[k])), margin=fp.margin,
        first_overlap_t=float(tf[hits[0]]) if len(hits) else None,
        overlap_fraction=float(len(hits) / len(fine)),
        non_ok=int(np.sum(np.asarray(result["status"]) > 1)),
        median_solve_ms=float(np.median(ms)), max_solve_ms=float(np.max(ms)),
        first_overlap_state=tuple(map(float, fine[hits[0]])) if len(hits) else None, tol=tol,
        path_length=length, direction_changes=changes,
        prepare_s=float(result.get("prepare_s", 0.0)))


def _part(i: int) -> str:
    return "body" if i == 0 else f"trailer {i}"


def report_lines(r: SceneReport, n_substeps: int, sees_obstacles: bool = False) -> list:
    part, ob = r.nearest
    lines = [f"clearance: minimum {r.min_clearance:.4g} m at t = {r.min_clearance_t:.3f} s "
             f"({_part(part)} to obstacles[{ob}]), over {n_substeps} plant substeps; margin "
             f"{r.margin:g} m kept: {'yes' if r.margin_kept else 'no'}"]
    if r.overlap:
        lines.append(f"collisions: first overlap at t = {r.first_overlap_t:.3f} s; the footprint "
                     f"overlaps an obstacle at {r.overlap_fraction:.1%} of the substeps")
    else:
        lines.append("collisions: none (no overlap at any plant substep)")
    lines.append(f"path: {r.path_length:.4g} m, {r.direction_changes} direction changes"
                 + (f"; prepare {r.prepare_s:.3g} s" if r.prepare_s > 0 else ""))
    lines.append(f"parked: {'yes' if r.parked else 'no'}"
                 + (f", within {r.tol:g} of the goal from t = {r.time_to_park:g} s"
                    if r.parked else f" (max |x - goal| = {r.final_dev:.3g} at the end)"))
    if r.overlap and not sees_obstacles:
        lines.append("note: the controller does not see the obstacles (generated without "
                     "`obstacles:`), so it drives through them; these numbers are the "
                     "baseline for obstacle-aware control")
    return lines
