"""Does a state estimator pay under measurement noise? (issue 20, item 3 "estimation where it
pays").  The acceptance scenarios of issue 20 (bench/tolerance/run.py's, plus the car with
mpc.input_delay 0.25 s and the plant applying its inputs one sample late), each run

  - without a filter (the measurement y_k = x_k + sigma N(0, 1) goes to the controller), and
  - with an extended Kalman filter between measurement and controller: the measurement is
    the full state, R = diag(sigma^2); the prediction carries the estimate through the inputs
    that acted over the last interval with the controller's own model (the generated RK4,
    Controller.plant_step with the model's SUBSTEPS), A = its Jacobian (central differences
    of that same generated RK4 in this prototype), Q = diag((q_rel sigma)^2) per sample.

    .venv/bin/python -m bench.estimate.run [--backends riccati,ipopt] [--q 0.03,0.1,0.3]
        [--gate G] [--seeds 1] [--only LABEL,..] [--acceptance] [--no-baseline]

--gate G: the filter restarts from the measurement when an innovation exceeds G times its
predicted standard deviation (a kick of the true state, the model's error while moving).

Prints one line per run: final true error (max_i |x_i - d_i| / tol_i at the end), its max over
the last third, the path of P in the last third, when the vehicle came to rest and stayed,
restarts.  Deterministic: noise from numpy's default_rng(seed) drawn exactly as
sim.simulate draws it (the no-filter rows are sim.simulate's closed loops, bit for bit);
max_time 10 s so that machine load cannot change a result.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yaml

from bench.common.make import make

ROOT = Path(__file__).resolve().parents[2]
CAR_TOL = {"x": 0.01, "y": 0.002, "theta": 0.01, "phi": 0.02}
# (label, example, tolerance, x0, sigma, duration, input_delay[, extras]); extras: "kicks"
# ((T, dx), ...) of the true state, "plant" {parameter: value} of a plant that differs
SCENARIOS = (
    ("car s=1e-4", "kinematic_car", CAR_TOL, (0, 0.2, 0, 0), 1e-4, 45.0, 0.0),
    ("car s=1e-3 2.5x", "kinematic_car", {k: 2.5 * v for k, v in CAR_TOL.items()},
     (0, 0.2, 0, 0), 1e-3, 45.0, 0.0),
    ("one trailer s=1e-4", "one_trailer", {"x": 0.01, "y": 0.002, "theta": 0.01, "theta1": 0.01},
     (0, 0.3, 0, 0), 1e-4, 60.0, 0.0),
    ("two trailers s=1e-4", "two_trailers",
     {"x": 0.02, "y": 0.005, "theta": 0.02, "theta1": 0.02, "theta2": 0.02},
     (-0.4, 0.2, 0, 0, 0), 1e-4, 60.0, 0.0),
    ("unicycle s=1e-3", "unicycle", {"x": 0.005, "y": 0.005, "theta": 0.01}, (0, 0, 0), 1e-3,
     45.0, 0.0),
    ("car delay 0.25 s=1e-4", "kinematic_car", CAR_TOL, (0, 0.2, 0, 0), 1e-4, 45.0, 0.25),
    ("car no tolerance s=1e-4", "kinematic_car", None, (0, 0.2, 0, 0), 1e-4, 45.0, 0.0),
    ("car kick", "kinematic_car", CAR_TOL, (0, 0.2, 0, 0), 1e-4, 45.0, 0.0,
     {"kicks": ((25.0, (0.05, 0.02, 0.1, 0.0)),)}),
    ("one trailer l1=0.21 s=1e-4", "one_trailer",
     {"x": 0.01, "y": 0.002, "theta": 0.01, "theta1": 0.01}, (0, 0.3, 0, 0), 1e-4, 60.0, 0.0,
     {"plant": {"l1": 0.21}}),
    # beyond the acceptance (not in ACCEPTANCE): more noise for the same box (where the box alone may not do)
    ("car s=1e-3 1x", "kinematic_car", CAR_TOL, (0, 0.2, 0, 0), 1e-3, 45.0, 0.0),
    ("unicycle s=2e-3", "unicycle", {"x": 0.005, "y": 0.005, "theta": 0.01}, (0, 0, 0), 2e-3,
     45.0, 0.0),
    ("unicycle s=5e-3", "unicycle", {"x": 0.005, "y": 0.005, "theta": 0.01}, (0, 0, 0), 5e-3,
     45.0, 0.0),
    ("two trailers s=1e-3", "two_trailers",
     {"x": 0.02, "y": 0.005, "theta": 0.02, "theta1": 0.02, "theta2": 0.02},
     (-0.4, 0.2, 0, 0, 0), 1e-3, 60.0, 0.0),
)

ACCEPTANCE = tuple(s[0] for s in SCENARIOS if s[0] not in (
    "car no tolerance s=1e-4", "car s=1e-3 1x", "unicycle s=2e-3", "unicycle s=5e-3",
    "two trailers s=1e-3"))


def spec_text(example: str, tolerance, backend: str, delay: float, extra=None) -> str:
    data = yaml.safe_load((ROOT / "examples" / f"{example}.yaml").read_text())
    data["solver"]["backend"] = backend
    if tolerance is not None:
        data["tolerance"] = dict(tolerance)
    if delay:
        data["mpc"]["input_delay"] = delay
    data.update(extra or {})
    return yaml.safe_dump(data, sort_keys=False)


def build(text: str, root: Path) -> Path:
    import hashlib
    from nhmpc_codegen.cli import generate_outdir
    out = root / hashlib.sha1(text.encode()).hexdigest()[:16]
    if (out / "controller.json").exists():
        return out
    spec = root / f"{out.name}.yaml"
    spec.write_text(text)
    generate_outdir(spec, out)
    make(out, "-j2")
    return out


class PyEKF:
    """The prototype filter: full-state measurement, the controller's own discrete model."""

    def __init__(self, c, sigma, q, gate=0.0):
        self.c, self.gate = c, gate
        self.R = np.diag(np.broadcast_to(np.asarray(sigma, float), (c.nx,)) ** 2)
        self.Q = np.diag(np.broadcast_to(np.asarray(q, float), (c.nx,)) ** 2)
        self.x = self.P = None

    def _step(self, x, u, span, sub):
        xn = self.c.plant_step(x, u, span, sub)
        A = np.empty((self.c.nx, self.c.nx))
        for j in range(self.c.nx):
            e = np.zeros(self.c.nx)
            e[j] = 1e-6
            A[:, j] = (self.c.plant_step(x + e, u, span, sub)
                       - self.c.plant_step(x - e, u, span, sub)) / 2e-6
        return xn, A

    def update(self, y, pieces):
        if self.x is None:
            self.x, self.P = np.array(y, float), self.R.copy()
            return self.x.copy()
        x, P = self.x, self.P
        for u, span, sub in pieces:
            x, A = self._step(x, u, span, sub)
            P = A @ P @ A.T
        P = P + self.Q
        S = P + self.R
        if self.gate > 0 and np.any(np.abs(y - x) > self.gate * np.sqrt(np.diag(S))):
            # the innovation is no noise (a kick, the model's error while moving): restart
            self.x, self.P = np.array(y, float), self.R.copy()
            return self.x.copy()
        K = P @ np.linalg.inv(S)
        self.x = x + K @ (y - x)
        self.P = (np.eye(len(x)) - K) @ P
        self.P = 0.5 * (self.P + self.P.T)
        return self.x.copy()


