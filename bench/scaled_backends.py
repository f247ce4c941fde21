"""Scaled OCP before/after, and the Riccati backend against the Ipopt backend.

    .venv/bin/python -m bench.scaled_backends        (from the repository root)

Section 1 -- iterations per step against the homogeneous norm of the state, before and
after the scale-invariant OCP (issue 10).  "Before" is commit b82d81b (the unscaled NLP),
checked out as a temporary git worktree outside the repository and run in a child
process with cwd and PYTHONPATH set to it (its own examples/, c_runtime/, templates/);
"after" is the repository's HEAD, checked out and run the same way (so uncommitted work
in the repository never enters the numbers).  Every step's state is sent back and its
homogeneous norm rho(x) = max_i |z_i(x)|^(1/r_i) is computed from HEAD's design
(privileged z, weights r), the same norm for both.  Plus the dilation check on
Brockett's integrator (tests/fixtures/brockett.yaml, cold solves from delta_lambda(x0)).

Section 2 -- Riccati vs Ipopt backend (issue 11), interleaved on the same states (HEAD's
worktree, run alone after section 1): the closed loop is driven by the riccati
controller; at every state it visits a separate ipopt-backend controller (own warm
start) and the CasADi-Python FATROP anchor on the same scaled NLP (bench/fatrop_anchor.py)
solve the same state.  The order of the three calls rotates step by step so that machine
load hits all alike.  Times are the runtime's own solve_ms (FATROP: wall clock around the
nlpsol call).  Also ldd of the riccati demo and `size` of lib<name>.a for both builds.

The sections are written into bench/RESULTS.md (at the top, between markers; the rest of
the file is kept).  max_time = 10 s everywhere, so the deadline never truncates a solve.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OLD_COMMIT = "b82d81b"
MAX_TIME = 10.0
BROCKETT = ROOT / "tests" / "fixtures" / "brockett.yaml"
LAMBDAS = (1.0, 1e-2, 1e-4, 1e-6)

# (name, x0, duration section 1, duration section 2)
SCENARIOS = [
    ("kinematic_car", (0, 0.2, 0, 0), 30.0, 15.0),
    ("one_trailer", (0, 0.3, 0, 0), 40.0, 20.0),
    ("two_trailers", (-0.4, 0.2, 0, 0, 0), 30.0, 15.0),
    ("unicycle", (0, 0, 0), 15.0, 15.0),
]
BEGIN = "<!-- scaled_backends: begin (bench/scaled_backends.py writes this part) -->"
END = "<!-- scaled_backends: end -->"


def clean_env(extra: dict | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    env.update(extra or {})
    return env


# ---------------------------------------------------------------- child (old and new tree)
# Only the API both versions share: load_spec, derive, generate, Controller(solve,
# plant_step).  Run with cwd = tree and PYTHONPATH = tree.
_CHILD = textwrap.dedent(r'''
    import dataclasses, json, os, subprocess, sys
    from pathlib import Path
    import numpy as np
    import nhmpc_codegen
    from nhmpc_codegen.emit.codegen import generate
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec

    jobs = json.loads(sys.argv[1]); workdir = Path(sys.argv[2]); MAX_TIME = float(sys.argv[3])
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}

    def make(path, out):
        spec = load_spec(path)
        # section 1 compares the NLPs on the ipopt backend (the default before riccati became it)
        kw = {"backend": "ipopt"} if any(f.name == "backend" for f in dataclasses.fields(spec.solver)) else {}
        spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=MAX_TIME, **kw))
        generate(spec, derive(spec).cost, out)
        r = subprocess.run(["make", "-j2"], cwd=out, capture_output=True, text=True, env=env)
        if r.returncode:
            raise RuntimeError(r.stdout + r.stderr)
        return out

    def norm(job):
        import sympy as sp
        spec = load_spec(job["spec"])
        des = derive(spec)
        zf = sp.lambdify(spec.state_symbols, list(des.privileged.z), "math")
        r = [float(v) for v in des.nilpotent.r]
        rho = lambda x: max(abs(float(zi)) ** (1.0 / ri) for zi, ri in zip(zf(*x), r))
        return {"r": r, "states": [str(v) for v in spec.state_symbols],
                "rho": {k: [rho(x) for x in xs] for k, xs in job["x"].items()}}

    def interleaved(job):
        outs = {}
        for b in ("riccati", "ipopt"):
            spec = load_spec(job["spec"])
            spec = dataclasses.replace(spec, solver=dataclasses.replace(
                spec.solver, max_time=MAX_TIME, backend=b))
            out = workdir / (job["tag"] + "_" + b)
            generate(spec, derive(spec).cost, out)
            r = subprocess.run(["make", "-j2"], cwd=out, capture_output=True, text=True, env=env)
            if r.returncode:
                raise RuntimeError(r.stdout + r.stderr)
            outs[b] = out
        anchor = None
        if job.get("anchor"):      # bench/fatrop_anchor.py over this tree's stage functions
            sys.path.insert(0, job["anchor"])
            from fatrop_anchor import FatropAnchor
            from nhmpc_codegen.emit.ocp import stage_functions
            spec = load_spec(job["spec"])
            anchor = FatropAnchor(spec, derive(spec).cost, stage_functions)
        rec = {b: {"ms": [], "it": [], "st": [], "u": []} for b in list(outs) + (["fatrop"] if anchor else [])}
        with Controller(outs["riccati"], max_time=MAX_TIME) as cr, \
                Controller(outs["ipopt"], max_time=MAX_TIME) as ci:
            calls = [("riccati", cr), ("ipopt", ci)] + ([("fatrop", anchor)] if anchor else [])
            x = np.asarray(job["x0"], float)
            steps = int(round(job["duration"] / cr.dt))
            for k in range(steps + 1):
                j = k % len(calls)
                for b, c in calls[j:] + calls[:j]:       # rotate which solver goes first
                    if b == "fatrop":
                        u, info = c.solve(x)
                        ms, it, stc = info["t"] * 1e3, info["iterations"], info["status"]
                    else:
                        u, st = c.solve(x)
                        ms, it, stc = st.solve_ms, st.iterations, st.status
                    if b == "riccati":
                        ur = u
                    rec[b]["ms"].append(ms); rec[b]["it"].append(it)
                    rec[b]["st"].append(stc); rec[b]["u"].append(np.asarray(u, float).tolist())
                if k < steps:
                    x = cr.plant_step(x, ur)
            rec["dev"] = (x - np.asarray(cr.setpoint, float)).tolist()
        rec["outdirs"] = {b: str(o) for b, o in outs.items()}
        return rec

    res = {"package": nhmpc_codegen.__file__, "jobs": []}
    for job in jobs:
        if job["kind"] == "norm":
            rec = norm(job)
        elif job["kind"] == "interleaved":
            rec = interleaved(job)
        else:
            out = make(job["spec"], workdir / job["tag"])
        if job["kind"] in ("norm", "interleaved"):
            pass
        elif job["kind"] == "loop":
            rec = {k: [] for k in ("x", "it", "st", "ms", "value")}
            with Controller(out, max_time=MAX_TIME) as c:
                x = np.asarray(job["x0"], float)
                steps = int(round(job["duration"] / c.dt))
                for k in range(steps + 1):
                    u, st = c.solve(x)
                    rec["x"].append(x.tolist()); rec["it"].append(st.iterations)
                    rec["st"].append(st.status); rec["ms"].append(st.solve_ms)
                    rec["value"].append(st.value)
                    if k < steps:
                        x = c.plant_step(x, u)
                rec["setpoint"] = np.asarray(c.setpoint, float).tolist()
        else:   # dilation: cold solves (a fresh controller each) from delta_lambda(x0)
            rec = {"u": [], "it": [], "st": []}
            x0 = np.asarray(job["x0"], float)
            for lam in job["lambdas"]:
                with Controller(out, max_time=MAX_TIME) as c:
                    u, st = c.solve(x0 * np.array([lam, lam, lam ** 2]))
                rec["u"].append((u / lam).tolist()); rec["it"].append(st.iterations)
                rec["st"].append(st.status)
        rec["tag"] = job["tag"]
        res["jobs"].append(rec)
        print("done", job["tag"], file=sys.stderr, flush=True)
    json.dump(res, open(workdir / "result.json", "w"))
''')


def section1_jobs(tree: Path) -> list:
    jobs = [dict(kind="loop", tag=n, spec=str(tree / "examples" / f"{n}.yaml"), x0=list(x0),
                 duration=d1) for n, x0, d1, _ in SCENARIOS]
    jobs.append(dict(kind="dilation", tag="brockett", spec=str(BROCKETT), x0=[0.3, -0.2, 0.25],
                     lambdas=list(LAMBDAS)))
    return jobs


def start_child(tree: Path, workdir: Path, jobs: list) -> subprocess.Popen:
    workdir.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen([sys.executable, "-c", _CHILD, json.dumps(jobs),
                             str(workdir), repr(MAX_TIME)], cwd=str(tree),
                            env=clean_env({"PYTHONPATH": str(tree)}),
                            stdout=open(workdir / "stdout", "w"), stderr=open(workdir / "stderr", "w"))


def finish_child(p: subprocess.Popen, workdir: Path, tree: Path) -> dict:
    rc = p.wait()
    if rc != 0:
        raise RuntimeError(f"child in {tree} failed:\n{(workdir / 'stderr').read_text()}")
    res = json.loads((workdir / "result.json").read_text())
    if not res["package"].startswith(str(tree)):
        raise RuntimeError(f"child imported {res['package']}, not the code of {tree}")
    return {j["tag"]: j for j in res["jobs"]}


# ---------------------------------------------------------------- homogeneous norm
def decade(rho: float) -> int:
    """k with 10^k < rho <= 10^(k+1) (the bin '1e(k+1)..1ek')."""
    if rho <= 0:
        return -400
    return int(math.ceil(math.log10(rho))) - 1


def fmt_dec(k: int) -> str:
    return f"1e{k + 1}..1e{k}" if k > -400 else "0"


def bins_of(rec: dict, rhos: list) -> dict:
    out = {}
    for rho, it, st in zip(rhos, rec["it"], rec["st"]):
        out.setdefault(decade(rho), []).append((it, st))
    return out


def tool(cmd) -> str:
    r = subprocess.run(cmd, capture_output=True, text=True)
    return (r.stdout + r.stderr).strip()


def size_totals(lib: Path):
    """text/data/bss summed over the members of a static library (`size`)."""
    txt = tool(["size", str(lib)])
    t = d = b = 0
    for line in txt.splitlines()[1:]:
        f = line.split()
        if len(f) >= 3 and f[0].isdigit():
            t, d, b = t + int(f[0]), d + int(f[1]), b + int(f[2])
    return t, d, b, txt


# ---------------------------------------------------------------- report
def g3(v: float) -> str:
    return f"{v:.2g}" if v != 0 else "0"


def load_avg() -> str:
    return tool(["uptime"]).split("load average:")[-1].strip()


def section1_md(old: dict, new: dict, norms: dict, after: str, load_start: str, load_end: str,
                wall: float) -> list:
    L = ["## Iterations per step against the homogeneous norm of the state, before and after the scaled OCP",
         "",
         f"- date: {time.strftime('%Y-%m-%d')} (`.venv/bin/python -m bench.scaled_backends`); machine: 2 cores, shared with "
         f"other work -- load average (`uptime`) {load_start} at the start, {load_end} when section 2 started; "
         f"before and after ran as two concurrent child processes (iterations do not depend on timing: "
         f"`max_time` = 10 s, no solve came near it). Section 1 wall time {wall:.0f} s.",
         f"- before = commit {OLD_COMMIT} (unscaled NLP, its own examples/: two_trailers had weights "
         "q = (1e-8, 1e-2, 1, 1, 1), r = 1e-9), run from a temporary git worktree with PYTHONPATH set to it; "
         f"after = {after} (scaled privileged coordinates, issue 10; ipopt backend), also from a clean "
         "temporary worktree of that commit, so uncommitted work in the repository does not enter.",
         "- rho = max_i |z_i(x)|^(1/r_i) with z = derive(spec).privileged.z and r = derive(spec).nilpotent.r "
         "of the after commit's design, the same norm for both columns. One row per decade of rho "
         "(bin `1e-1..1e-2` holds 1e-2 < rho <= 1e-1); every solve counts, the first one included; "
         "non-ok = status not 0/1. Plant: the library's RK4 (`plant_step`, 10x substeps).",
         ""]
    for name, x0, d1, _ in SCENARIOS:
        nm = norms[name]
        r, states = nm["r"], nm["states"]
        bo, bn = bins_of(old[name], nm["rho"]["before"]), bins_of(new[name], nm["rho"]["after"])
        L += [f"### {name} from {tuple(x0)}, {d1:g} s (r = {tuple(int(v) for v in r)})", "",
              "| rho bin | steps before / after | median it before | median it after | max it before | max it after | non-ok before | non-ok after |",
              "|---|---|---|---|---|---|---|---|"]
        for k in sorted(set(bo) | set(bn), reverse=True):
            a, b = bo.get(k, []), bn.get(k, [])

            def s(v, f):
                return f(v) if v else "-"
            med = lambda v: f"{np.median([i for i, _ in v]):g}"  # noqa: E731
            mx = lambda v: f"{max(i for i, _ in v)}"  # noqa: E731
            nok = lambda v: f"{sum(1 for _, st in v if st not in (0, 1))}"  # noqa: E731
            L.append(f"| {fmt_dec(k)} | {len(a)} / {len(b)} | {s(a, med)} | {s(b, med)} | {s(a, mx)} | "
                     f"{s(b, mx)} | {s(a, nok)} | {s(b, nok)} |")
        L.append("")
        for tag, rec in (("before", old[name]), ("after", new[name])):
            dev = np.asarray(rec["x"][-1]) - np.asarray(rec["setpoint"])
            sts = [s for s in rec["st"]]
            over = sum(1 for i in rec["it"][1:] if i > 30)
            L.append(f"- final deviation {tag}: " + ", ".join(f"{s} {v:.2e}" for s, v in zip(states, dev))
                     + f"; rho = {nm['rho'][tag][-1]:.2e}; total iterations {sum(rec['it'])}; "
                     f"steps after the first with > 30 iterations: {over}; "
                     f"non-ok steps {sum(1 for s in sts if s not in (0, 1))} "
                     f"(statuses {sorted(set(sts))}); sum solve_ms {sum(rec['ms']) / 1e3:.1f} s")
        L.append("")
    L += ["### Brockett integrator: cold solves from delta_lambda(x0), x0 = (0.3, -0.2, 0.25)", "",
          "delta_lambda = (lam, lam, lam^2); tests/fixtures/brockett.yaml (the old tree has no fixture; the same "
          "absolute file is used for both). Relative deviation of u/lam from lam = 1: max_j |u_j/lam - u_j(1)| / |u(1)|.",
          "",
          "| lam | it before | it after | status before / after | u/lam before | u/lam after | rel. dev. before | rel. dev. after |",
          "|---|---|---|---|---|---|---|---|"]
    ob, nb = old["brockett"], new["brockett"]
    u0o, u0n = np.asarray(ob["u"][0]), np.asarray(nb["u"][0])
    for i, lam in enumerate(LAMBDAS):
        uo, un = np.asarray(ob["u"][i]), np.asarray(nb["u"][i])
        ro = np.max(np.abs(uo - u0o)) / np.linalg.norm(u0o)
        rn = np.max(np.abs(un - u0n)) / np.linalg.norm(u0n)
        L.append(f"| {lam:g} | {ob['it'][i]} | {nb['it'][i]} | {ob['st'][i]} / {nb['st'][i]} | "
                 f"({uo[0]:.9f}, {uo[1]:.9f}) | ({un[0]:.9f}, {un[1]:.9f}) | {g3(ro)} | {g3(rn)} |")
    L.append("")
    return L


def pct(v, q):
    return float(np.percentile(v, q))


def section2_md(res: dict, art: dict, new: dict, norms: dict, load: str, load_end: str,
                wall: float) -> list:
    L = ["## Riccati vs Ipopt backend, interleaved on the same states", "",
         f"- date: {time.strftime('%Y-%m-%d')}; load average (`uptime`) {load} at the start of this section, {load_end} at its end "
         f"(2 cores, other work running); section wall time {wall:.0f} s.",
         "- the closed loop is driven by the riccati controller (`solver.backend: riccati`); at every state it "
         "visits, a separate ipopt-backend controller (same stage functions, its own warm start) and the "
         "CasADi-Python FATROP anchor (bench/fatrop_anchor.py: the same scaled NLP from the same stage functions, "
         "`nlpsol('fatrop')`, cold guess and shifted, re-dilated warm start as the runtime) solve the same state; "
         "the order of the three calls rotates step by step. Times: the runtime's own `solve_ms` for the two "
         "compiled backends, wall clock around the `nlpsol` call for FATROP. All steps count, the first (cold) "
         "solve included; ms/it = total ms / total iterations; max_time = 10 s. "
         "max |du0| = max over the steps where both are ok/acceptable of |u0 - u0(riccati)|, and on how many of "
         "those steps they agree to 1e-6 (each solver keeps its own warm start, so they may sit in different "
         "local minima).",
         "- the older anchor numbers of issue 11 were measured on the pre-scaling NLP (bench/casadi_ref.py "
         "now solves this scaled NLP with CasADi's Ipopt).",
         "",
         "| scenario | steps | solver | median / p95 / max step [ms] | first solve [ms] | median / max it (first) | ms per it | non-ok | max \\|du0\\| vs riccati |",
         "|---|---|---|---|---|---|---|---|---|"]
    summary, fsum = [], []
    for name, x0, _, d2 in SCENARIOS:
        rec = res[name]
        ur, okr = np.asarray(rec["riccati"]["u"]), np.isin(rec["riccati"]["st"], (0, 1))
        for b in [k for k in ("riccati", "ipopt", "fatrop") if k in rec]:
            ms, it, st = np.asarray(rec[b]["ms"]), np.asarray(rec[b]["it"]), np.asarray(rec[b]["st"])
            both = okr & np.isin(st, (0, 1))
            du = np.max(np.abs(np.asarray(rec[b]["u"]) - ur), axis=1)[both] if b != "riccati" else None
            dus = "-" if du is None else (f"{du.max():.1e}; {int(np.sum(du <= 1e-6))} of {du.size} steps "
                                          "<= 1e-6" if du.size else "-")
            L.append(f"| {name} {d2:g} s | {len(ms)} | {b} | {np.median(ms):.2f} / {pct(ms, 95):.2f} / "
                     f"{ms.max():.2f} | {ms[0]:.2f} | {np.median(it):g} / {it.max()} ({it[0]}) | "
                     f"{ms.sum() / max(it.sum(), 1):.3f} | {int(np.sum((st != 0) & (st != 1)))} | {dus} |")
        mr, mi = np.asarray(rec["riccati"]["ms"]), np.asarray(rec["ipopt"]["ms"])
        summary.append((name, np.median(mi) / np.median(mr), mi.max() / mr.max(), mr.max(),
                        int(np.sum((np.asarray(rec["riccati"]["st"]) > 1)))))
        if "fatrop" in rec:
            mf = np.asarray(rec["fatrop"]["ms"])
            fsum.append(f"{name}: fatrop/riccati median {np.median(mf) / np.median(mr):.1f}x, max "
                        f"{mf.max() / mr.max():.1f}x; ipopt/fatrop median {np.median(mi) / np.median(mf):.2f}x; "
                        f"fatrop non-ok {int(np.sum(np.asarray(rec['fatrop']['st']) > 1))}")
    L += ["", "| scenario | ipopt/riccati: median step | max step | riccati max step [ms] | final deviation of the riccati closed loop | ipopt closed loop at the same time (section 1, after) |",
          "|---|---|---|---|---|---|"]
    for (name, rm, rx, mx, _), (n2, x0, _, d2) in zip(summary, SCENARIOS):
        states = norms[name]["states"]
        dev = res[name]["dev"]
        k = len(res[name]["riccati"]["ms"]) - 1       # same step index in the ipopt-driven loop
        devi = np.asarray(new[name]["x"][k]) - np.asarray(new[name]["setpoint"])
        L.append(f"| {name} | {rm:.1f}x | {rx:.1f}x | {mx:.2f} | "
                 + ", ".join(f"{s} {v:.1e}" for s, v in zip(states, dev)) + " | "
                 + ", ".join(f"{s} {v:.1e}" for s, v in zip(states, devi)) + " |")
    L.append("")
    for name, *_ in SCENARIOS:
        rec = res[name]
        slow = [(k, ms, it) for k, (ms, it) in enumerate(zip(rec["riccati"]["ms"], rec["riccati"]["it"]))
                if ms > 25]
        bad = [(k, st, it) for k, (st, it) in enumerate(zip(rec["ipopt"]["st"], rec["ipopt"]["it"]))
               if st not in (0, 1)]
        over = sum(1 for i in rec["riccati"]["it"][1:] if i > 30)
        L.append(f"- {name}: riccati steps over 25 ms (step: ms, iterations): "
                 + (", ".join(f"{k}: {ms:.1f}, {it}" for k, ms, it in slow) or "none")
                 + f"; riccati steps after the first with > 30 iterations: {over}; ipopt non-ok steps "
                 "(step: status, iterations): " + (", ".join(f"{k}: {st}, {it}" for k, st, it in bad) or "none"))
    if fsum:
        L += ["", "Anchor ratios: " + "; ".join(fsum) + "."]
    tgt_med = all(rm >= 10 for _, rm, _, _, _ in summary)
    tgt_5 = all(rm >= 5 for _, rm, _, _, _ in summary)
    tgt_max = all(mx <= 25 for _, _, _, mx, _ in summary)
    tt = next(s for s in summary if s[0] == "two_trailers")
    L += ["", "### Targets (issue 11, this machine under the load above)", "",
          "| target | result | met? |", "|---|---|---|",
          "| median step >= 10x faster than the ipopt backend (must-have 5x) | "
          + ", ".join(f"{n} {rm:.1f}x" for n, rm, _, _, _ in summary)
          + f" | {'met' if tgt_med else ('not met (5x must-have met)' if tgt_5 else 'not met')} |",
          "| every step, the first included, <= 25 ms | max "
          + ", ".join(f"{n} {mx:.1f} ms" for n, _, _, mx, _ in summary) + f" | {'met' if tgt_max else 'not met'} |",
          f"| two trailers must not fail like the anchor | riccati non-ok steps on two trailers: {tt[4]}"
          + (f" (anchor: {int(np.sum(np.asarray(res['two_trailers']['fatrop']['st']) > 1))})"
             if "fatrop" in res["two_trailers"] else "") + " | "
          f"{'met' if tt[4] == 0 else 'not met'} |", ""]
    L += ["### Riccati demo binary and library sizes (kinematic_car)", "",
          "`ldd kinematic_car_demo` (riccati backend):", "", "```", art["ldd_r"], "```", "",
          f"For comparison the ipopt demo links {art['ldd_i_count']} shared libraries "
          f"(libipopt among them: {'yes' if art['ldd_i_ipopt'] else 'no'}).", "",
          "| build | `size` of libkinematic_car.a: text | data | bss | total |", "|---|---|---|---|---|"]
    for b in ("riccati", "ipopt"):
        t, d, bb = art[f"size_{b}"]
        L.append(f"| {b} | {t} | {d} | {bb} | {t + d + bb} |")
    L += ["", "(summed over the archive's members, x86-64 gcc -O2; the ipopt build's Ipopt itself is a "
          "shared library and not in the archive)", ""]
    return L


def write_results(lines: list) -> None:
    path = ROOT / "bench" / "RESULTS.md"
    text = path.read_text(encoding="utf-8")
    text = re.sub(re.escape(BEGIN) + r".*?" + re.escape(END) + r"\n*", "", text, flags=re.S)
    head, _, rest = text.partition("\n")
    tail = ["---", "", "*Below: the earlier `make bench` run (2026-12-13, before the scaled OCP and the riccati "
            "backend), unchanged.*", ""]
    block = "\n".join([BEGIN, ""] + lines + tail + [END, ""])
    path.write_text(head + "\n\n" + block + "\n" + rest.lstrip("\n"), encoding="utf-8")


def main(argv=None) -> int:
    t_all = time.perf_counter()
    load_start = load_avg()
    print(f"load average at start: {load_start}", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="nh-scaled-"))
    head = tool(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"])
    trees = {"old": Path(tempfile.mkdtemp(prefix="bench-old-")) / "tree",
             "new": Path(tempfile.mkdtemp(prefix="bench-new-")) / "tree"}
    try:
        for key, commit in (("old", OLD_COMMIT), ("new", head)):
            r = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(trees[key]), commit],
                               capture_output=True, text=True)
            if r.returncode:
                raise RuntimeError(r.stderr)
        t1 = time.perf_counter()
        # section 1: before and after concurrently (iteration counts do not depend on timing)
        ps = {k: start_child(trees[k], tmp / k, section1_jobs(trees[k])) for k in trees}
        res1 = {k: finish_child(ps[k], tmp / k, trees[k]) for k in trees}
        old, new = res1["old"], res1["new"]
        wall1 = time.perf_counter() - t1
        print(f"section 1 done in {wall1:.0f} s", flush=True)
        load2 = load_avg()
        # section 2 alone, in the after tree; then the norms of all section-1 states
        t2 = time.perf_counter()
        nt = trees["new"]
        jobs = [dict(kind="interleaved", tag=n, spec=str(nt / "examples" / f"{n}.yaml"), x0=list(x0),
                     duration=d2, anchor=str(ROOT / "bench")) for n, x0, _, d2 in SCENARIOS]
        res = finish_child(start_child(nt, tmp / "s2", jobs), tmp / "s2", nt)
        wall2 = time.perf_counter() - t2
        load3 = load_avg()
        jobs = [dict(kind="norm", tag=n, spec=str(nt / "examples" / f"{n}.yaml"),
                     x={"before": old[n]["x"], "after": new[n]["x"]}) for n, *_ in SCENARIOS]
        norms = finish_child(start_child(nt, tmp / "norm", jobs), tmp / "norm", nt)
    finally:
        for t in trees.values():
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(t)],
                           capture_output=True, text=True)
            if t.parent.exists() and not any(t.parent.iterdir()):
                t.parent.rmdir()
    for name, *_ in SCENARIOS:
        print(f"interleaved {name}: riccati median {np.median(res[name]['riccati']['ms']):.2f} ms, "
              f"ipopt median {np.median(res[name]['ipopt']['ms']):.2f} ms", flush=True)
    car_r = Path(res["kinematic_car"]["outdirs"]["riccati"])
    car_i = Path(res["kinematic_car"]["outdirs"]["ipopt"])
    ldd_i = tool(["ldd", str(car_i / "kinematic_car_demo")])
    art = {"ldd_r": tool(["ldd", str(car_r / "kinematic_car_demo")]),
           "ldd_i_count": sum(1 for line in ldd_i.splitlines() if "=>" in line or line.strip().startswith("/")),
           "ldd_i_ipopt": "libipopt" in ldd_i}
    for b, d in (("riccati", car_r), ("ipopt", car_i)):
        t, dd, bb, txt = size_totals(d / "libkinematic_car.a")
        art[f"size_{b}"] = (t, dd, bb)
        print(f"size {b}:\n{txt}", flush=True)
    lines = (section1_md(old, new, norms, f"commit {head}", load_start, load2, wall1)
             + section2_md(res, art, new, norms, load2, load3, wall2))
    lines.append(f"(total run time of `python -m bench.scaled_backends`: {time.perf_counter() - t_all:.0f} s)")
    lines.append("")
    write_results(lines)
    (tmp / "raw.json").write_text(json.dumps({"old": old, "new": new, "s2": res, "norms": norms}))
    print("\n".join(lines))
    print(f"raw data: {tmp / 'raw.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
