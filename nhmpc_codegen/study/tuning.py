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
   does not see input bounds and long manoeuvres; the validation does);
5. if none parks from every start, a wider search (_wider) moves one log-weight of the best
   at a time, in a wider box, validating from the failing starts first; what still fails is
   named start by start, with its final deviation per state (failed_starts_text).

The budget (``--tune-budget``) is kept: it counts from the start of tune_weights, the trial
build and the engine's start included, and before every expensive step (a generation of the
search, the validation of a candidate) the tuner projects the step's cost from the seconds
per closed-loop step it measured so far (Budget) and stops when the step would end after the
deadline.  The first trial (the prior) always runs.  A search cut so is marked (``cut``,
``budget``, ``cut_note``: what was left out).

Deterministic: the samples, the search and the trials are seeded and use no wall-clock
deadline, so the same spec gives the same weights; only a search cut by the budget
(``cut``) depends on the machine.  Results, cut ones included, are cached by a hash of the
spec without its weights (``cache_dir()``), so a rebuild does not re-tune (``retune`` /
``nhmpc-gen --retune`` forces a new search).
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

TUNER_VERSION = 2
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
# when none of them parks from every validation start: the wider search moves one log-weight at
# a time (the first weights first) by these decades, in a wider box, WIDER_ROUNDS times
WIDER_STEPS = (1.0, 2.0, -1.0)
WIDER_ROUNDS = 2
LOG_Q_WIDE = (-12.0, 4.0)
LOG_R_WIDE = (-14.0, 2.0)
NO_DEADLINE = 1e6           # max_time for trials: results must not depend on the machine
TRIAL_MAX_ITER = 60         # iterations per trial solve (bad candidates would burn the spec's cap)
# the trial controller's CasADi C at -O1: half the compile time of -O2 (the underwater vehicle's
# 1 MB of it: 15 s instead of 29 s of CPU) for ~5 % more per step, the same IEEE operations
TRIAL_FUNCS_CFLAGS = "-Wno-unused-parameter -O1"
# before the first validation is measured, a validation step is projected at this many trial
# steps (validation starts are farther from d than the trials': more iterations per solve)
VALIDATION_STEP_FACTOR = 2.0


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
    validation: tuple               # ((start, final max deviation, per state), ...) of the chosen weights
    validated: bool                 # every validation loop reached VALIDATION_TOL
    cut: bool = False               # the budget cut the search (cut_note says where)
    budget: float | None = None     # the budget that cut it (s), None if not cut
    cut_note: str = ""              # what the cut left out, e.g. "after the first trial"
    validations: int = 0            # candidates validated (the wider search's included)
    validation_time: float = VALIDATION_TIME    # s per validation loop
    validation_tol: float = VALIDATION_TOL      # max-norm deviation that counts as parked
    wider: int = 0                  # of which in the wider search (none parked everywhere before)
    cached: bool = False
    seed: int = 0

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["samples"] = [list(s) for s in self.samples]
        d["validation"] = [{"start": list(s), "final_deviation": v, "deviation": list(per)}
                           for s, v, per in self.validation]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Tuning":
        d = dict(d)
        d["state_weights"] = tuple(d["state_weights"])
        d["input_weights"] = tuple(d["input_weights"])
        d["contraction"] = tuple(d["contraction"])
        d["samples"] = tuple(tuple(s) for s in d["samples"])
        d["validation"] = tuple((tuple(v["start"]), v["final_deviation"], tuple(v["deviation"]))
                                for v in d["validation"])
        return cls(**d)


@dataclass(frozen=True)
class Progress:
    """Where tune_weights is, for its ``on_progress`` callback (nhmpc-gen's progress line on a
    terminal): ``stage`` "build" (the trial controller), "search" (``done`` of ``total``
    generations, the prior's trial as generation 0), "validation" (``done`` of ``total``
    candidates) or "wider" (``done`` candidates of the wider search, ``total`` None);
    ``best``: the worst per-step contraction of the best candidate so far (None before the first
    trial); ``seconds_left``: of the budget."""
    stage: str
    done: int
    total: int | None
    best: float | None
    seconds_left: float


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


