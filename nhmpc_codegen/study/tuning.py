"""Weights that converge by default: the tuner behind omitted ``cost.state_weights`` /
``input_weights`` (issue 13).

Near the setpoint the closed loop of the nilpotent approximation is equivariant under the
dilation delta_lambda (eq:MPC_cost is homogeneous, the OCP is solved in the scaled
coordinates of scaling.py), so the contraction of the homogeneous norm
rho(x) = max_i |z_i(x)|^(1/r_i) over a few MPC steps depends only on the direction of the
state, i.e. on a point of the unit homogeneous sphere.  The tuner

1. samples that sphere (the 2n axis points +-e_i and seeded random points, scaled to
   rho_0 = TRIAL_SCALE on the true dynamics, where they are homogeneous to first order),
2. measures, for a candidate (q, r), the per-step contraction c = (rho_K / rho_0)^(1/K) of
   every sample over K closed-loop steps of the compiled controller (run-time weights, no
   rebuild; trials on the engine, engine.py),
3. minimises the worst c over the log10-weights of the degree-1 coordinates and of the
   inputs (_Problem) with SciPy's seeded differential evolution, started from the prior of
   spec.prior_weights (the paper's pattern), and
4. validates the best candidates and the prior on the true dynamics from realistic distances
   (0.2 along every state axis, both signs, 40 s): the first that reaches 1e-3 from every
   start wins, else the fewest loops that miss, then the smallest worst deviation (the contraction at small scale
   does not see input bounds and long manoeuvres; the validation does).

Deterministic: the samples, the search and the trials are seeded and use no wall-clock
deadline, so the same spec gives the same weights; only a search cut by the budget
(``budget_hit``) depends on the machine.  Results are cached by a hash of the spec without
its weights (``cache_dir()``), so a rebuild does not re-tune.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .studies import run_sample

TUNER_VERSION = 1
TRIAL_SCALE = 1e-2          # rho_0 of the sphere samples (homogeneous regime)
TRIAL_STEPS = 24            # K: closed-loop steps per trial
EXTRA_SAMPLES = 2           # seeded random sphere points besides the 2n axis points
LOG_Q = (-10.0, 1.0)        # search box of log10 q_i of the degree-1 coordinates
LOG_R = (-12.0, 0.0)        # and of log10 r (one weight shared by the inputs)
POPSIZE = 4                 # members = POPSIZE * dimensions (Halton init: not rounded to 2^k)
GENERATIONS = 4
VALIDATION_OFFSET = 0.2     # realistic distance along each state axis (m or rad)
VALIDATION_TIME = 40.0      # s
VALIDATION_TOL = 1e-3       # max-norm deviation that counts as converged
VALIDATION_HALVINGS = 6     # an inadmissible start moves towards d: 0.2 -> 0.1 -> ... -> 0.003
VALIDATE_BEST = 4           # candidates validated (best contraction first), plus the prior
NO_DEADLINE = 1e6           # max_time for trials: results must not depend on the machine
TRIAL_MAX_ITER = 60         # iterations per trial solve (bad candidates would burn the spec's cap)


@dataclass(frozen=True)
class Tuning:
    """What the tuner chose and measured (design.json "tuning", report.md)."""
    state_weights: tuple
    input_weights: tuple
    worst_contraction: float        # per step, max over the samples (< 1: every sample contracts)
    contraction: tuple              # per sample, same order as samples
    samples: tuple                  # z_hat on the unit homogeneous sphere
    trial_scale: float
    trial_steps: int
    evaluations: int                # candidates evaluated
    seconds: float
    validation: tuple               # ((start, final max deviation), ...) of the chosen weights
    validated: bool                 # every validation loop reached VALIDATION_TOL
    budget_hit: bool = False        # the search was cut by the time budget
    cached: bool = False
    seed: int = 0

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["samples"] = [list(s) for s in self.samples]
        d["validation"] = [{"start": list(s), "final_deviation": v} for s, v in self.validation]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Tuning":
        d = dict(d)
        d["state_weights"] = tuple(d["state_weights"])
        d["input_weights"] = tuple(d["input_weights"])
        d["contraction"] = tuple(d["contraction"])
        d["samples"] = tuple(tuple(s) for s in d["samples"])
        d["validation"] = tuple((tuple(v["start"]), v["final_deviation"]) for v in d["validation"])
        return cls(**d)


# ----------------------------------------------------------------------------- sphere
def homogeneous_norm(z, r) -> float:
    """rho = max_i |z_i|^(1/r_i) (the runtime's scale, nhmpc_runtime.h)."""
    return max(abs(float(zi)) ** (1.0 / ri) for zi, ri in zip(z, r))


def sphere_samples(r, seed: int, extra: int = EXTRA_SAMPLES) -> tuple:
    """Points z_hat with homogeneous norm 1: the 2n axis points +-e_i, then ``extra`` seeded
    random points (uniform in the unit box, one random coordinate pushed to +-1)."""
    n = len(r)
    pts = []
    for i in range(n):
        for sgn in (1.0, -1.0):
            z = [0.0] * n
            z[i] = sgn
            pts.append(tuple(z))
    rng = np.random.default_rng(seed)
    for _ in range(extra):
        z = rng.uniform(-1.0, 1.0, n)
        i = int(rng.integers(n))
        z[i] = 1.0 if rng.uniform() < 0.5 else -1.0
        pts.append(tuple(float(v) for v in z))
    return tuple(pts)


class Chart:
    """x <-> z of the design at the spec's setpoint, from the stage functions of ocp.py
    (``funcs``: ocp.stage_functions(spec, cost), e.g. what codegen.generate returned)."""

    def __init__(self, spec, cost, funcs):
        from ..emit.ocp import parameters
        f = {g.name()[len(spec.name) + 1:]: g for g in funcs}
        self._chart, self._inv = f["chart"], f["chart_inv"]
        self.d = np.array(spec.setpoint_float, float)
        self.r = tuple(int(v) for v in cost.chart.r)
        self._p = lambda rho: parameters(self.d, rho, cost)  # noqa: E731

    def state(self, z_hat, rho: float) -> np.ndarray:
        """x = d + xi(delta_rho z_hat)."""
        return self.d + np.array(self._inv(np.asarray(z_hat, float), self._p(rho))).ravel()

    def norm(self, xi) -> float:
        """rho of the deviation xi = x - d."""
        z = np.array(self._chart(np.asarray(xi, float), self._p(1.0))).ravel()
        return homogeneous_norm(z, self.r)


# ----------------------------------------------------------------------------- trials
def _trial_options(max_iter: int | None) -> dict:
    """Controller options of a trial: no deadline (results must not depend on the machine)."""
    return {"max_time": NO_DEADLINE, **({} if max_iter is None else {"max_iter": max_iter})}


def _contraction(chart: Chart, row: dict, steps: int) -> float:
    """Per-step contraction of rho over one trial (a study.run_sample row)."""
    dev = np.asarray(row["final_dev"], float)
    if not np.all(np.isfinite(dev)):
        return 2.0
    rho0, rhok = chart.norm(np.asarray(row["start"], float) - chart.d), chart.norm(dev)
    if not rho0 > 0:
        return 0.0
    return float((max(rhok, 1e-300) / rho0) ** (1.0 / steps))


# ----------------------------------------------------------------------------- search
class _Problem:
    """log10-weights theta <-> (q, r) over the free weights of the spec (tune_state /
    tune_input): the q_i of the degree-1 coordinates (r_i = 1, the directions the inputs move
    directly) and one r shared by the inputs.  The higher-degree coordinates, reached only
    through brackets of those motions, keep q_i = 1 (only ratios of weights matter): what
    decides whether a finite horizon stalls is how much moving in the easy directions costs
    against the progress it buys in the hard ones -- the pattern of the paper's examples,
    and it keeps the search at n_u + 1 dimensions for every vehicle."""

    def __init__(self, cost_spec, r_deg):
        self.q0 = tuple(cost_spec.state_weights)
        self.r0 = tuple(cost_spec.input_weights)
        self.tq, self.tr = cost_spec.tune_state, cost_spec.tune_input
        self.n, self.m = len(self.q0), len(self.r0)
        self.iq = [i for i in range(self.n) if int(r_deg[i]) == 1] if self.tq else []
        self.bounds = [LOG_Q] * len(self.iq) + ([LOG_R] if self.tr else [])

    def weights(self, theta) -> tuple:
        q = list(self.q0)
        for k, i in enumerate(self.iq):
            q[i] = float(10.0 ** theta[k])
        r = [float(10.0 ** theta[-1])] * self.m if self.tr else list(self.r0)
        return tuple(q), tuple(r)

    def start(self):
        th = [math.log10(self.q0[i]) for i in self.iq]
        if self.tr:
            th.append(math.log10(self.r0[0]))
        return np.clip(th, [b[0] for b in self.bounds], [b[1] for b in self.bounds])


def search(package, chart: Chart, problem: _Problem, engine, *, dt: float, seed: int,
           budget: float, progress: bool, max_iter: int | None = None):
    """Differential evolution over the problem's log-weights, GENERATIONS generations (the
    budget stops it after the generation in which it ran out).  Returns (samples, the
    candidates to validate [(objective, theta, contractions)]: the VALIDATE_BEST best and the
    prior, evaluations, budget_hit)."""
    from scipy.optimize import differential_evolution

    samples = sphere_samples(chart.r, seed)
    starts = [chart.state(z, TRIAL_SCALE) for z in samples]
    seen: dict = {}
    t0 = time.monotonic()
    state = {"hit": False}
    bar = None
    if progress:
        import sys
        from tqdm import tqdm
        bar = tqdm(total=GENERATIONS + 1, desc="tuning weights", unit="generation", leave=False,
                   disable=not sys.stderr.isatty())

    def evaluate_all(thetas):
        todo = [tuple(float(v) for v in th) for th in thetas]
        new = [th for th in dict.fromkeys(todo) if th not in seen]
        items = [(k, tuple(x0.tolist()), problem.weights(th))
                 for th in new for k, x0 in enumerate(starts)]
        rows = engine.map(run_sample, items, package=package, duration=TRIAL_STEPS * dt,
                          options=_trial_options(max_iter), tol=VALIDATION_TOL) if items else []
        for k, th in enumerate(new):
            mine = rows[k * len(starts):(k + 1) * len(starts)]
            cs = [_contraction(chart, row, TRIAL_STEPS) for row in mine]
            # worst direction first; the mean breaks ties between equally bad worst cases
            seen[th] = (max(cs) + 1e-3 * float(np.mean(cs)), cs)
        return [seen[th][0] for th in todo]

    def workers(_func, population):
        return evaluate_all(list(population))

    def callback(*_args, **_kw):
        if bar is not None:
            bar.update(1)
        if time.monotonic() - t0 > budget:
            state["hit"] = True
            return True
        return False

    prior = tuple(float(v) for v in problem.start())
    evaluate_all([prior])
    if problem.bounds:
        differential_evolution(lambda th: evaluate_all([th])[0], problem.bounds, seed=seed,
                               popsize=POPSIZE, maxiter=GENERATIONS, x0=problem.start(),
                               init="halton", polish=False, tol=0.0, atol=0.0,
                               updating="deferred", workers=workers, callback=callback)
    if bar is not None:
        bar.close()
    ranked = sorted(((v[0], th, v[1]) for th, v in seen.items()), key=lambda e: (e[0], e[1]))
    # the validated ones: the best by contraction, and the prior (the search must not lose it)
    chosen = ranked[:VALIDATE_BEST]
    if all(th != prior for _, th, _ in chosen):
        chosen.append((seen[prior][0], prior, seen[prior][1]))
    return samples, chosen, len(seen), state["hit"]


def admissible(spec, domain, x) -> bool:
    """x lies where the controller may start: strictly inside state_bounds and path_constraints,
    inside the domain and its rows (what the runtime checks with statuses 5 and 8)."""
    import sympy as sp

    from ..derive.domain import DOMAIN_TOL
    for i, (lo, hi) in enumerate(spec.state_bounds):
        if not lo < x[i] < hi:
            return False
    at = dict(zip(spec.state_symbols, (sp.Float(v) for v in x)))
    for pc in spec.path_constraints:
        if not pc.lower < float(pc.expr.subs(at)) < pc.upper:
            return False
    if domain is not None:
        if any(not float(m.subs(at)) > DOMAIN_TOL for m in domain.margins):
            return False
        if any(not float(g.subs(at)) >= lower for g, lower in domain.rows):
            return False
    return True


def validation_starts(spec, domain) -> tuple:
    """d + VALIDATION_OFFSET e_i along every state axis, both signs; an offset that leaves the
    admissible set (state_bounds, path_constraints, the domain: a loop from there cannot
    move) is halved until the start is admissible, at most VALIDATION_HALVINGS times, else
    the start is left out."""
    d = np.array(spec.setpoint_float, float)
    starts = []
    for i in range(spec.n_x):
        for sgn in (1.0, -1.0):
            off = VALIDATION_OFFSET
            for _ in range(VALIDATION_HALVINGS + 1):
                x0 = d.copy()
                x0[i] += sgn * off
                if admissible(spec, domain, x0):
                    starts.append(tuple(x0.tolist()))
                    break
                off /= 2
    return tuple(starts)


def validate(package, spec, weights, engine, max_iter: int | None = None,
             domain=None) -> tuple:
    """Closed loops from validation_starts(spec, domain) over VALIDATION_TIME s with the
    weights: ((start, final max deviation), ...)."""
    starts = validation_starts(spec, domain)
    rows = engine.map(run_sample, [(k, x0, weights) for k, x0 in enumerate(starts)],
                      package=package, duration=VALIDATION_TIME, options=_trial_options(max_iter),
                      tol=VALIDATION_TOL)
    out = []
    for x0, row in zip(starts, rows):
        dev = np.asarray(row["final_dev"], float)
        out.append((x0, float(np.max(np.abs(dev))) if np.all(np.isfinite(dev)) else math.inf))
    return tuple(out)


# ----------------------------------------------------------------------------- cache
def cache_dir() -> Path:
    """$NHMPC_CACHE_DIR, else $XDG_CACHE_HOME/nhmpc-codegen, else ~/.cache/nhmpc-codegen."""
    env = os.environ.get("NHMPC_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "nhmpc-codegen"


def spec_hash(spec, seed: int) -> str:
    """What the tuned weights depend on: the vehicle, setpoint, bounds, horizon and cost
    structure, the explicit weights, the tuner's settings -- not the name or the backend."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        pkg = version("nhmpc-codegen")
    except PackageNotFoundError:
        pkg = "source"
    c = spec.cost
    key = {
        "states": list(spec.states), "inputs": list(spec.inputs),
        "G": [[str(spec.G[i, j]) for j in range(spec.n_u)] for i in range(spec.n_x)],
        "setpoint": [str(v) for v in spec.setpoint],
        "input_bounds": [list(map(float, b)) for b in spec.input_bounds],
        "state_bounds": [list(map(float, b)) for b in spec.state_bounds] if spec.state_bounds else [],
        "mpc": [float(spec.mpc.sampling_time), int(spec.mpc.horizon), int(spec.mpc.substeps)],
        "solver": [int(spec.solver.max_iter), float(spec.solver.tol)],
        "cost": [c.type, str(c.degree), None if c.tune_state else list(c.state_weights),
                 None if c.tune_input else list(c.input_weights)],
        "tuner": [TUNER_VERSION, pkg, seed, TRIAL_SCALE, TRIAL_STEPS, TRIAL_MAX_ITER, EXTRA_SAMPLES, LOG_Q,
                  LOG_R, POPSIZE, GENERATIONS, VALIDATION_OFFSET, VALIDATION_TIME, VALIDATION_TOL],
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def _load_cached(path: Path):
    try:
        return Tuning.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _store(path: Path, tuning: Tuning) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp-{os.getpid()}")
        tmp.write_text(json.dumps(tuning.as_dict(), indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        pass        # a read-only cache only costs a re-tune next time


# ----------------------------------------------------------------------------- entry point
def _build_trial_controller(spec, cost, outdir: Path, funcs=None) -> list:
    """The controller the trials run: the spec's OCP on the riccati backend (the same NLP as
    ipopt's, ~15x faster per step), built with make, from the prebuilt stage functions
    ``funcs`` if given.  Returns its stage functions."""
    from ..emit.codegen import generate
    tspec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend="riccati"))
    funcs = generate(tspec, cost, outdir, funcs=funcs)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "-s", "-j2", "-C", str(outdir), f"lib{spec.name}.so"],
                       capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"building the tuning controller failed:\n{r.stdout}{r.stderr}")
    return funcs


def tune_weights(spec, cost, *, budget: float = 120.0, seed: int = 0, engine=None,
                 progress: bool = True, use_cache: bool = True, funcs=None) -> Tuning:
    """Weights for the spec's omitted ones (spec.cost.tune_state / tune_input) for the
    tailored ``cost`` of design.derive; see the module docstring.  ``funcs``: the stage
    functions ocp.stage_functions(spec, cost) if the caller has built them already (the
    weights are run-time parameters of them, so the same functions serve the trials and the
    final controller: cli.generate_outdir builds them once)."""
    path = cache_dir() / f"tune-{spec_hash(spec, seed)}.json"
    if use_cache:
        hit = _load_cached(path)
        if hit is not None:
            return dataclasses.replace(hit, cached=True)
    from .engine import ControllerPackage, Engine
    t0 = time.monotonic()
    problem = _Problem(spec.cost, cost.chart.r)
    with tempfile.TemporaryDirectory(prefix="nhmpc-tune-") as tmp:
        funcs = _build_trial_controller(spec, cost, Path(tmp), funcs=funcs)
        package = ControllerPackage.from_outdir(tmp)
    chart = Chart(spec, cost, funcs)
    own = engine is None
    eng = Engine(progress=progress) if own else engine
    try:
        samples, ranked, evals, hit = search(package, chart, problem, eng,
                                             dt=float(spec.mpc.sampling_time), seed=seed,
                                             budget=budget, progress=progress,
                                             max_iter=TRIAL_MAX_ITER)
        best = None
        for obj, th, cs in ranked:      # fewest failed validation loops, then the smallest
            w = problem.weights(th)     # worst deviation, then the best contraction
            val = validate(package, spec, w, eng, max_iter=TRIAL_MAX_ITER, domain=cost.domain)
            ok = all(dev <= VALIDATION_TOL for _, dev in val)
            score = (sum(dev > VALIDATION_TOL for _, dev in val), max(dev for _, dev in val), obj)
            if best is None or score < best[0]:
                best = (score, w, obj, cs, val, ok)
            if ok:
                break
    finally:
        if own:
            eng.close()
    _, (q, r), obj, cs, val, ok = best
    tuning = Tuning(state_weights=q, input_weights=r, worst_contraction=float(max(cs)),
                    contraction=tuple(float(c) for c in cs), samples=samples,
                    trial_scale=TRIAL_SCALE, trial_steps=TRIAL_STEPS, evaluations=evals,
                    seconds=round(time.monotonic() - t0, 3), validation=val, validated=ok,
                    budget_hit=hit, seed=seed)
    if use_cache and not hit:
        _store(path, tuning)
    return tuning