def closed_loop(c, x0, duration, sigma, seed, q_rel=None, kicks=(), plant=None, gate=0.0):
    """sim.simulate's loop with noise (and the controller's own input delay in the plant),
    with the prototype EKF between measurement and controller when q_rel is not None."""
    from nhmpc_codegen.run.plant import DelayLine
    from nhmpc_codegen.run.sim import path_length
    dt, nx = c.dt, c.nx
    steps = int(round(duration / dt))
    sub = 10 * c.substeps
    x = np.asarray(x0, float)
    sig = np.broadcast_to(np.asarray(sigma, float), (nx,)).copy()
    rng = np.random.default_rng(seed)
    plant_line = DelayLine(c.input_delay, dt, sub, c.nu) if c.input_delay > 0 else None
    model_line = DelayLine(c.input_delay, dt, c.substeps, c.nu) if c.input_delay > 0 else None
    ekf = None if q_rel is None else PyEKF(c, sig, q_rel * sig, gate)
    pieces = []
    out = {k: [] for k in ("t", "x", "x_meas", "x_hat", "at_rest", "path")}
    jumps = {int(round(T / dt)): np.asarray(dx, float) for T, dx in kicks}
    step = plant if plant is not None else (lambda xx, uu, hh: c.plant_step(xx, uu, hh, 1))
    for k in range(steps + 1):
        if k in jumps:
            x = x + jumps[k]
        y = x + sig * rng.standard_normal(nx)
        xh = y if ekf is None else ekf.update(y, pieces)
        u, st = c.solve(xh)
        out["t"].append(k * dt)
        out["x"].append(x.copy())
        out["x_meas"].append(y)
        out["x_hat"].append(xh if st.x_hat is None else st.x_hat)   # the shipped filter's
        out["at_rest"].append(st.at_rest)
        if model_line is not None:
            model_line.push(u)
            pieces = model_line.pieces()
        else:
            pieces = [(u, dt, c.substeps)]
        if k < steps:
            fine = [x]
            if plant_line is not None:
                plant_line.push(u)
                for uu, span, m in plant_line.pieces():
                    for _ in range(m):
                        x = step(x, uu, span / m)
                        fine.append(x)
            else:
                for _ in range(sub):
                    x = step(x, u, dt / sub)
                    fine.append(x)
            out["path"].append(path_length(c, fine))
    return {k: np.array(v) for k, v in out.items()}