# ----------------------------------------------------------------------------- budget
class Budget:
    """The tuner's clock: ``seconds`` from its creation.  ``allows(kind, steps)``: a map of
    ``steps`` closed-loop steps of ``kind`` ("trial" or "validation"), projected at the seconds
    per step measured so far (``record``), ends before the deadline.  ``clock``: the time
    source (time.monotonic; a test may pass its own to check the logic deterministically)."""

    def __init__(self, seconds: float, clock=time.monotonic):
        self.seconds = float(seconds)
        self._clock = clock
        self.t0 = clock()
        self.rate: dict = {}          # kind -> measured seconds per closed-loop step
        self.note = ""                # the first cut: what was left out

    def now(self) -> float:
        return self._clock()

    def elapsed(self) -> float:
        return self._clock() - self.t0

    def left(self) -> float:
        return max(self.seconds - self.elapsed(), 0.0)

    def record(self, kind: str, steps: int, started: float) -> None:
        """A map of ``steps`` steps of ``kind`` that began at ``started`` (now()) has ended."""
        if steps > 0:
            self.rate[kind] = max(self._clock() - started, 0.0) / steps

    def projected(self, kind: str, steps: int) -> float:
        rate = self.rate.get(kind)
        if rate is None:
            rate = self.rate.get("trial", 0.0) * (VALIDATION_STEP_FACTOR if kind == "validation" else 1.0)
        return rate * steps

    def allows(self, kind: str, steps: int, reserve: float = 0.0) -> bool:
        """Projected to end (with ``reserve`` s kept for later steps) within the budget."""
        return self.elapsed() + self.projected(kind, steps) + reserve <= self.seconds

    def cut(self, note: str) -> None:
        if not self.note:
            self.note = note

    @property
    def was_cut(self) -> bool:
        return bool(self.note)


class _Cut(Exception):
    """Raised inside the search's population evaluation when the budget cuts a generation."""


# ----------------------------------------------------------------------------- search
class _Problem:
    """log10-weights theta <-> (q, r) over the free weights of the spec (tune_state /
    tune_input): the q_i of the degree-1 coordinates (r_i = 1, the directions the inputs move
    directly) and one r shared by the inputs.  The higher-degree coordinates, reached only
    through brackets of those motions, keep q_i = 1 (only ratios of weights matter): what
    decides whether a finite horizon stalls is how much moving in the easy directions costs
    against the progress it buys in the hard ones -- the pattern of the paper's examples,
    and it keeps the search at n_u + 1 dimensions for every vehicle."""

    def __init__(self, cost_spec, r_deg, tied=()):
        self.q0 = tuple(cost_spec.state_weights)
        self.r0 = tuple(cost_spec.input_weights)
        self.tq, self.tr = cost_spec.tune_state, cost_spec.tune_input
        self.n, self.m = len(self.q0), len(self.r0)
        # with `actuators:` (issue 36) the velocity w_k (state i) is weighted like the input j
        # it replaces, q_i = r_j (tied: (i, j) pairs; the construction gives w_k the input's
        # dilation weight): the search keeps its n_u + 1 dimensions
        self.tied = tuple(tied) if self.tq else ()
        skip = {i for i, _ in self.tied}
        self.iq = [i for i in range(self.n) if int(r_deg[i]) == 1 and i not in skip] \
            if self.tq else []
        self.bounds = [LOG_Q] * len(self.iq) + ([LOG_R] if self.tr else [])

    def weights(self, theta) -> tuple:
        q = list(self.q0)
        for k, i in enumerate(self.iq):
            q[i] = float(10.0 ** theta[k])
        r = [float(10.0 ** theta[-1])] * self.m if self.tr else list(self.r0)
        for i, j in self.tied:
            q[i] = r[j]
        return tuple(q), tuple(r)

    def start(self):
        th = [math.log10(self.q0[i]) for i in self.iq]
        if self.tr:
            th.append(math.log10(self.r0[0]))
        return np.clip(th, [b[0] for b in self.bounds], [b[1] for b in self.bounds])


