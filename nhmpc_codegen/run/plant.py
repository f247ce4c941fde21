"""The plant's imperfections that nhmpc-sim and nhmpc-study put into the loop (issue 20): an
input delay (the plant applies each input late) and plant parameters other than the
controller's (the same vehicle, built from its spec with some parameters changed); and
(issue 36) velocities that follow the commands with a first-order lag (PlantLag).

Input delay D = n dt + f (0 <= f < dt): the input computed from the state at t_k acts over
[t_k + D, t_{k+1} + D); inputs before the first one are 0.  So the plant's interval
[t_k, t_{k+1}) applies u_{k-n-1} over [t_k, t_k + f) and u_{k-n} over the rest, the
plant's ``sub`` substeps of an interval shared out as ceil(sub f / dt) (at least 1, at most
sub - 1) and the rest: the C demo's --delay does exactly this (templates/demo.c.j2).
"""
from __future__ import annotations

import math

import numpy as np

from ..derive.expressions import SpecError


def delay_pieces(delay: float, dt: float) -> tuple:
    """D = n dt + f as (n, f); a remainder within 1e-9 dt of 0 counts as none (the same
    arithmetic as emit.codegen.delay_pieces and the C demo)."""
    n = int(math.floor(delay / dt + 1e-9))
    f = delay - n * dt
    if f < 1e-9 * dt:
        f = 0.0
    return n, f


def plant_pieces(delay: float, dt: float, sub: int) -> tuple:
    """(n, f, sub_a): the delay's whole intervals, its fraction, and the substeps of the
    fraction's piece (0 without a fraction)."""
    n, f = delay_pieces(delay, dt)
    sub_a = 0
    if f > 0.0:
        sub_a = min(max(int(math.ceil(sub * f / dt - 1e-9)), 1), sub - 1)
    return n, f, sub_a


class DelayLine:
    """The inputs a delayed plant still has to apply: ``push(u)`` at every sample, then
    ``pieces()`` = [(u, seconds, substeps), ...] for the coming interval."""

    def __init__(self, delay: float, dt: float, sub: int, nu: int):
        if sub < 2 and delay_pieces(delay, dt)[1] > 0.0:
            raise ValueError("a fractional --delay needs --plant-substeps >= 2")
        self.delay, self.dt, self.sub = float(delay), float(dt), int(sub)
        self.n, self.f, self.sub_a = plant_pieces(self.delay, self.dt, self.sub)
        self.hist = [np.zeros(nu) for _ in range(self.n + 2)]   # hist[j] = u_{k-j}

    def push(self, u) -> None:
        self.hist = [np.asarray(u, float).copy()] + self.hist[:-1]

    def pieces(self) -> list:
        if self.f > 0.0:
            return [(self.hist[self.n + 1], self.f, self.sub_a),
                    (self.hist[self.n], self.dt - self.f, self.sub - self.sub_a)]
        return [(self.hist[self.n], self.dt, self.sub)]


def _assignments(text: str, flag: str, shape: str) -> list:
    """``flag``'s ``NAME=VALUE[,NAME=VALUE..]`` -> [(entry, name, value text), ...]; ValueError
    naming the entry by its index where it is not of ``shape`` (e.g. "NAME=VALUE")."""
    out = []
    for k, part in enumerate(text.split(",")):
        name, eq, value = part.partition("=")
        name = name.strip()
        if not eq or not name or not value.strip():
            raise ValueError(f"{flag}[{k}]: expected {shape}, got {part.strip()!r}")
        out.append((part.strip(), name, value))
    return out


