"""Where the compiled controller's time goes (pure-C demo binary, no Python involved).

1. Ipopt's own timing statistics.  The runtime sets print_level = 0 in code, but Ipopt
   3.11 reads ./ipopt.opt from the working directory on every IpoptSolve and lets it
   override options set in code; the demo is run in a scratch directory holding
   ``print_level 5`` / ``print_timing_statistics yes``.  (The same mechanism means a
   stray ipopt.opt next to a user's process silently changes the controller -- see
   bench/closed_loop/README.md, B1.)  CPU seconds are summed over all solves of the closed loop.
2. ``perf record`` (if installed): samples per shared object, grouped into
   MUMPS / BLAS+LAPACK / Ipopt / generated functions + libm / libc + kernel.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

TIMERS = ("OverallAlgorithm", "ComputeSearchDirection", "ComputeAcceptableTrialPoint",
          "LinearSystemBackSolve", "Function Evaluations")
COUNTS = {"iterations": r"Number of Iterations\.+:\s+(\d+)",
          "f_evals": r"Number of objective function evaluations\s+=\s+(\d+)",
          "g_evals": r"Number of equality constraint evaluations\s+=\s+(\d+)",
          "h_evals": r"Number of Lagrangian Hessian evaluations\s+=\s+(\d+)"}


def _demo_cmd(outdir: Path, name: str, x0, steps: int):
    return [str(Path(outdir).resolve() / f"{name}_demo"), ",".join(repr(float(v)) for v in x0),
            str(steps)]


def ipopt_timing(outdir: Path, name: str, x0, steps: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "ipopt.opt").write_text("print_level 5\nprint_timing_statistics yes\n")
        r = subprocess.run(_demo_cmd(outdir, name, x0, steps), cwd=tmp, capture_output=True,
                           text=True)
    text = r.stdout
    solves = text.split("EXIT:")[:-1]
    per = []
    for s in solves:
        d = {}
        for t in TIMERS:
            m = re.findall(rf"^\s*{re.escape(t)}\.*:\s+([\d.]+) \(sys:\s+[\d.]+ wall:\s+([\d.]+)\)",
                           s, re.M)
            d[t] = float(m[-1][0]) if m else 0.0
        for k, pat in COUNTS.items():
            m = re.findall(pat, s)
            d[k] = int(m[-1]) if m else 0
        per.append(d)
    tot = {k: sum(p[k] for p in per) for k in (*TIMERS, *COUNTS)} if per else {}
    return {"solves": len(per), "total": tot, "first": per[0] if per else {},
            "warm": {k: sum(p[k] for p in per[1:]) for k in (*TIMERS, *COUNTS)} if per else {}}


_GROUPS = (("MUMPS (+gfortran)", ("mumps", "gfortran", "metis", "scotch", "quadmath")),
           ("BLAS/LAPACK", ("blas", "lapack")),
           ("Ipopt", ("ipopt",)),
           ("libc + kernel", ("libc", "kernel", "ld-linux", "vdso", "stdc++")),
           ("generated functions + libm", ("_demo", "libm")))


def perf_profile(outdir: Path, name: str, x0, steps: int) -> dict | None:
    if shutil.which("perf") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        data = str(Path(tmp) / "perf.data")
        r = subprocess.run(["perf", "record", "-q", "-o", data, *_demo_cmd(outdir, name, x0, steps)],
                           cwd=tmp, capture_output=True, text=True)
        if r.returncode != 0:
            return None
        rep = subprocess.run(["perf", "report", "-i", data, "--no-children", "--sort", "dso",
                              "--stdio", "-g", "none"], capture_output=True, text=True)
    shares = {}
    for line in rep.stdout.splitlines():
        m = re.match(r"\s*([\d.]+)%\s+(\S+)", line)
        if m:
            shares[m.group(2)] = shares.get(m.group(2), 0.0) + float(m.group(1))
    groups = {g: 0.0 for g, _ in _GROUPS}
    groups["other"] = 0.0
    for dso, pct in shares.items():
        for g, keys in _GROUPS:
            if any(k in dso for k in keys):
                groups[g] += pct
                break
        else:
            groups["other"] += pct
    return groups