def trials(package, chart: Chart, starts, weights, engine, *, dt: float, budget: Budget,
           max_iter: int | None, warm_up: bool = False) -> list:
    """The trials of each candidate (q, r) of ``weights`` from the sphere's ``starts``:
    [(objective, contractions), ...]; the objective is the worst contraction, the mean
    breaking ties between equally bad worst cases.  ``warm_up`` (the first trial): two maps,
    the budget's rate from the second only (the first also starts the workers' imports and
    loads the controller, which later maps do not pay for); the same rows either way."""
    items = [(k, tuple(x0.tolist()), w) for w in weights for k, x0 in enumerate(starts)]
    cut = len(items) // 2 if warm_up and len(items) >= 4 else 0
    rows = []
    for part in (items[:cut], items[cut:]):
        if not part:
            continue
        started = budget.now()
        rows += engine.map(run_sample, part, package=package, duration=TRIAL_STEPS * dt,
                           options=_trial_options(max_iter), tol=VALIDATION_TOL)
        budget.record("trial", len(part) * TRIAL_STEPS, started)
    out = []
    for k in range(len(weights)):
        cs = [_contraction(chart, row, TRIAL_STEPS) for row in rows[k * len(starts):(k + 1) * len(starts)]]
        out.append((max(cs) + 1e-3 * float(np.mean(cs)), cs))
    return out


def search(package, chart: Chart, problem: _Problem, engine, *, dt: float, seed: int,
           budget: Budget, max_iter: int | None = None, validation_steps: int = 0,
           on_progress=None):
    """Differential evolution over the problem's log-weights, GENERATIONS generations after
    the prior's trial.  Before each generation the budget must allow its trials plus one
    validation (``validation_steps`` closed-loop steps, kept for tune_weights), else the
    search stops there (budget.cut).  ``on_progress(Progress)`` after the prior's trial and
    each generation.  Returns (samples, the candidates to validate [(objective, theta,
    contractions)]: the VALIDATE_BEST best and the prior, evaluations)."""
    samples = sphere_samples(chart.r, seed)
    starts = [chart.state(z, TRIAL_SCALE) for z in samples]
    seen: dict = {}
    generation = [0]

    def report():
        if on_progress is not None:
            on_progress(Progress("search", generation[0], GENERATIONS + 1,
                                 min(max(v[1]) for v in seen.values()), budget.left()))

    def evaluate_all(thetas, check=True, warm_up=False):
        todo = [tuple(float(v) for v in th) for th in thetas]
        new = [th for th in dict.fromkeys(todo) if th not in seen]
        steps = len(new) * len(starts) * TRIAL_STEPS
        if check and not budget.allows("trial", steps,
                                       reserve=budget.projected("validation", validation_steps)):
            budget.cut("after the first trial" if generation[0] == 0 else
                       f"after {generation[0]} of {GENERATIONS + 1} generations of the search")
            raise _Cut
        for th, value in zip(new, trials(package, chart, starts, [problem.weights(th) for th in new],
                                         engine, dt=dt, budget=budget, max_iter=max_iter,
                                         warm_up=warm_up)):
            seen[th] = value
        return [seen[th][0] for th in todo]

    def workers(_func, population):
        out = evaluate_all(list(population))
        generation[0] += 1
        report()
        return out

    prior = tuple(float(v) for v in problem.start())
    evaluate_all([prior], check=False, warm_up=True)       # the first trial always runs
    report()
    # the first generation (POPSIZE members per dimension, the prior among them) checked here
    # too, before SciPy's optimizer and its quasi-random init are imported and set up
    first = (POPSIZE * len(problem.bounds) - 1) * len(starts) * TRIAL_STEPS
    if problem.bounds and not budget.allows(
            "trial", first, reserve=budget.projected("validation", validation_steps)):
        budget.cut("after the first trial")
    elif problem.bounds:
        from scipy.optimize import differential_evolution
        try:
            differential_evolution(lambda th: evaluate_all([th])[0], problem.bounds, seed=seed,
                                   popsize=POPSIZE, maxiter=GENERATIONS, x0=problem.start(),
                                   init="halton", polish=False, tol=0.0, atol=0.0,
                                   updating="deferred", workers=workers)
        except _Cut:
            pass
    ranked = sorted(((v[0], th, v[1]) for th, v in seen.items()), key=lambda e: (e[0], e[1]))
    # the validated ones: the best by contraction, and the prior (the search must not lose it)
    chosen = ranked[:VALIDATE_BEST]
    if all(th != prior for _, th, _ in chosen):
        chosen.append((seen[prior][0], prior, seen[prior][1]))
    return samples, starts, chosen, len(seen)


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
             domain=None, starts=None) -> tuple:
    """Closed loops from ``starts`` (default validation_starts(spec, domain)) over
    VALIDATION_TIME s with the weights: ((start, final max deviation, final deviation per
    state), ...); a loop that left the finite numbers has deviation inf."""
    if starts is None:
        starts = validation_starts(spec, domain)
    rows = engine.map(run_sample, [(k, x0, weights) for k, x0 in enumerate(starts)],
                      package=package, duration=VALIDATION_TIME, options=_trial_options(max_iter),
                      tol=VALIDATION_TOL)
    out = []
    for x0, row in zip(starts, rows):
        dev = np.asarray(row["final_dev"], float)
        ok = bool(np.all(np.isfinite(dev)))
        out.append((tuple(x0), float(np.max(np.abs(dev))) if ok else math.inf,
                    tuple(float(abs(v)) if math.isfinite(v) else math.inf for v in dev)))
    return tuple(out)


