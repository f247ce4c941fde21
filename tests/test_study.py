"""nhmpc-study on real Dask processes: a LocalCluster, a `dask scheduler` with two `dask worker`
processes on 127.0.0.1, and the same with one worker SIGKILLed mid-study.  The controller is the
real generated kinematic car (riccati backend); no wall-clock deadline, so results.csv must be
identical, apart from the two solve-time columns, whoever ran the samples."""
from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from test_closed_loop import build, design_cost, make_spec

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_local_cluster_study',
    "test_cli_errors[args0-'psi' is not a state]",
    'test_controller_package_and_task_errors',
)

BIN = Path(sys.executable).parent
STUDY = [str(BIN / "nhmpc-study")]
BOX = "y=-0.3:0.3,theta=-0.5:0.5"
SAMPLES, DURATION, SEED = 12, 40, 7
TIMEOUT = 300  # s: bound on any one study subprocess


@pytest.fixture(scope="module")
def car(tmp_path_factory) -> Path:
    spec = make_spec("kinematic_car", backend="riccati")
    out = tmp_path_factory.mktemp("study_car")
    build(spec, design_cost(spec), out)
    return out


def study(outdir, out, *extra, timeout=TIMEOUT) -> subprocess.CompletedProcess:
    cmd = STUDY + [str(outdir), "--box", BOX, "--samples", str(SAMPLES), "--duration",
                   str(DURATION), "--seed", str(SEED), "--out", str(out), *map(str, extra)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def read_rows(path) -> tuple:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def without_timing(path) -> list:
    header, rows = read_rows(path)
    assert header[-2:] == ["median_solve_ms", "max_solve_ms"]
    return [header[:-2]] + [r[:-2] for r in rows]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaskCluster:
    """`dask scheduler` + `dask worker` processes (no nanny, one thread, no dashboard) on
    127.0.0.1; ``workers`` maps each worker's address to its process."""

    def __init__(self, n_workers: int, cwd: Path):
        self.procs = []
        try:
            self._launch(n_workers, cwd)
        except BaseException:
            self.stop()
            raise

    def _launch(self, n_workers: int, cwd: Path) -> None:
        port = free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self._start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                     "--no-dashboard"], cwd)
        self.workers = {}
        for _ in range(n_workers):
            wport = free_port()
            self.workers[f"tcp://127.0.0.1:{wport}"] = self._start(
                [str(BIN / "dask"), "worker", self.address, "--host", "127.0.0.1",
                 "--worker-port", str(wport), "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                cwd)
        from distributed import Client
        with Client(self.address, timeout="60s") as c:
            c.wait_for_workers(n_workers, timeout=60)

    def _start(self, cmd, cwd) -> subprocess.Popen:
        p = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.procs.append(p)
        return p

    def stop(self) -> None:
        """Workers first (they say goodbye to the scheduler), then the scheduler; SIGKILL
        whatever has not exited 10 s after SIGTERM."""
        for group in (self.procs[1:], self.procs[:1]):
            for p in group:
                if p.poll() is None:
                    p.terminate()
            for p in group:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)


@pytest.fixture
def dask_cluster(tmp_path):
    clusters = []

    def start(n_workers: int = 2) -> DaskCluster:
        c = DaskCluster(n_workers, tmp_path)
        clusters.append(c)
        return c

    yield start
    for c in clusters:
        c.stop()


@pytest.fixture(scope="module")
def local_run(car, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "study"
    r = study(car, out, "--workers", 2)
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def test_local_cluster_study(local_run):
    header, rows = read_rows(local_run / "results.csv")
    for f in ("results.csv", "summary.md", "map.png"):
        assert (local_run / f).is_file()
    assert (local_run / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    states = ["x", "y", "theta", "phi"]
    assert header[:9] == ["sample"] + [f"start_{s}" for s in states] + [f"dev_{s}" for s in states]
    assert len(rows) == SAMPLES and [int(r[0]) for r in rows] == list(range(SAMPLES))
    col = {h: i for i, h in enumerate(header)}
    starts = np.array([[float(r[col[f"start_{s}"]]) for s in states] for r in rows])
    # the starts are numpy's default_rng(seed) draws, written exactly (repr round-trips)
    expect = np.random.default_rng(SEED).uniform([-0.3, -0.5], [0.3, 0.5], size=(SAMPLES, 2))
    assert np.array_equal(starts[:, 1:3], expect)
    assert np.all(starts[:, [0, 3]] == 0.0)          # states outside the box start at d
    dev = np.array([[float(r[col[f"dev_{s}"]]) for s in states] for r in rows])
    # the tailored car parks from every start in this box within 40 s
    assert np.max(np.abs(dev)) < 1e-3
    assert all(r[col["converged"]] == "1" and r[col["stalled"]] == "0" for r in rows)
    ttt = np.array([float(r[col["time_to_tol"]]) for r in rows])
    assert np.all((ttt > 1.0) & (ttt < DURATION))
    summary = (local_run / "summary.md").read_text()
    assert "12 of 12 (100.0%)" in summary and "LocalCluster with 2 workers" in summary
    assert "hint:" not in summary


def test_scheduler_and_workers_give_identical_results(car, local_run, dask_cluster, tmp_path):
    cluster = dask_cluster(2)
    out = tmp_path / "remote"
    r = study(car, out, "--scheduler", cluster.address)
    assert r.returncode == 0, r.stdout + r.stderr
    assert without_timing(out / "results.csv") == without_timing(local_run / "results.csv")
    assert f"scheduler {cluster.address}" in (out / "summary.md").read_text()


def test_worker_killed_mid_study(car, local_run, dask_cluster, tmp_path):
    from distributed import Client

    def pending_samples(dask_scheduler) -> int:   # nested: cloudpickle ships it by value
        return sum(1 for k, ts in dask_scheduler.tasks.items()
                   if "run_sample" in str(k) and ts.state != "memory")

    cluster = dask_cluster(2)
    out = tmp_path / "killed"
    cmd = STUDY + [str(car), "--box", BOX, "--samples", str(SAMPLES), "--duration", str(DURATION),
                   "--seed", str(SEED), "--out", str(out), "--scheduler", cluster.address]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        victim = None
        with Client(cluster.address, timeout="30s") as c:
            seen, t_end = False, time.monotonic() + 120
            while time.monotonic() < t_end and proc.poll() is None:
                pending = c.run_on_scheduler(pending_samples)
                seen = seen or pending > 0
                busy = [w for w, keys in c.processing().items()
                        if any("run_sample" in str(k) for k in keys)]
                # a few samples done, some still running: kill a worker that is running one
                if seen and pending <= SAMPLES - 3 and busy:
                    victim = busy[0]
                    break
                time.sleep(0.02)
            assert victim is not None, "the study never reached the point of the kill"
            os.kill(cluster.workers[victim].pid, signal.SIGKILL)
            cluster.workers[victim].wait(timeout=15)
            assert proc.poll() is None, "the study finished before the worker was killed"
        stdout, stderr = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=15)
    assert proc.returncode == 0, stdout + stderr
    rows = without_timing(out / "results.csv")
    assert [int(r[0]) for r in rows[1:]] == list(range(SAMPLES))   # none lost, none twice
    assert rows == without_timing(local_run / "results.csv")


@pytest.mark.parametrize("args, message", [
    (["--box", "y=-0.3:0.3,psi=0:1", "--samples", "4"], "'psi' is not a state"),
    (["--box", "y=0.3:0.3", "--samples", "4"], "LO must be < HI"),
    (["--box", "y=0.5:-0.5", "--samples", "4"], "LO must be < HI"),
    (["--box", "y=-0.3:0.3", "--samples", "0"], "--samples must be >= 1"),
    (["--box", "y=-0.3:zz", "--samples", "4"], "HI"),
    (["--box", "y=-0.3:0.3", "--samples", "4", "--weights", "1,1,1:1,1"],
     "--weights: expected 4 state weights and 2 input weights, got 3 and 2"),
    (["--box", "y=-0.3:0.3", "--samples", "4", "--weights", "1,1,1,0:1,1"],
     "every weight must be finite and > 0"),
    (["--box", "y=-0.3:0.3", "--samples", "4", "--weights", "1,1,1,1"], "Q1,..,Qn:R1,..,Rm"),
])
def test_cli_errors(car, tmp_path, args, message):
    out = tmp_path / "never"
    r = subprocess.run(STUDY + [str(car), *args, "--duration", "5", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not out.exists()


def test_quadratic_cost_stalls_and_the_summary_says_so(tmp_path):
    """Lemma 1: with the quadratic cost the car stalls beside the setpoint (a pure y offset)."""
    spec = make_spec("kinematic_car", "quadratic", backend="riccati")
    outdir = tmp_path / "quad"
    build(spec, design_cost(spec), outdir)
    out = tmp_path / "study"
    r = subprocess.run(STUDY + [str(outdir), "--box", "y=0.1:0.3", "--samples", "4", "--duration",
                                "15", "--seed", "3", "--out", str(out), "--workers", "1"],
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, r.stdout + r.stderr
    header, rows = read_rows(out / "results.csv")
    col = {h: i for i, h in enumerate(header)}
    assert [(r[col["converged"]], r[col["stalled"]], r[col["time_to_tol"]]) for r in rows] == \
        [("0", "1", "")] * 4
    # stalled where it started: the y offset is still there at the end
    for row in rows:
        assert abs(float(row[col["dev_y"]])) > 0.5 * float(row[col["start_y"]])
    summary = (out / "summary.md").read_text()
    assert "hint: 4 of 4 runs stalled" in summary and "hint: 4 of 4 runs stalled" in r.stdout
    assert "0 of 4 (0.0%)" in summary and "Failed or stalled starts" in summary


def test_weights_at_run_time(car, local_run, tmp_path):
    """--weights equal to the spec's reproduce the built controller's study exactly; other
    weights change the closed loops."""
    same = tmp_path / "same"
    r = study(car, same, "--workers", 2, "--weights", "1e-6,1,1,1:1e-9,1e-9")
    assert r.returncode == 0, r.stdout + r.stderr
    assert without_timing(same / "results.csv") == without_timing(local_run / "results.csv")
    other = tmp_path / "other"
    r = study(car, other, "--workers", 2, "--weights", "1,1,1,1:1,1")
    assert r.returncode == 0, r.stdout + r.stderr
    a, b = without_timing(other / "results.csv"), without_timing(local_run / "results.csv")
    assert a[0] == b[0] and [row[:5] for row in a] == [row[:5] for row in b]   # same starts
    assert all(ra[5:9] != rb[5:9] for ra, rb in zip(a[1:], b[1:]))           # other endings


def test_weights_on_a_controller_without_them(car, tmp_path):
    """A controller.json from before run-time weights declares no <name>_set_weights."""
    old = tmp_path / "old"
    old.mkdir()
    for f in car.iterdir():
        if f.is_file():
            (old / f.name).write_bytes(f.read_bytes())
    meta = json.loads((old / "controller.json").read_text())
    meta["interface"]["cdef"] = "\n".join(line for line in meta["interface"]["cdef"].splitlines()
                                          if "_weights(" not in line)
    (old / "controller.json").write_text(json.dumps(meta))
    out = tmp_path / "never"
    r = subprocess.run(STUDY + [str(old), "--box", "y=0:0.1", "--samples", "2", "--duration", "5",
                                "--out", str(out), "--weights", "1,1,1,1:1,1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr == \
        "error: --weights: this controller has no run-time weights (regenerate it)\n"
    assert not out.exists()


def test_controller_package_and_task_errors(car, tmp_path):
    from nhmpc_codegen.run.controller import NotBuiltError
    from nhmpc_codegen.study.engine import ControllerPackage, Engine, TaskError
    from nhmpc_codegen.study.studies import run_sample

    pkg = ControllerPackage.from_outdir(car)
    assert [f for f, _ in pkg.files] == ["libkinematic_car.so", "controller.json"]
    assert ControllerPackage.from_outdir(car).digest == pkg.digest       # content hash
    where = pkg.outdir()
    assert where.name == pkg.digest and where.parent.name == f"nhmpc-cache-{os.getuid()}"
    assert all((where / f).read_bytes() == data for f, data in pkg.files)
    unbuilt = tmp_path / "unbuilt"
    unbuilt.mkdir()
    (unbuilt / "controller.json").write_bytes((car / "controller.json").read_bytes())
    with pytest.raises(NotBuiltError, match="controller not built"):
        ControllerPackage.from_outdir(unbuilt)
    with Engine(n_workers=1, progress=False) as engine:
        assert engine.description == "LocalCluster with 1 worker"
        items = [(0, (0.0, 0.1, 0.0, 0.0), None), (1, (0.0, 0.1), None)]   # the second: 2 of 4 states
        with pytest.raises(TaskError, match="x0 needs 4 entries, got 2") as err:
            engine.map(run_sample, items, package=pkg, duration=1.0,
                       options={"max_time": 1e9}, tol=1e-3)
        assert err.value.index == 1
        # the tuner's pattern: the same package and items, map after map (after an error too)
        runs = [engine.map(run_sample, items[:1] * 3, package=pkg, duration=2.0,
                           options={"max_time": 1e9}, tol=1e-3) for _ in range(4)]
    finals = [[r["final_dev"] for r in run] for run in runs]
    assert all(f == finals[0] for f in finals) and len(finals[0]) == 3
    assert finals[0][0] == finals[0][1] == finals[0][2] and max(map(abs, finals[0][0])) > 1e-3
