"""Compiled controller (cffi) vs the same NLP in CasADi-Python, interleaved step by step.

One process; at every closed-loop step the measured state x_k is given to
  (a) the compiled controller with the ipopt backend  Controller(outdir, max_time=10).solve(x_k)
      -- the algorithm and options the reference mirrors (bench/closed_loop/casadi_ref.py), so that
      (a) and (b) solve the same NLP the same way and the ratio is the one of the code
  (b) CasadiReference: the same scaled NLP with CasADi's Ipopt (MX graph, CasADi AD exact
      Hessian; bench/closed_loop/casadi_ref.py)
  (c) the same with nlpsol option expand=True (SX graph)      [optional]
  (r) the shipped controller (the examples' riccati backend), built["shipped"]  [optional]:
      another algorithm on the same NLP, which may stop at other points of its flat
      valleys; timed on the same states and compared with (a)
and the plant is driven with (a)'s input (the controller library's reference plant,
RK4 with 10x the controller's substeps, as the C demo).  Times are wall clock
(time.perf_counter) around each call from Python, i.e. they include cffi marshalling
for (a), (r) and the Python-side guess/shift logic for (b)/(c).
"""
from __future__ import annotations

import contextlib
import statistics
import time

import numpy as np

from nhmpc_codegen.run.controller import Controller

from .build import MAX_TIME
from .casadi_ref import CasadiReference

AGREE_TOL = 1e-6


def run_scenario(built: dict, x0, duration: float, reps: int = 3, expand: bool = True,
                 log=print) -> dict:
    """built: spec, cost, outdir ((a): the ipopt backend) and optionally shipped ((r))."""
    spec, cost, outdir = built["spec"], built["cost"], built["outdir"]
    shipped = built.get("shipped")
    t0 = time.perf_counter()
    refs = {"b": CasadiReference(spec, cost, expand=False, max_time=MAX_TIME)}
    if expand:
        refs["c"] = CasadiReference(spec, cost, expand=True, max_time=MAX_TIME)
    setup_s = time.perf_counter() - t0
    dt = float(spec.mpc.sampling_time)
    steps = int(round(duration / dt))
    runs = []
    for rep in range(reps):
        for r in refs.values():
            r.reset()
        rec = {k: [] for k in ("ta", "ta_c", "ita", "sta", "ua", "va")}
        for key in refs:
            for k in ("t", "it", "st", "u", "v", "retry"):
                rec[f"{k}_{key}"] = []
        if shipped is not None:
            rec.update({k: [] for k in ("tr", "tr_c", "itr", "str", "ur")})
        with contextlib.ExitStack() as stack:
            ctrl = stack.enter_context(Controller(outdir, max_time=MAX_TIME))
            ship = (None if shipped is None
                    else stack.enter_context(Controller(shipped, max_time=MAX_TIME)))
            x = np.asarray(x0, float)
            for k in range(steps + 1):
                t = time.perf_counter()
                ua, st = ctrl.solve(x)
                rec["ta"].append(time.perf_counter() - t)
                rec["ta_c"].append(st.solve_ms * 1e-3)
                rec["ita"].append(st.iterations)
                rec["sta"].append(st.status)
                rec["ua"].append(ua)
                rec["va"].append(st.value)
                if ship is not None:
                    t = time.perf_counter()
                    ur, sr = ship.solve(x)
                    rec["tr"].append(time.perf_counter() - t)
                    rec["tr_c"].append(sr.solve_ms * 1e-3)
                    rec["itr"].append(sr.iterations)
                    rec["str"].append(sr.status)
                    rec["ur"].append(ur)
                for key, ref in refs.items():
                    t = time.perf_counter()
                    ub, info = ref.solve(x)
                    rec[f"t_{key}"].append(time.perf_counter() - t)
                    rec[f"it_{key}"].append(info["iterations"])
                    rec[f"st_{key}"].append(info["status"])
                    rec[f"u_{key}"].append(ub)
                    rec[f"v_{key}"].append(info["value"])
                    rec[f"retry_{key}"].append(info["retried"])
                if k < steps:
                    x = ctrl.plant_step(x, ua)
            rec["x_final"] = x
        rec = {k: np.asarray(v) for k, v in rec.items()}
        runs.append(rec)
        log(f"  rep {rep + 1}/{reps}: (a) median {np.median(rec['ta']) * 1e3:.1f} ms"
            + "".join(f", ({key}) median {np.median(rec[f't_{key}']) * 1e3:.1f} ms" for key in refs))
    return {"runs": runs, "keys": list(refs), "steps": steps + 1, "setup_s": setup_s,
            "ipopt_ref": "3.14 (CasADi wheel)", "shipped": shipped is not None}


def _p95(v):
    return float(np.percentile(v, 95))