def parse_plant_params(text: str) -> dict:
    """``--plant-param NAME=VALUE[,NAME=VALUE..]`` -> {name: value} (values as in --x0)."""
    from ..derive.expressions import parse_expression
    out = {}
    for _, name, value in _assignments(text, "--plant-param", "NAME=VALUE"):
        if name in out:
            raise ValueError(f"--plant-param: parameter {name!r} given twice")
        path = f"--plant-param.{name}"
        try:
            v = float(parse_expression(value, {}, path))
        except TypeError:
            raise SpecError(path, f"{value.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise SpecError(path, f"must be finite, got {value.strip()!r}")
        out[name] = v
    return out


class ParamPlant:
    """The vehicle of ``spec_text`` with the parameters ``overrides`` changed: one RK4 step
    ``plant(x, u, h)`` on its x' = G(x) u (CasADi, built on first use; picklable for Dask)."""

    def __init__(self, spec_text: str, overrides: dict, label: str = "--spec", lags=None):
        from ..derive.actuators import controller_spec
        self.spec_text, self.overrides, self.label = spec_text, dict(overrides), label
        self.lags = dict(lags or {})
        # a spec with `actuators:` (issue 36): the plant is its extended system (x, w), with
        # the lags ``lags`` (input: seconds) instead of the spec's where given
        self.spec = controller_spec(_spec_with(spec_text, self.overrides, label, self.lags))
        self._step = self._lag = None

    def __getstate__(self):
        return {"spec_text": self.spec_text, "overrides": self.overrides, "label": self.label,
                "lags": self.lags}

    def __setstate__(self, state):
        self.__init__(state["spec_text"], state["overrides"], state["label"], state.get("lags"))

    def _xdot(self):
        """(x, u, f) with f(xx, uu) = G(xx) uu as CasADi SX (both plants' RK4 stages)."""
        import casadi as ca
        from ..emit.ocp import vehicle_xdot
        spec = self.spec
        x = ca.SX.sym("x", spec.n_x)
        u = ca.SX.sym("u", spec.n_u)
        xdot = vehicle_xdot(spec, {s: x[i] for i, s in enumerate(spec.states)}, u)
        f = lambda xx, uu: ca.substitute(xdot, ca.vertcat(x, u), ca.vertcat(xx, uu))  # noqa: E731
        return x, u, f

    def _build(self):
        import casadi as ca
        x, u, f = self._xdot()
        h = ca.SX.sym("h")
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        return ca.Function("plant_step", [x, u, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    def _build_lag(self):
        """One RK4 step of x' = G(x) w(t) with w given at the step's start, middle and end
        (PlantLag: the velocities of a lagging drive)."""
        import casadi as ca
        x, w0, f = self._xdot()
        wm = ca.SX.sym("w_half", w0.numel())
        w1 = ca.SX.sym("w_end", w0.numel())
        h = ca.SX.sym("h")
        k1 = f(x, w0)
        k2 = f(x + h / 2 * k1, wm)
        k3 = f(x + h / 2 * k2, wm)
        k4 = f(x + h * k3, w1)
        return ca.Function("plant_lag_step", [x, w0, wm, w1, h],
                           [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    def __call__(self, x, u, h):
        if self._step is None:
            self._step = self._build()
        return np.asarray(self._step(x, u, h), dtype=float).reshape(-1)

    def lag_step(self, x, w, w_half, w_end, h):
        if self._lag is None:
            self._lag = self._build_lag()
        return np.asarray(self._lag(x, w, w_half, w_end, h), dtype=float).reshape(-1)


def _spec_with(spec_text: str, overrides: dict, label: str, lags=None):
    import yaml
    from ..derive.spec import parse_spec, spec_from_dict
    base = parse_spec(spec_text)          # the spec as written (SpecError if invalid)
    if lags:                              # issue 36: the lags of the spec's actuators replaced
        data = yaml.safe_load(spec_text)
        for u, tau in lags.items():
            data["actuators"][u] = {"lag": float(tau)}
        spec_text = yaml.safe_dump(data)
        if not overrides:
            return spec_from_dict(data)
    params = dict(base.parameters)
    for name in overrides:
        if name not in params:
            known = ", ".join(params) or "none"
            raise ValueError(f"--plant-param: {name!r} is not a parameter of {base.name} "
                             f"(parameters: {known})")
    data = yaml.safe_load(spec_text)
    data["parameters"] = {**data.get("parameters", {}), **overrides}
    try:
        return spec_from_dict(data)
    except SpecError as exc:
        raise ValueError(f"--plant-param: the plant's spec is invalid: {exc}") from None


def plant_spec(outdir, spec_path, flag: str = "--plant-param") -> tuple:
    """(path, label) of the spec a --plant-param (or ``flag``) plant is built from: ``--spec``
    if given, else the OUTDIR's own copy (emit.outdir.SPEC_FILE, written by nhmpc-gen).  An
    OUTDIR from an nhmpc-gen before that has none: one line naming --spec."""
    from pathlib import Path
    from ..emit.outdir import SPEC_FILE
    if spec_path is not None:
        return Path(spec_path), "--spec"
    path = Path(outdir) / SPEC_FILE
    if not path.is_file():
        raise ValueError(f"{flag} needs --spec SPEC.yaml, the spec {outdir} was generated "
                         f"from ({outdir} has no {SPEC_FILE}: an older nhmpc-gen generated it)")
    return path, str(path)


def plant_for(controller, spec_path, overrides: dict, label: str = "--spec") -> ParamPlant:
    """The plant for ``controller`` with ``overrides``, from the spec it was generated from
    (checked: same name, states, inputs and G(x) with the spec's own parameters); ``label``
    names the spec's source in errors (plant_spec)."""
    from pathlib import Path
    from ..derive.spec import parse_spec
    path = Path(spec_path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{label}: cannot read {path}: {exc.strerror or exc}") from None
    from ..derive.actuators import controller_spec
    base = controller_spec(parse_spec(text))   # with `actuators:` its extended system (x, w)
    meta = controller.meta
    G = [[str(base.G[i, j]) for j in range(base.n_u)] for i in range(base.n_x)]
    if (base.name != controller.name or tuple(base.states) != tuple(controller.states)
            or tuple(base.inputs) != tuple(controller.inputs) or ("G" in meta and G != meta["G"])):
        where = f"{label}: {path}" if label != str(path) else str(path)
        raise ValueError(f"{where} is not the spec {controller.outdir} was generated from "
                         f"(name, states, inputs or G(x) differ)")
    return ParamPlant(text, overrides)


# ------------------------------------------------- issue 36: a plant whose velocities lag
def parse_plant_lag(text: str, inputs, name: str = "the vehicle") -> dict:
    """``--plant-lag NAME=SECONDS[,NAME=SECONDS..]`` -> {input: tau} (values as in --x0);
    ValueError, one line naming --plant-lag and the entry, for a malformed entry, an input
    ``inputs`` lacks, one given twice, a tau negative or not finite."""
    from ..derive.expressions import parse_expression
    out = {}
    for entry, key, value in _assignments(text, "--plant-lag", "INPUT=SECONDS"):
        if key not in inputs:
            raise ValueError(f"--plant-lag {entry!r}: {key!r} is not an input of {name} "
                             f"(inputs: {', '.join(inputs)})")
        if key in out:
            raise ValueError(f"--plant-lag {entry!r}: input {key!r} given twice")
        try:
            tau = float(parse_expression(value, {}, f"--plant-lag.{key}"))
        except TypeError:
            raise ValueError(f"--plant-lag {entry!r}: {value.strip()!r} is not a number") from None
        except SpecError as exc:
            raise ValueError(f"--plant-lag {entry!r}: {exc.message}") from None
        if not math.isfinite(tau):
            raise ValueError(f"--plant-lag {entry!r}: the lag must be finite")
        if tau < 0:
            raise ValueError(f"--plant-lag {entry!r}: the lag must be >= 0 seconds, got {tau:g}")
        out[key] = tau
    return out


class PlantLag:
    """The plant's velocities w follow the commanded inputs u with a first-order lag per
    input: x' = G(x) w, w' = (u - w)/tau (tau = 0: w = u, no lag), w(0) = ``w0`` (0 by
    default; an input without lag ignores it and starts from the 0 every input is before the
    first one).  ``taus``: one tau per input, in the controller's order.  ``model``: a
    ParamPlant of the vehicle (its G(x), with any --plant-param parameters), needed when a
    tau is > 0.

    Between two samples the command is piecewise constant (one piece, or two with a
    fractional --delay), so w has the exact solution w(t + s) = u + (w(t) - u) e^(-s/tau);
    x is integrated over the plant's own substeps by RK4 on x' = G(x) w(t), w taken at each
    stage's time (t, t + h/2, t + h).  With every tau = 0 the plant is the one without a
    lag, step for step the same arithmetic (sim.simulate does not call this class then)."""

    def __init__(self, taus, model=None, w0=None):
        self.taus = np.asarray(taus, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.taus)) or np.any(self.taus < 0):
            raise ValueError(f"plant lag: every tau must be finite and >= 0, got {self.taus}")
        self.model = model
        self.w0 = np.zeros(self.taus.size) if w0 is None else \
            np.asarray(w0, dtype=float).reshape(-1).copy()
        if self.w0.size != self.taus.size:
            raise ValueError(f"plant lag: w0 needs {self.taus.size} entries, got {self.w0.size}")
        if self.active and model is None:
            raise ValueError("plant lag: a tau > 0 needs the vehicle's model (a ParamPlant)")

    @property
    def active(self) -> bool:
        """Some input lags (tau > 0)."""
        return bool(np.any(self.taus > 0))

    def start(self) -> np.ndarray:
        """w(0): w0 for the lagging inputs, 0 for the others."""
        return np.where(self.taus > 0, self.w0, 0.0)

    def velocity(self, w, u, s) -> np.ndarray:
        """w after s seconds of the command u held from w (exact)."""
        lag = self.taus > 0
        decay = np.exp(-s / np.where(lag, self.taus, 1.0))
        return np.where(lag, u + (w - u) * decay, u)

    def substep(self, x, w, u, h) -> tuple:
        """(x, w) after h seconds of the command u held: one RK4 step of x' = G(x) w(t)."""
        u = np.asarray(u, dtype=float)
        w_half, w_end = self.velocity(w, u, h / 2), self.velocity(w, u, h)
        return self.model.lag_step(x, w, w_half, w_end, h), w_end

    def interval(self, x, w, pieces, fine=None) -> tuple:
        """(x, w) after one sampling interval: ``pieces`` = [(u, seconds, substeps), ...] as
        DelayLine.pieces() gives them (or [(u, dt, sub)] without a delay); every substep's x is
        appended to ``fine`` if given."""
        for u, span, m in pieces:
            for _ in range(m):
                x, w = self.substep(x, w, u, span / m)
                if fine is not None:
                    fine.append(x)
        return x, w

    def describe(self, inputs) -> str:
        return ", ".join(f"{n} tau = {t:g} s" for n, t in zip(inputs, self.taus))


class ModelLag:
    """--plant-lag for a controller generated with `actuators:` (issue 36): its plant is its
    own extended model x' = G(x) w, w' = (u - w)/tau with the lags ``taus`` (by input) in
    place of the spec's, ``plant`` a ParamPlant of it (sim.simulate steps it by RK4 on
    (x, w) like any other plant model).  ``model_taus``: the spec's lags, for the summary."""

    def __init__(self, plant: ParamPlant, taus: dict, model_taus: dict):
        self.plant, self.taus, self.model_taus = plant, dict(taus), dict(model_taus)

    def describe(self, inputs) -> str:
        return ", ".join(f"{n} tau = {self.taus[n]:g} s (the controller's model: "
                         f"{self.model_taus[n]:g} s)" for n in inputs if n in self.taus)


def model_lag_for(controller, text: str, spec_path, label: str, overrides: dict) -> ModelLag:
    """ModelLag of --plant-lag ``text`` for a controller with actuators, from the spec it was
    generated from; ValueError (one line naming --plant-lag) for an input without a lag in the
    spec (an acceleration input or a direct one) or a tau that is not > 0."""
    from pathlib import Path
    from ..derive.spec import parse_spec
    path = Path(spec_path)
    try:
        text_spec = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{label}: cannot read {path}: {exc.strerror or exc}") from None
    base = parse_spec(text_spec)
    model = {a.input: a.lag for a in base.actuators if a.kind == "lag"}
    given = parse_plant_lag(text, controller.inputs, controller.name)
    for u, tau in given.items():
        if u not in model:
            raise ValueError(f"--plant-lag {u}={tau:g}: {u!r} has no lag in the controller's "
                             f"actuators (lags: {', '.join(model) or 'none'}); its plant is "
                             f"the controller's own model")
        if not tau > 0:
            raise ValueError(f"--plant-lag {u}={tau:g}: the controller models {u}'s lag, the "
                             f"plant's must be > 0 seconds")
    plant_for(controller, path, {}, label)      # the same vehicle (name, states, G)
    return ModelLag(ParamPlant(text_spec, overrides, label, lags=given),
                    {u: given.get(u, t) for u, t in model.items()}, model)