def failed_starts_text(tuning: Tuning, spec) -> str:
    """Which validation starts of the chosen weights do not park: each start (the state it is
    offset in), its final deviation per state, how far over VALIDATION_TOL, and which spec
    fields the user can set.  "" when every start parks."""
    names = list(spec.states)
    if not tuning.validation:
        return ("the chosen weights are not validated (the budget left no time for a "
                "validation loop): give --tune-budget more seconds, or set cost.state_weights "
                "and cost.input_weights in the spec")
    d = np.array(spec.setpoint_float, float)
    bad = [(x0, dev, per) for x0, dev, per in tuning.validation if not dev <= VALIDATION_TOL]
    if not bad:
        return ""
    parts = []
    for x0, dev, per in bad:
        moved = [f"{names[i]} = {v:.4g}" for i, v in enumerate(x0) if v != d[i]] or ["d"]
        far = [f"{names[i]} {v:.1e}" for i, v in enumerate(per) if not v <= VALIDATION_TOL]
        over = "diverged" if not math.isfinite(dev) else f"{dev / VALIDATION_TOL:.3g}x the tolerance"
        parts.append(f"from {', '.join(moved)}: final deviation {', '.join(far)} ({over})")
    fmt = lambda v: ", ".join(f"{x:.3g}" for x in v)  # noqa: E731
    said = lambda tuned: "tuned" if tuned else "from the spec"  # noqa: E731
    return (f"{len(bad)} of {len(tuning.validation)} validation starts do not park within "
            f"{VALIDATION_TIME:g} s to {VALIDATION_TOL:g}: " + "; ".join(parts)
            + f"; you can set cost.state_weights (now [{fmt(tuning.state_weights)}], "
            f"{said(spec.cost.tune_state)}; e.g. 10x larger on the states that stay off), "
            f"cost.input_weights (now [{fmt(tuning.input_weights)}], {said(spec.cost.tune_input)}), "
            f"a longer mpc.horizon (now {int(spec.mpc.horizon)}), wider input_bounds, or "
            "state_bounds that keep those starts out")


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
                  LOG_R, POPSIZE, GENERATIONS, VALIDATION_OFFSET, VALIDATION_TIME, VALIDATION_TOL,
                  WIDER_STEPS, WIDER_ROUNDS, LOG_Q_WIDE, LOG_R_WIDE, TRIAL_FUNCS_CFLAGS],
    }
    if getattr(spec, "drift", ()):   # the extended system of `actuators:` (only then)
        key["drift"] = [str(e) for e in spec.drift]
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
def _build_trial_controller(spec, cost, outdir: Path, funcs=None, meanwhile=None) -> list:
    """The controller the trials run: the spec's OCP on the riccati backend (the same NLP as
    ipopt's, ~15x faster per step), built with make, from the prebuilt stage functions
    ``funcs`` if given, their C at TRIAL_FUNCS_CFLAGS.  ``meanwhile()`` (e.g. the engine's
    start) runs while make compiles.  Returns its stage functions."""
    from ..emit.codegen import generate
    tspec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend="riccati"))
    funcs = generate(tspec, cost, outdir, funcs=funcs)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    with subprocess.Popen(["make", "-s", "-j2", "-C", str(outdir), f"lib{spec.name}.so",
                           f"FUNCS_CFLAGS={TRIAL_FUNCS_CFLAGS}"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          env=env) as proc:
        try:
            if meanwhile is not None:
                meanwhile()
        finally:
            out, _ = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"building the tuning controller failed:\n{out}")
    return funcs