def _compiled(runs, key: str) -> dict:
    """A compiled controller's times and iterations over the runs: key "a" (the records ta,
    ta_c, ita, sta) or "r" (tr, tr_c, itr, str); medians over runs, max over all of them."""
    med = statistics.median
    t, tc, it, st = f"t{key}", f"t{key}_c", f"it{key}", f"st{key}"
    return dict(median=med([np.median(r[t]) for r in runs]),
                median_c=med([np.median(r[tc]) for r in runs]),
                p95=med([_p95(r[t]) for r in runs]),
                max=max(float(np.max(r[t])) for r in runs),
                first=med([float(r[t][0]) for r in runs]),
                max_warm=max(float(np.max(r[t][1:])) for r in runs),
                iters=med([float(np.median(r[it])) for r in runs]),
                iters_first=med([float(r[it][0]) for r in runs]),
                non_ok=int(sum(int(np.sum(r[st] > 1)) for r in runs)))


def _agreement(du) -> dict:
    """Steps whose max |Δu₀| (du: one array per run) is within AGREE_TOL, of how many, and the
    largest |Δu₀|."""
    return dict(agree=int(sum(int(np.sum(d <= AGREE_TOL)) for d in du)),
                total=int(sum(d.size for d in du)), max_du=max(float(np.max(d)) for d in du))


def summarize(res: dict) -> dict:
    """Medians over repetitions of per-run statistics; max over all runs for 'max'."""
    runs = res["runs"]
    med = statistics.median
    out = {"steps": res["steps"], "reps": len(runs)}
    out["a"] = _compiled(runs, "a")
    for key in res["keys"]:
        t = f"t_{key}"
        du = [np.max(np.abs(r["ua"] - r[f"u_{key}"]), axis=1) for r in runs]
        dv = [np.abs(r["va"] - r[f"v_{key}"]) / np.maximum(np.abs(r["va"]), 1e-300) for r in runs]
        out[key] = dict(
            median=med([np.median(r[t]) for r in runs]),
            p95=med([_p95(r[t]) for r in runs]),
            max=max(float(np.max(r[t])) for r in runs),
            first=med([float(r[t][0]) for r in runs]),
            iters=med([float(np.median(r[f"it_{key}"])) for r in runs]),
            iters_first=med([float(r[f"it_{key}"][0]) for r in runs]),
            non_ok=int(sum(int(np.sum(r[f"st_{key}"] > 1)) for r in runs)),
            ratio_of_medians=med([np.median(r[t]) / np.median(r["ta"]) for r in runs]),
            median_of_ratios=med([float(np.median(r[t] / r["ta"])) for r in runs]),
            ratio_of_medians_c=med([np.median(r[t]) / np.median(r["ta_c"]) for r in runs]),
            **_agreement(du),
            max_rel_dvalue=max(float(np.max(d)) for d in dv),
            same_iters=int(sum(int(np.sum(r["ita"] == r[f"it_{key}"])) for r in runs)),
            disagree=[dict(rep=i, step=int(k), du=float(du[i][k]), value_a=float(r["va"][k]),
                           value_ref=float(r[f"v_{key}"][k]), it_a=int(r["ita"][k]),
                           it_ref=int(r[f"it_{key}"][k]), st_a=int(r["sta"][k]),
                           st_ref=int(r[f"st_{key}"][k]))
                      for i, r in enumerate(runs) for k in np.flatnonzero(du[i] > AGREE_TOL)],
            disagree_above_1e10=int(sum(int(np.sum((du[i] > AGREE_TOL) & (r["va"] > 1e-10)))
                                        for i, r in enumerate(runs))),
            max_du_above_1e10=max(float(np.max(du[i][r["va"] > 1e-10], initial=0.0))
                                  for i, r in enumerate(runs)),
            max_rel_dvalue_above_1e10=max(float(np.max(dv[i][r["va"] > 1e-10], initial=0.0))
                                          for i, r in enumerate(runs)),
            first_disagree=min((int(np.flatnonzero(d > AGREE_TOL)[0]) for d in du
                                if np.any(d > AGREE_TOL)), default=None),
        )
    if res.get("shipped"):
        # (r) on the same states: its times, and the ratios of the references' medians to its
        du = [np.max(np.abs(r["ua"] - r["ur"]), axis=1) for r in runs]
        out["r"] = dict(_compiled(runs, "r"), **_agreement(du),
                        ratio_a=med([np.median(r["ta"]) / np.median(r["tr"]) for r in runs]))
        for key in res["keys"]:
            out["r"][f"ratio_{key}"] = med([np.median(r[f"t_{key}"]) / np.median(r["tr"])
                                            for r in runs])
    if "b" in res["keys"] and "c" in res["keys"]:
        # the two CasADi variants share Ipopt 3.14: how well do they agree with each other?
        out["b_vs_c"] = _agreement([np.max(np.abs(r["u_b"] - r["u_c"]), axis=1) for r in runs])
    return out
