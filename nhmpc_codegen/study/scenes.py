"""``nhmpc-study OUTDIR --scenes DIR``: every scene file of a folder (run/scene.py) as one
closed loop on the study engine (a LocalCluster or a Dask scheduler), written as
OUT/results.csv (one row per scene: parked, time to park, minimum clearance, overlap, path
length, direction changes, prepare time, solve times) and
OUT/summary.md.  The scenes are read and checked in the client, so a bad file stops the study
before any worker starts (exit 2, nothing written).
"""
from __future__ import annotations

import csv
import time
from pathlib import Path

from ..run.scene import PARK_TOL, check_scene, load_scene, report, scene_files, apply_scene
from ..run.sim import simulate

COLUMNS = ("scene", "parked", "time_to_park", "min_clearance", "overlap", "first_overlap_t",
           "overlap_fraction", "margin", "final_max_dev", "obstacles", "duration", "non_ok",
           "median_solve_ms", "max_solve_ms", "path_length", "direction_changes", "prepare_s")


def load_scenes(folder, meta: dict, outdir, duration=None) -> list:
    """The folder's scenes, each checked against the controller (run/scene.py); SceneError
    naming the first bad file.  ``duration``: instead of each scene's own."""
    import dataclasses
    out = []
    for path in scene_files(folder):
        scene = load_scene(path, tuple(meta["states"]))
        check_scene(meta, scene, outdir)
        if duration is not None:
            scene = dataclasses.replace(scene, duration=float(duration))
        out.append(scene)
    return out


def run_scene(item, package, options, budget=0.0, tol=PARK_TOL) -> dict:
    """One scene's closed loop on a worker: ``item = (index, scene)``; the row of results.csv
    (and the SceneReport's fields for the summary)."""
    index, scene = item
    with package.controller(**options) as c:
        fp = check_scene(c.meta, scene, c.outdir)
        apply_scene(c, scene)
        res = simulate(c, scene.start, scene.duration, progress=False, budget=budget)
        r = report(res, c, scene, fp, tol)
    return {"index": index, "scene": r.name, "parked": r.parked, "time_to_park": r.time_to_park,
            "min_clearance": r.min_clearance, "overlap": r.overlap,
            "first_overlap_t": r.first_overlap_t, "overlap_fraction": r.overlap_fraction,
            "margin": r.margin, "final_max_dev": r.final_dev, "obstacles": len(scene.obstacles),
            "duration": scene.duration, "non_ok": r.non_ok,
            "median_solve_ms": r.median_solve_ms, "max_solve_ms": r.max_solve_ms,
            "path_length": r.path_length, "direction_changes": r.direction_changes,
            "prepare_s": r.prepare_s}


def run_scenes(scenes, package, engine, options, budget=0.0, tol=PARK_TOL) -> list:
    return engine.map(run_scene, list(enumerate(scenes)), package=package, options=options,
                      budget=budget, tol=tol)


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return int(v)
    return repr(v) if isinstance(v, float) else v


def write_results(path, rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_cell(r[k]) for k in COLUMNS])


def summary_markdown(rows, name: str, folder, engine_description: str, wall_s: float,
                     deadline: str, tol: float = PARK_TOL, sees_obstacles: bool = False) -> str:
    n = len(rows)
    parked = sum(r["parked"] for r in rows)
    hit = sum(r["overlap"] for r in rows)
    clean = sum(r["parked"] and not r["overlap"] for r in rows)
    lines = [f"# Scenes: {name}", "",
             f"- scenes: {n} from {folder}",
             f"- parked (max |x - goal| <= {tol:g} from some time to the end): {parked} of {n}",
             f"- footprint overlapped an obstacle (at some plant substep): {hit} of {n}",
             f"- parked without any overlap: {clean} of {n}",
             f"- {deadline}",
             "- the controller keeps its footprint off the obstacles (`obstacles:`, issue 34)"
             if sees_obstacles else
             "- the controller does not see the obstacles (generated without `obstacles:`): "
             "the overlaps are the baseline for obstacle-aware control",
             f"- engine: {engine_description}", f"- wall time: {wall_s:.1f} s", "",
             "| scene | parked | time to park (s) | min clearance (m) | overlap | first overlap (s) "
             "| overlap share | obstacles |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {'yes' if r['parked'] else 'no'} | "
            f"{'' if r['time_to_park'] is None else format(r['time_to_park'], 'g')} | "
            f"{r['min_clearance']:.4g} | {'yes' if r['overlap'] else 'no'} | "
            f"{'' if r['first_overlap_t'] is None else format(r['first_overlap_t'], '.3f')} | "
            f"{r['overlap_fraction']:.1%} | {r['obstacles']} |")
    return "\n".join(lines)


def main_scenes(a, outdir: Path, meta: dict, options: dict, budget: float,
                deadline: str) -> int:
    """The --scenes branch of nhmpc-study (the arguments checked by studies.main;
    ``deadline``: the summary's line on the solve deadline)."""
    import sys

    from ..emit.outdir import write_outdir
    from .engine import ControllerPackage, TaskError, start_engine
    try:
        scenes = load_scenes(a.scenes, meta, outdir, a.duration)
        package = ControllerPackage.from_outdir(outdir)
        with package.controller(**options) as probe:    # fail here, not on every worker
            for scene in scenes:
                apply_scene(probe, scene)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    engine = start_engine(a.scheduler, a.workers)
    if engine is None:
        return 2
    try:
        with engine:
            rows = run_scenes(scenes, package, engine, options, budget, a.tol)
            description = engine.description
    except TaskError as exc:
        print(f"error: scene {exc.index} failed on a worker: {exc}", file=sys.stderr)
        return 3
    wall = time.perf_counter() - t0
    text = summary_markdown(rows, package.name, a.scenes, description, wall, deadline, a.tol,
                            sees_obstacles="obstacles" in meta)

    def write(tmp: Path) -> None:
        write_results(tmp / "results.csv", rows)
        (tmp / "summary.md").write_text(text + "\n", encoding="utf-8")

    write_outdir(Path(a.out), write)
    parked = sum(r["parked"] for r in rows)
    hit = sum(r["overlap"] for r in rows)
    print(f"{package.name}: {len(rows)} scenes, {parked} parked, {hit} overlapped an obstacle "
          f"({description}, {wall:.1f} s); wrote {a.out}/results.csv, summary.md")
    return 0
