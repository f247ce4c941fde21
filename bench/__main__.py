"""Benchmarks (run with ``make bench`` or ``python -m bench``); never part of the tests.

Runs, in this order, and writes bench/RESULTS.md (raw numbers: out/bench/results.json),
the tables only: the hand-written analysis is in bench/closed_loop/README.md and the other
topic folders' pages, which no bench script writes (bench/README.md lists every file):
  1. derive + generate + `make` per vehicle, generated C size (car at H = 20 and H = 200)
  2. the four closed-loop scenarios, compiled controller (ipopt backend) vs CasADi-Python
     (the same NLP, algorithm and options), interleaved, and the shipped riccati controller
     on the same states
  3. peak memory of the compiled closed loop (C demo binary; Python + cffi), shipped backend
  4. profile of the compiled controller, ipopt backend (Ipopt timing statistics, perf by
     shared object)
  5. the firmware under qemu; 6. the yard (issue 21)

``python -m bench --quick`` does one repetition and skips the profile (smoke run).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import casadi
import numpy as np

from .closed_loop import build as B
from .closed_loop import interleaved as CL
from .closed_loop import profile as P
from .closed_loop.derivation import time_derivations
from .firmware import qemu as FW
from .roa import run as ROA

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "bench"
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"

YARD_VEHICLES = ("car", "unicycle", "one_trailer", "offaxle", "two_trailers")
YARD_SAMPLES = 40
YARD_MARGIN = 0.25     # the hitch rows' margin (bench/roa/acceptance.md)

SCENARIOS = (  # name, x0, duration [s]  (dt = 0.25 from the YAML)
    ("kinematic_car", (0.0, 0.2, 0.0, 0.0), 15.0),
    ("one_trailer", (0.0, 0.3, 0.0, 0.0), 20.0),
    ("two_trailers", (-0.4, 0.2, 0.0, 0.0, 0.0), 15.0),
    ("unicycle", (0.0, 0.0, 0.0), 15.0),
)


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()
    ipopt = subprocess.run(["pkg-config", "--modversion", "ipopt"], capture_output=True,
                           text=True).stdout.strip()
    return dict(nproc=os.cpu_count(), cpu=cpu, load=load, python=platform.python_version(),
                casadi=casadi.__version__, ipopt_runtime=ipopt or "?",
                kernel=platform.release())


def log(*a):
    print(*a, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench")
    ap.add_argument("--quick", action="store_true", help="1 repetition, no profile")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--only", default=None, help="comma-separated scenario names")
    ap.add_argument("--no-write", action="store_true", help="do not write bench/RESULTS.md")
    ap.add_argument("--render", action="store_true",
                    help="only re-render bench/RESULTS.md from out/bench/results.json")
    ap.add_argument("--results", type=Path, default=None, metavar="JSON",
                    help="with --render: the raw numbers to render (default out/bench/results.json)")
    ap.add_argument("--out", type=Path, default=RESULTS, metavar="MD",
                    help="the generated tables (default bench/RESULTS.md)")
    ap.add_argument("--no-yard", action="store_true",
                    help="skip issue 21's yard (40 starts per vehicle at the shipped deadline, "
                         "about 8 min)")
    a = ap.parse_args(argv)
    if a.render:
        src = a.results or OUT / "results.json"
        if not src.is_file():
            log(f"error: --render needs the raw numbers of a run: {src} does not exist")
            return 2
        r = json.loads(src.read_text())
        r["size"] = {int(k): v for k, v in r["size"].items()}
        a.out.write_text(render(r, r.get("argv", [])), encoding="utf-8")
        log(f"wrote {a.out}")
        return 0
    reps = 1 if a.quick else a.reps
    if Path("ipopt.opt").exists():
        log("error: ./ipopt.opt exists; both Ipopts would read it and the comparison is void")
        return 2
    t_start = time.perf_counter()
    mach = machine()
    log(f"machine: {mach['nproc']} x {mach['cpu']}, load {mach['load']}")
    OUT.mkdir(parents=True, exist_ok=True)
    scen = [s for s in SCENARIOS if a.only is None or s[0] in a.only.split(",")]
    results: dict = {"machine": mach, "reps": reps,
                     "date": f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}",
                     "argv": list(argv if argv is not None else sys.argv[1:])}

    # 1. pipeline timings and code size ------------------------------------------------
    log("== derive / generate / make")
    deriv = time_derivations(repeats=1 if a.quick else 3)
    built, pipe = {}, {}
    for name, _, _ in scen:
        f = B.pipeline_fresh(name, OUT / name)
        spec = B.bench_spec(name)
        # (a) of the closed loops: the ipopt backend, whose algorithm and options the CasADi
        # reference mirrors; (r): the shipped controller just built (the examples' backend)
        ip = B.build(name, OUT / f"{name}_ipopt", backend="ipopt")
        built[name] = dict(spec=ip["spec"], cost=ip["cost"], outdir=ip["outdir"], shipped=OUT / name)
        pipe[name] = dict(H=spec.mpc.horizon, derive_s=f["derive_s"], derive_med3_s=deriv[name],
                          generate_s=f["generate_s"], import_s=f["import_s"], make_s=f["make_s"],
                          c_bytes=f["c_bytes"])
        log(f"  {name}: derive {f['derive_s']:.2f} s, generate {f['generate_s']:.2f} s "
            f"(fresh process; imports {f['import_s']:.2f} s), make {f['make_s']:.2f} s, "
            f"{f['c_bytes']} B of .c/.h")
    size = {}
    for H in (20, 200):
        b = B.build("kinematic_car", OUT / f"kinematic_car_H{H}", horizon=H)
        size[H] = dict(c_bytes=b["c_bytes"], make_s=b["make_s"], generate_s=b["generate_s"])
        log(f"  kinematic_car H={H}: {b['c_bytes']} B, make {b['make_s']:.2f} s")
    results["pipeline"], results["size"] = pipe, size

    # 2. closed loops ----------------------------------------------------------------
    log("== closed loops (a) compiled/cffi, ipopt backend vs (b) CasADi MX vs (c) CasADi SX "
        "(expand); (r) the shipped riccati controller on the same states")
    summ = {}
    for name, x0, dur in scen:
        log(f"  {name} x0={x0} {dur} s")
        res = CL.run_scenario(built[name], x0, dur, reps=reps, log=log)
        s = CL.summarize(res)
        s["setup_s"] = res["setup_s"]
        s["x_final"] = [float(v) for v in res["runs"][0]["x_final"]]
        summ[name] = s
    results["closed_loop"] = summ

    # 3. memory ---------------------------------------------------------------------
    log("== peak memory")
    mem = {}
    for name, x0, dur in scen:
        steps = int(round(dur / 0.25))
        d = B.peak_rss_demo(built[name]["shipped"], name, x0, steps + 1)
        p = B.peak_rss_python(built[name]["shipped"], x0, steps)
        mem[name] = dict(demo_kib=d["maxrss_kib"], py_base_kib=p["base_kib"], py_peak_kib=p["peak_kib"])
        log(f"  {name}: demo {d['maxrss_kib']} KiB; python {p['base_kib']} -> {p['peak_kib']} KiB")
    results["memory"] = mem

    # 4. profile --------------------------------------------------------------------
    prof = {}
    if not a.quick:
        log("== profile (demo binary)")
        for name, x0, dur in scen:
            steps = int(round(dur / 0.25)) + 1
            prof[name] = dict(ipopt=P.ipopt_timing(built[name]["outdir"], name, x0, steps),
                              perf=P.perf_profile(built[name]["outdir"], name, x0, steps))
            log(f"  {name}: {prof[name]['ipopt']['total']}")
    results["profile"] = prof

    # 5. firmware ---------------------------------------------------------------------
    log("== firmware under qemu-system-arm (issue 22)")
    why = FW.missing()
    fw = {"skipped": why} if why else {}
    for name, x0, dur in ([] if why else scen):
        fw[name] = FW.measure(name, x0, dur, OUT)
        log(f"  {name}: max {fw[name]['uncut']['max'] / 1e6:.1f} M, capped "
            f"{fw[name]['capped']['max'] / 1e6:.1f} M, RAM {fw[name]['ram'] / 1024:.0f} KiB")
    if why:
        log(f"  skipped: {why}")
    results["firmware"] = fw

    # 6. the yard (issue 21) -------------------------------------------------------------
    yard = {}
    if not (a.no_yard or a.quick):
        log(f"== the yard: {YARD_SAMPLES} starts per vehicle, seed {ROA.SEED}, 60 s, 0.25 s, "
            f"hitch rows +-{ROA.HITCH} with margin {YARD_MARGIN}")
        shutil.rmtree(OUT / "roa", ignore_errors=True)   # bench.roa.run reuses a built controller

        for v in YARD_VEHICLES:
            t0 = time.perf_counter()
            res = ROA.run(v, OUT / "roa", YARD_SAMPLES, ROA.SEED, 0.25, 1, margin=YARD_MARGIN)
            yard[v] = {k: res[k] for k in ("n", "converged", "hitch_ok", "hitch_ok_1e4",
                                           "worst_violation", "stalled", "non_ok_runs",
                                           "non_ok_steps")}
            yard[v]["max_solve_ms"] = max(res["solve_ms"])
            yard[v]["wall_s"] = time.perf_counter() - t0
            log(f"  {v}: {res['converged']}/{res['n']} converged, worst violation "
                f"{res['worst_violation']:.3g}")
    results["yard"] = yard
    results["bench_wall_s"] = time.perf_counter() - t_start
    log(f"== total benchmark wall time {results['bench_wall_s']:.0f} s")

    (OUT / "results.json").write_text(json.dumps(results, indent=1, default=_json) + "\n")
    if not a.no_write:
        a.out.write_text(render(results, results["argv"]), encoding="utf-8")
        log(f"wrote {a.out}")
    return 0


def _json(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def _ms(v):
    return f"{v * 1e3:.1f}"


# The first line of every file a bench script writes (bench/README.md lists them): the
# analysis of the numbers is hand-written in other files, which no bench script writes.
GENERATED = ("<!-- generated by `{cmd}`: do not edit; the hand-written analysis is in "
             "bench/closed_loop/README.md and the topic folders, bench/README.md lists every file -->")
# the keys of the run's bullet list at the top of RESULTS.md (tests/test_bench_layout.py)
RUN_KEYS = ("date", "command", "machine", "software", "repetitions", "total benchmark wall time",
            "analysis")


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def render(r: dict, argv) -> str:
    """bench/RESULTS.md from the raw numbers: the run's facts, the tables and the targets,
    nothing else (how each table is measured, and what the numbers mean: bench/closed_loop/README.md)."""
    m = r["machine"]
    cmd = "make bench" + (f"   (python -m bench {' '.join(argv)})" if argv else "   (= .venv/bin/python -m bench)")
    L = [GENERATED.format(cmd="make bench"), "", "# Benchmark results (`make bench`)", "",
         f"- date: {r.get('date') or datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} (start of the run)",
         f"- command: `{cmd}` from the repository root",
         f"- machine: `nproc` = {m['nproc']}, CPU `{m['cpu']}` (/proc/cpuinfo), Linux {m['kernel']}; "
         f"load average at start {m['load'][0]:.2f} / {m['load'][1]:.2f} / {m['load'][2]:.2f}",
         f"- software: Python {m['python']}, CasADi {m['casadi']} (pip wheel: Ipopt 3.14); "
         f"the compiled runtime links Debian's Ipopt {m['ipopt_runtime']}",
         f"- repetitions: {r['reps']} closed loops per scenario",
         f"- total benchmark wall time: {r['bench_wall_s']:.0f} s",
         "- analysis: bench/closed_loop/README.md (how each table is measured, the findings), "
         "bench/firmware/, bench/roa/; bench/README.md lists every file", ""]

    L += ["## 1. Compiled controller, ipopt backend (a), vs CasADi-Python (b, c), same NLP, same closed loop", ""]
    L += ["| scenario | steps×reps | (a) median / p95 / max [ms] | (a) C solve_ms median | (a) first solve [ms] | (a) max warm [ms] | (a) median it (first) | "
          "(b) MX median / p95 / max [ms] | (b) median it | (b)/(a) ratio of medians | (b)/(a) median of ratios | "
          "(c) SX median / p95 / max [ms] | (c)/(a) ratio of medians | (c)/(a) median of ratios |", "|" + "---|" * 14]
    for name, s in r["closed_loop"].items():
        a, b = s["a"], s["b"]
        c = s.get("c")
        row = [name, f"{s['steps']}×{s['reps']}",
               f"{_ms(a['median'])} / {_ms(a['p95'])} / {_ms(a['max'])}", _ms(a["median_c"]),
               _ms(a["first"]), _ms(a["max_warm"]), f"{a['iters']:g} ({a['iters_first']:g})",
               f"{_ms(b['median'])} / {_ms(b['p95'])} / {_ms(b['max'])}", f"{b['iters']:g} ({b['iters_first']:g})",
               f"{b['ratio_of_medians']:.2f}", f"{b['median_of_ratios']:.2f}"]
        row += ([f"{_ms(c['median'])} / {_ms(c['p95'])} / {_ms(c['max'])}", f"{c['ratio_of_medians']:.2f}",
                 f"{c['median_of_ratios']:.2f}"] if c else ["–"] * 3)
        L.append(_row(row))
    L += ["", "### Do both reach the same solution?  (max |Δu₀| ≤ 1e-6 per step)", "",
          "| scenario | ref | steps agreeing | max \\|Δu₀\\| | max rel. Δ value | steps with value > 1e-10: # disagreeing, max \\|Δu₀\\|, max rel. Δ value | same iteration count | non-ok steps (a) / ref | verdict |",
          "|---|---|---|---|---|---|---|---|---|"]
    for name, s in r["closed_loop"].items():
        for key in ("b", "c"):
            if key not in s:
                continue
            d = s[key]
            ok = d["agree"] == d["total"]
            L.append(f"| {name} | ({key}) | {d['agree']}/{d['total']} | {d['max_du']:.1e} | "
                     f"{d['max_rel_dvalue']:.1e} | {d['disagree_above_1e10']}, {d['max_du_above_1e10']:.1e}, "
                     f"{d['max_rel_dvalue_above_1e10']:.1e} | {d['same_iters']}/{d['total']} | "
                     f"{s['a']['non_ok']} / {d['non_ok']} | "
                     f"{'valid' if ok else 'VOID for the disagreeing steps'} |")
    shp = [(n, s["r"]) for n, s in r["closed_loop"].items() if "r" in s]
    if shp:
        L += ["", "### (r) the shipped controller (riccati backend) on the same states", "",
              "| scenario | (r) median / p95 / max [ms] | (r) C solve_ms median | (r) first solve [ms] | (r) max warm [ms] | (r) median it (first) | non-ok steps (r) | (a)/(r) ratio of medians | (b)/(r) ratio of medians | (c)/(r) ratio of medians | steps where (r) agrees with (a) (\\|Δu₀\\| ≤ 1e-6) | max \\|Δu₀\\| |",
              "|" + "---|" * 12]
        for n, d in shp:
            L.append(_row([n, f"{_ms(d['median'])} / {_ms(d['p95'])} / {_ms(d['max'])}",
                           _ms(d["median_c"]), _ms(d["first"]), _ms(d["max_warm"]),
                           f"{d['iters']:g} ({d['iters_first']:g})", d["non_ok"],
                           f"{d['ratio_a']:.2f}", f"{d['ratio_b']:.2f}",
                           f"{d['ratio_c']:.2f}" if "ratio_c" in d else "–",
                           f"{d['agree']}/{d['total']}", f"{d['max_du']:.1e}"]))
    bc = [(n, s["b_vs_c"]) for n, s in r["closed_loop"].items() if "b_vs_c" in s]
    if bc:
        L += ["", "### (b) vs (c): both Ipopt 3.14, MX vs SX derivatives", "",
              "| scenario | steps agreeing | max \\|Δu₀\\| |", "|---|---|---|"]
        L += [_row([n, f"{d['agree']}/{d['total']}", f"{d['max_du']:.1e}"]) for n, d in bc]
    dis = [(n, k, s[k]) for n, s in r["closed_loop"].items() for k in ("b", "c") if k in s and s[k]["disagree"]]
    if dis:
        L += ["", "### Disagreeing steps (first repetition, at most 10 per scenario)", "",
              "| scenario | ref | first disagreement | step | \\|Δu₀\\| | value (a) | value ref | iterations (a) / ref | status (a) / ref |",
              "|---|---|---|---|---|---|---|---|---|"]
        for n, k, d in dis:
            for x in [x for x in d["disagree"] if x["rep"] == 0][:10]:
                L.append(_row([n, f"({k})", d["first_disagree"], x["step"], f"{x['du']:.1e}",
                               f"{x['value_a']:.3e}", f"{x['value_ref']:.3e}", f"{x['it_a']} / {x['it_ref']}",
                               f"{x['st_a']} / {x['st_ref']}"]))
    L += ["", "## 2. Pipeline: derive + generate + make, generated C size", "",
          "| vehicle | H | derive [s] fresh process (in-process median of 3, warm SymPy caches) | generate [s] | derive + generate [s] | package imports [s] (excluded) | `make -C` (serial) [s] | .c/.h bytes |",
          "|---|---|---|---|---|---|---|---|"]
    for name, p in r["pipeline"].items():
        L.append(f"| {name} | {p['H']} | {p['derive_s']:.2f} ({p['derive_med3_s']:.2f}) | {p['generate_s']:.2f} | "
                 f"{p['derive_s'] + p['generate_s']:.2f} | {p['import_s']:.2f} | {p['make_s']:.2f} | {p['c_bytes']} |")
    s20, s200 = r["size"][20], r["size"][200]
    L += ["", "### Generated C size against the horizon (kinematic_car)", "",
          "| H | .c/.h bytes | change against H = 20 | `make -C` [s] |", "|---|---|---|---|",
          _row([20, s20["c_bytes"], "", f"{s20['make_s']:.2f}"]),
          _row([200, s200["c_bytes"], f"{100 * (s200['c_bytes'] / s20['c_bytes'] - 1):+.3f} %",
                f"{s200['make_s']:.2f}"]), ""]
    L += ["## 3. Peak memory of the compiled closed loop (the shipped controller)", "",
          "| scenario | C demo binary max RSS (GNU time %M) | Python + cffi child: VmHWM after imports → after the loop |",
          "|---|---|---|"]
    for name, mm in r["memory"].items():
        L.append(f"| {name} | {mm['demo_kib'] / 1024:.1f} MiB | {mm['py_base_kib'] / 1024:.1f} → {mm['py_peak_kib'] / 1024:.1f} MiB |")
    L += [""]
    if r.get("profile"):
        L += ["## 4. Profile of the compiled controller (ipopt backend, demo binary, whole closed loop)", "",
              "| scenario | solves | iterations (first solve) | f / g / H evals | Ipopt total CPU [s] | search direction (KKT factor + solve) | back-solves | line search | NLP function evals | "
              "perf: MUMPS | BLAS/LAPACK | Ipopt | libc+kernel | generated fns + libm |",
              "|" + "---|" * 14]
        for name, pr in r["profile"].items():
            t = pr["ipopt"]["total"]
            f1 = pr["ipopt"]["first"]
            pf = pr["perf"] or {}
            perf = " | ".join(f"{pf.get(k, float('nan')):.0f} %" for k in
                              ("MUMPS (+gfortran)", "BLAS/LAPACK", "Ipopt", "libc + kernel",
                               "generated functions + libm"))
            if "OverallAlgorithm" not in t:
                # Ipopt's timing statistics came through ./ipopt.opt, which the runtime ignores
                # (bench/closed_loop/README.md); the perf samples remain
                L.append(f"| {name} | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | " + perf + " |")
                continue
            tot = t["OverallAlgorithm"] or 1e-300
            pct = lambda k: f"{t[k]:.2f} ({100 * t[k] / tot:.0f} %)"  # noqa: E731
            L.append(f"| {name} | {pr['ipopt']['solves']} | {t['iterations']} ({f1.get('iterations', 0)}) | "
                     f"{t['f_evals']} / {t['g_evals']} / {t['h_evals']} | {tot:.2f} | {pct('ComputeSearchDirection')} | "
                     f"{pct('LinearSystemBackSolve')} | {pct('ComputeAcceptableTrialPoint')} | {pct('Function Evaluations')} | "
                     + perf + " |")
        L += [""]
    if r.get("firmware"):
        L += FW.render(r["firmware"])
    if r.get("yard"):
        L += ["## 6. From anywhere in the yard (issue 21)", "",
              f"| vehicle ({YARD_SAMPLES} starts, hitch rows ±{ROA.HITCH} with margin {YARD_MARGIN}) | converged | hitch ≤ 1.4 throughout | hitch ≤ 1.4 + 1e-4 | worst violation (rad) | "
              "stalled runs | runs (steps) not ok | max solve ms | wall s |",
              "|---|---|---|---|---|---|---|---|---|"]
        for v, y in r["yard"].items():
            n = y["n"]
            h = "—" if y["hitch_ok"] is None else f"{y['hitch_ok']}/{n}"
            h4 = "—" if y["hitch_ok_1e4"] is None else f"{y['hitch_ok_1e4']}/{n}"
            worst = "—" if y["hitch_ok"] is None else f"{y['worst_violation']:.3g}"
            L.append(f"| {v} | {y['converged']}/{n} | {h} | {h4} | {worst} | "
                     f"{y['stalled']} | {y['non_ok_runs']} ({y['non_ok_steps']}) | "
                     f"{y['max_solve_ms']:.0f} | {y['wall_s']:.0f} |")
        L += [""]
    L += ["## Targets", ""]
    L += _targets(r)
    return "\n".join(L) + "\n"


def _targets(r) -> list:
    cl = r["closed_loop"]
    out = ["| target | result | met? |", "|---|---|---|"]
    rb = {n: s["b"]["ratio_of_medians"] for n, s in cl.items()}
    rc = {n: s["c"]["ratio_of_medians"] for n, s in cl.items() if "c" in s}
    out.append("| median step ≥ 5× faster than CasADi-Python (goal 10×): (a) ipopt backend vs (b) MX | "
               + ", ".join(f"{n} {v:.1f}×" for n, v in rb.items()) + f" | {'yes' if min(rb.values()) >= 5 else 'no'} |")
    if rc:
        out.append("| same, (a) vs (c) SX/expand | " + ", ".join(f"{n} {v:.1f}×" for n, v in rc.items())
                   + f" | {'yes' if min(rc.values()) >= 5 else 'no'} |")
    rr = {n: s["r"] for n, s in cl.items() if "r" in s}
    for key, what in (("b", "MX"), ("c", "SX/expand")):
        v = {n: d[f"ratio_{key}"] for n, d in rr.items() if f"ratio_{key}" in d}
        if v:
            out.append(f"| same, (r) the shipped riccati controller vs ({key}) {what} (another algorithm) | "
                       + ", ".join(f"{n} {x:.1f}×" for n, x in v.items())
                       + f" | {'yes' if min(v.values()) >= 5 else 'no'} |")
    ship = {n: s.get("r", s["a"]) for n, s in cl.items()}
    mx = {n: d["max"] for n, d in ship.items()}
    mw = {n: d["max_warm"] for n, d in ship.items()}
    out.append("| every step ≤ 250 ms (goal ≤ 25 ms), the shipped controller | max incl. first solve: "
               + ", ".join(f"{n} {_ms(v)} ms" for n, v in mx.items()) + "; max excluding the first (cold) solve: "
               + ", ".join(f"{n} {_ms(v)} ms" for n, v in mw.items())
               + f" | {'yes' if max(mx.values()) <= 0.25 else 'no'} (goal: {'yes' if max(mx.values()) <= 0.025 else 'no'}) |")
    p = r["pipeline"]
    dg = {n: v["derive_s"] + v["generate_s"] for n, v in p.items()}
    out.append("| derive + generate ≤ 10 s per vehicle | " + ", ".join(f"{n} {v:.1f} s" for n, v in dg.items())
               + f" | {'yes' if max(dg.values()) <= 10 else 'no'} |")
    out.append("| build ≤ 30 s | " + ", ".join(f"{n} {v['make_s']:.1f} s" for n, v in p.items())
               + f" | {'yes' if max(v['make_s'] for v in p.values()) <= 30 else 'no'} |")
    s20, s200 = r["size"][20]["c_bytes"], r["size"][200]["c_bytes"]
    out.append(f"| C size at H = 200 within 10 % of H = 20 | {s200} vs {s20} B ({100 * (s200 / s20 - 1):+.3f} %) | "
               f"{'yes' if abs(s200 / s20 - 1) <= 0.1 else 'no'} |")
    yard = r.get("yard") or {}
    need = {"car": (40, False), "unicycle": (40, False), "one_trailer": (39, True),
            "offaxle": (39, True), "two_trailers": (38, True)}     # issue 21's acceptance
    if yard:
        ok = all(y["converged"] >= need[v][0] and (not need[v][1] or y["hitch_ok"] == y["n"])
                 for v, y in yard.items() if v in need)
        out.append("| the yard: car, unicycle 40/40; one trailer, off-axle ≥ 39/40 and two trailers "
                   "≥ 38/40 with no run past the hitch limit | "
                   + ", ".join(f"{v} {y['converged']}/{y['n']}"
                               + ("" if y["hitch_ok"] is None else f" (hitch {y['hitch_ok']}/{y['n']})")
                               for v, y in yard.items()) + f" | {'yes' if ok else 'no'} |")
    fw = {n: v for n, v in r.get("firmware", {}).items() if n != "skipped"}
    if fw:
        for key, what, limit in (("uncut", "uncut", 75e6), ("capped", f"`--max-iter {FW.WARM_CAP}`", 75e6),
                                 ("budget", "the per-step budgets of bench/firmware/qemu.py", FW.STEP_GOAL)):
            mx = {n: v[key]["max"] for n, v in fw.items() if key in v}
            if mx:
                out.append(f"| firmware: every step ≤ {limit / 1e6:g} M instructions ({what}) | "
                           + ", ".join(f"{n} {v / 1e6:.1f} M" for n, v in mx.items())
                           + f" | {'yes' if max(mx.values()) <= limit else 'no'} |")
    return out


if __name__ == "__main__":
    raise SystemExit(main())
