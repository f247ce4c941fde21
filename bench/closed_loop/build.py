"""derive + generate + make timings, generated C size, peak memory of the compiled loop."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import load_spec

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
MAX_TIME = 10.0  # s per solve: generous so that the deadline never truncates a solve


def bench_spec(name: str, horizon: int | None = None, backend: str | None = None):
    """The example spec with the generous deadline compiled in as the default (demo binary);
    backend: the solver backend instead of the example's (None: the example's)."""
    spec = load_spec(EXAMPLES / f"{name}.yaml")
    solver = dataclasses.replace(spec.solver, max_time=MAX_TIME)
    if backend is not None:
        solver = dataclasses.replace(solver, backend=backend)
    spec = dataclasses.replace(spec, solver=solver)
    if horizon is not None:
        spec = dataclasses.replace(spec, mpc=dataclasses.replace(spec.mpc, horizon=horizon))
    return spec


def c_bytes(outdir: Path) -> int:
    return sum(p.stat().st_size for p in Path(outdir).iterdir() if p.suffix in (".c", ".h"))


def build(name: str, outdir: Path, horizon: int | None = None, backend: str | None = None) -> dict:
    """derive -> generate -> `make -C outdir` (serial, the documented pipeline), timed."""
    outdir = Path(outdir)
    if outdir.exists():
        subprocess.run(["rm", "-rf", str(outdir)], check=True)
    spec = bench_spec(name, horizon, backend)
    t0 = time.perf_counter()
    design = derive(spec)
    t1 = time.perf_counter()
    generate(spec, design.cost, outdir)
    t2 = time.perf_counter()
    r = subprocess.run(["make", "-s", "-C", str(outdir)], capture_output=True, text=True)
    t3 = time.perf_counter()
    if r.returncode != 0:
        raise RuntimeError(f"make failed for {name}:\n{r.stdout}\n{r.stderr}")
    return dict(name=name, H=spec.mpc.horizon, outdir=outdir, spec=spec, cost=design.cost,
                derive_s=t1 - t0, generate_s=t2 - t1, make_s=t3 - t2, c_bytes=c_bytes(outdir))


def peak_rss_demo(outdir: Path, name: str, x0, steps: int) -> dict:
    """max RSS (KiB) of the pure-C demo binary running the closed loop.

    Measured by GNU time (its own wait4 on the demo).  ru_maxrss of a child forked
    straight from this Python process would be wrong: Linux carries the parent's RSS
    high-water mark across vfork+exec, so it would report this process's ~180 MB.
    """
    cmd = [str(Path(outdir).resolve() / f"{name}_demo"), ",".join(repr(float(v)) for v in x0), str(steps)]
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "rss"
        t0 = time.perf_counter()
        r = subprocess.run(["/usr/bin/time", "-f", "%M", "-o", str(f), *cmd], capture_output=True,
                           text=True, cwd=tmp)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"{cmd} exited with {r.returncode}: {r.stderr}")
        rss = int(f.read_text().split()[-1])
    rows = r.stdout.strip().splitlines()[1:]
    ms = [float(row.split(",")[-3]) for row in rows]
    return dict(maxrss_kib=rss, wall_s=wall, solve_ms=ms)


_PY_LOOP = textwrap.dedent("""
    import sys, numpy as np
    from nhmpc_codegen.run.controller import Controller
    def hwm():
        for line in open('/proc/self/status'):
            if line.startswith('VmHWM:'):
                return int(line.split()[1])
    base = hwm()
    outdir, x0, steps = sys.argv[1], [float(v) for v in sys.argv[2].split(',')], int(sys.argv[3])
    with Controller(outdir, max_time=%r) as c:
        x = np.array(x0)
        for k in range(steps + 1):
            u, st = c.solve(x)
            if k < steps:
                x = c.plant_step(x, u)
    print(base, hwm())
""" % MAX_TIME)


def peak_rss_python(outdir: Path, x0, steps: int) -> dict:
    """VmHWM (KiB) of a Python child running the closed loop through cffi, and before it."""
    r = subprocess.run([sys.executable, "-c", _PY_LOOP, str(outdir),
                        ",".join(repr(float(v)) for v in x0), str(steps)],
                       capture_output=True, text=True, cwd=str(ROOT))
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    base, peak = (int(v) for v in r.stdout.split())
    return dict(base_kib=base, peak_kib=peak)


_PIPE = textwrap.dedent("""
    import sys, time, json, dataclasses
    t0 = time.perf_counter()
    from nhmpc_codegen.emit.codegen import generate
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    t1 = time.perf_counter()
    spec = load_spec(sys.argv[1])
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=%r))
    t2 = time.perf_counter()
    d = derive(spec)
    t3 = time.perf_counter()
    generate(spec, d.cost, sys.argv[2])
    t4 = time.perf_counter()
    print(json.dumps(dict(import_s=t1 - t0, load_s=t2 - t1, derive_s=t3 - t2, generate_s=t4 - t3)))
""" % MAX_TIME)


def pipeline_fresh(name: str, outdir: Path) -> dict:
    """derive + generate of one vehicle in a fresh interpreter (no SymPy caches), timed
    inside the child (imports reported separately), then `make -C outdir` timed."""
    outdir = Path(outdir)
    if outdir.exists():
        subprocess.run(["rm", "-rf", str(outdir)], check=True)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", _PIPE, str(EXAMPLES / f"{name}.yaml"), str(outdir)],
                       capture_output=True, text=True, cwd=str(ROOT))
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    t0 = time.perf_counter()
    m = subprocess.run(["make", "-s", "-C", str(outdir)], capture_output=True, text=True)
    out["make_s"] = time.perf_counter() - t0
    if m.returncode != 0:
        raise RuntimeError(m.stdout + m.stderr)
    out["process_wall_s"] = wall
    out["c_bytes"] = c_bytes(outdir)
    return out