def report(res, c, tol):
    from nhmpc_codegen.run.sim import rest_report
    rep = rest_report(res, c)
    dev = np.abs(res["x"] - c.setpoint)
    t = np.asarray(tol)
    m = t > 0
    rep["final"] = float(np.max(dev[-1][m] / t[m]))
    est = np.abs(res["x_hat"] - res["x"])
    k3 = int(np.ceil(2 * (len(res["t"]) - 1) / 3))
    rep["est_err"] = float(np.max(est[k3:][:, m] / t[m]))   # estimate's error, last third
    rep["max_dev_ratio"] = float(np.max(dev[k3:][:, m] / t[m]))    # also without `tolerance:`
    return rep


def run(outdir, x0, sigma, duration, seed, q_rel, tol, extras, gate=0.0):
    from nhmpc_codegen.run.controller import Controller
    plant = None
    if "plant" in extras:
        from nhmpc_codegen.run.plant import ParamPlant
        plant = ParamPlant((Path(outdir).parent / f"{Path(outdir).name}.yaml").read_text(),
                           extras["plant"])
    with Controller(outdir, max_time=10.0) as c:
        res = closed_loop(c, x0, duration, sigma, seed, q_rel, extras.get("kicks", ()), plant,
                          gate)
        t = c.tolerance if c.tolerance is not None else np.asarray(tol)
        rep = report(res, c, t)
        if "kicks" in extras:   # re-parked by 40 s: at rest from then on, within 2x after 40 s
            k40 = int(round(40.0 / c.dt))
            rep["after40"] = float(np.max(np.abs(res["x"][k40:] - c.setpoint) / t))
            rep["rest_by_40"] = bool(np.all(res["at_rest"][k40:]))
        return rep


def row(backend, label, seed, name, r) -> str:
    """One line of the table (the kick's re-parking appended)."""
    return (f"| {backend} | {label} | {seed} | {name} | {r['final']:.3f} | "
            f"{r['max_dev_ratio']:.3f} | {r['path_last_third']:.4f} | {r['rest_from']} | "
            f"{r['restarts']} | {r['est_err']:.3f} |"
            + (f" rest by 40 s: {r['rest_by_40']}, max dev/tol after 40 s {r['after40']:.3f} |"
               if "after40" in r else ""))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.estimate.run")
    p.add_argument("--backends", default="riccati,ipopt")
    p.add_argument("--q", default="0.1", help="q_rel values: Q = (q_rel sigma)^2 per sample")
    p.add_argument("--seeds", default="1")
    p.add_argument("--only", default=None,
                   help="comma-separated substrings of the scenario labels to run")
    p.add_argument("--acceptance", action="store_true",
                   help="only issue 20's acceptance scenarios (not the ones beyond them)")
    p.add_argument("--no-baseline", action="store_true")
    p.add_argument("--shipped", action="store_true",
                   help="also the shipped filter: the spec plus `noise:` (sigma on every state), "
                        "filtered inside <name>_solve")
    p.add_argument("--gate", type=float, default=0.0,
                   help="restart the filter from the measurement when an innovation exceeds "
                        "GATE times its predicted standard deviation (0: never)")
    a = p.parse_args(argv)
    root = Path(tempfile.gettempdir()) / "nhmpc_estimate_bench"
    root.mkdir(exist_ok=True)
    print("| backend | scenario | seed | filter | final dev/tol | max dev/tol (last third) "
          "| path last third m | at rest from s | restarts | estimate err/tol (last third) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    qs = ([] if a.no_baseline else [None]) + [float(v) for v in a.q.split(",") if v]
    for backend in a.backends.split(","):
        for label, ex, tol, x0, sigma, dur, delay, *more in SCENARIOS:
            extras = more[0] if more else {}
            if a.only and not any(o in label for o in a.only.split(",")):
                continue
            if a.acceptance and label not in ACCEPTANCE:
                continue
            out = build(spec_text(ex, tol, backend, delay), root)
            ref_tol = tol if tol is not None else CAR_TOL
            tv = [ref_tol.get(s, 0.0) for s in yaml.safe_load(
                (ROOT / "examples" / f"{ex}.yaml").read_text())["states"]]
            shipped = None
            if a.shipped:
                states = yaml.safe_load((ROOT / "examples" / f"{ex}.yaml").read_text())["states"]
                shipped = build(spec_text(ex, tol, backend, delay,
                                          {"noise": {st: sigma for st in states}}), root)
            for seed in map(int, a.seeds.split(",")):
                if shipped is not None:
                    r = run(shipped, x0, sigma, dur, seed, None, tv, extras)
                    print(row(backend, label, seed, "shipped (spec noise:)", r), flush=True)
                for q in qs:
                    r = run(out, x0, sigma, dur, seed, q, tv, extras, a.gate)
                    name = "none" if q is None else f"EKF q={q:g}s" + (
                        f" gate {a.gate:g}" if a.gate else "")
                    print(row(backend, label, seed, name, r), flush=True)


if __name__ == "__main__":
    main()