def _wider(best, problem: _Problem, starts, per_start: int, run, score, count, budget: Budget,
           contraction):
    """No candidate of the search parks from every validation start: move one log-weight of
    the best at a time (the first weights first) by WIDER_STEPS decades within the wider box
    (LOG_Q_WIDE, LOG_R_WIDE), WIDER_ROUNDS rounds from the best so far.  A move is validated
    from the starts the best fails first; only one that does better there is validated from
    the others, and it replaces the best if its full score is better.  Stops when every start
    parks or the budget (budget.cut) says so.  ``run(weights, starts)``: one validation;
    ``contraction(weights)``: its trials (objective, contractions)."""
    box = [LOG_Q_WIDE] * len(problem.iq) + ([LOG_R_WIDE] if problem.tr else [])
    tried = set()
    for _ in range(WIDER_ROUNDS):
        center = best[1]
        moved = False
        for j in range(len(center)):
            for step in WIDER_STEPS:
                th = list(center)
                th[j] = float(min(max(center[j] + step, box[j][0]), box[j][1]))
                th = tuple(th)
                if th == tuple(center) or th in tried:
                    continue
                tried.add(th)
                val0 = best[5]
                failing = [x0 for x0, dev, _ in val0 if not dev <= VALIDATION_TOL]
                if not budget.allows("validation", len(failing) * per_start):
                    budget.cut(f"in the wider search after {count['wider']} candidates")
                    return best
                w = problem.weights(th)
                count["wider"] += 1
                first = run(w, failing)
                before = [(x0, dev, per) for x0, dev, per in val0 if not dev <= VALIDATION_TOL]
                if score(first, 0.0)[:2] >= score(before, 0.0)[:2]:
                    continue                          # no better where the best fails
                rest = [x0 for x0, dev, _ in val0 if dev <= VALIDATION_TOL]
                if rest and not budget.allows("validation", len(rest) * per_start):
                    budget.cut(f"in the wider search after {count['wider']} candidates")
                    return best
                got = {tuple(v[0]): v for v in first + (run(w, rest) if rest else ())}
                val = tuple(got[tuple(x0)] for x0 in starts)
                obj, cs = contraction(w)
                if score(val, obj) < best[0]:
                    ok = all(dev <= VALIDATION_TOL for _, dev, _ in val)
                    best = (score(val, obj), th, w, obj, cs, val, ok)
                    moved = True
                    if ok:
                        return best
        if not moved:
            break
    return best


def tune_weights(spec, cost, *, budget: float = 120.0, seed: int = 0, engine=None,
                 progress: bool = True, use_cache: bool = True, retune: bool = False,
                 funcs=None, clock=time.monotonic, on_progress=None) -> Tuning:
    """Weights for the spec's omitted ones (spec.cost.tune_state / tune_input) for the
    tailored ``cost`` of design.derive; see the module docstring.  ``funcs``: the stage
    functions ocp.stage_functions(spec, cost) if the caller has built them already (the
    weights are run-time parameters of them, so the same functions serve the trials and the
    final controller: cli.generate_outdir builds them once).  ``budget``: seconds for all of
    it, kept (Budget); ``retune``: search even if the cache holds a result (and store the
    new one); ``use_cache`` False: neither read nor write the cache.  ``progress``: the
    engine's task bars on a terminal; ``on_progress(Progress)``: called as the tuner goes (the
    trial build, each generation, each validation; never for a cached result)."""
    clock_budget = Budget(budget, clock)
    tied = ()
    if spec.actuators:   # issue 36: the trials, validations and weights are the extended system's
        from ..derive.actuators import controller_spec
        tied = tuple((spec.n_x + k, spec.inputs.index(a.input))
                     for k, a in enumerate(spec.actuators))
        spec = controller_spec(spec)
    path = cache_dir() / f"tune-{spec_hash(spec, seed)}.json"
    if use_cache and not retune:
        hit = _load_cached(path)
        if hit is not None:
            return dataclasses.replace(hit, cached=True)
    from .engine import ControllerPackage, Engine
    problem = _Problem(spec.cost, cost.chart.r, tied)
    own = engine is None
    engines = [] if own else [engine]
    count = {"validations": 0, "wider": 0}
    best = None     # (score, theta, weights, objective, contractions, validation, ok)

    def report(stage, done, total):
        if on_progress is not None:
            on_progress(Progress(stage, done, total, None if best is None else float(max(best[4])),
                                 clock_budget.left()))
    try:
        report("build", 0, 1)
        with tempfile.TemporaryDirectory(prefix="nhmpc-tune-") as tmp:
            # the engine's workers start while make compiles the trial controller
            funcs = _build_trial_controller(
                spec, cost, Path(tmp), funcs=funcs,
                meanwhile=(lambda: engines.append(Engine(progress=progress))) if own else None)
            package = ControllerPackage.from_outdir(tmp)
        eng = engines[0]
        chart = Chart(spec, cost, funcs)
        starts = validation_starts(spec, cost.domain)
        val_steps = len(starts) * int(math.ceil(VALIDATION_TIME / float(spec.mpc.sampling_time) - 1e-9))
        samples, sphere, ranked, evals = search(package, chart, problem, eng,
                                                dt=float(spec.mpc.sampling_time), seed=seed,
                                                budget=clock_budget, max_iter=TRIAL_MAX_ITER,
                                                validation_steps=val_steps, on_progress=on_progress)
        per_start = val_steps // max(len(starts), 1)

        def run(w, subset):
            count["validations"] += 1
            started = clock_budget.now()
            val = validate(package, spec, w, eng, max_iter=TRIAL_MAX_ITER, starts=subset)
            clock_budget.record("validation", len(subset) * per_start, started)
            if count["wider"]:
                report("wider", count["wider"], None)
            return val

        def score(val, obj):     # fewest failed loops, then the smallest worst deviation
            return (sum(dev > VALIDATION_TOL for _, dev, _ in val), max(dev for _, dev, _ in val), obj)

        for k, (obj, th, cs) in enumerate(ranked):
            if not clock_budget.allows("validation", val_steps):
                clock_budget.cut("before validating any candidate" if k == 0 else
                                 f"after validating {k} of {len(ranked)} candidates")
                break
            w = problem.weights(th)
            val = run(w, starts)
            ok = all(dev <= VALIDATION_TOL for _, dev, _ in val)
            if best is None or score(val, obj) < best[0]:
                best = (score(val, obj), th, w, obj, cs, val, ok)
            report("validation", k + 1, len(ranked))
            if ok:
                break
        if best is not None and not best[-1]:
            best = _wider(best, problem, starts, per_start, run, score, count, clock_budget,
                          lambda w: trials(package, chart, sphere, [w], eng,
                                           dt=float(spec.mpc.sampling_time), budget=clock_budget,
                                           max_iter=TRIAL_MAX_ITER)[0])
        if best is None:            # nothing validated: the best contraction, unvalidated
            obj, th, cs = ranked[0]
            best = (None, th, problem.weights(th), obj, cs, (), False)
    finally:
        if own and engines:
            engines[0].close()
    _, _, (q, r), obj, cs, val, ok = best
    cut = clock_budget.was_cut
    tuning = Tuning(state_weights=q, input_weights=r, worst_contraction=float(max(cs)),
                    contraction=tuple(float(c) for c in cs), samples=samples,
                    trial_scale=TRIAL_SCALE, trial_steps=TRIAL_STEPS, evaluations=evals,
                    seconds=round(clock_budget.elapsed(), 3), validation=val, validated=ok,
                    cut=cut, budget=float(budget) if cut else None, cut_note=clock_budget.note,
                    validations=count["validations"], wider=count["wider"], seed=seed)
    if use_cache:
        _store(path, tuning)
    return tuning
