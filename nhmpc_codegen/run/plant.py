"""The plant's imperfections that nhmpc-sim and nhmpc-study put into the loop (issue 20): an
input delay (the plant applies each input late) and plant parameters other than the
controller's (the same vehicle, built from its spec with some parameters changed).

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


def parse_plant_params(text: str) -> dict:
    """``--plant-param NAME=VALUE[,NAME=VALUE..]`` -> {name: value} (values as in --x0)."""
    from ..derive.expressions import parse_expression
    out = {}
    for k, part in enumerate(text.split(",")):
        name, eq, value = part.partition("=")
        name = name.strip()
        if not eq or not name or not value.strip():
            raise ValueError(f"--plant-param[{k}]: expected NAME=VALUE, got {part.strip()!r}")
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

    def __init__(self, spec_text: str, overrides: dict, label: str = "--spec"):
        self.spec_text, self.overrides, self.label = spec_text, dict(overrides), label
        self.spec = _spec_with(spec_text, self.overrides, label)
        self._step = None

    def __getstate__(self):
        return {"spec_text": self.spec_text, "overrides": self.overrides, "label": self.label}

    def __setstate__(self, state):
        self.__init__(state["spec_text"], state["overrides"], state["label"])

    def _build(self):
        import casadi as ca
        from ..emit.ocp import to_casadi
        spec = self.spec
        x = ca.SX.sym("x", spec.n_x)
        u = ca.SX.sym("u", spec.n_u)
        h = ca.SX.sym("h")
        syms = {s: x[i] for i, s in enumerate(spec.states)}
        G = spec.G
        f = lambda xx: ca.substitute(  # noqa: E731
            ca.vertcat(*[sum((to_casadi(G[i, j], syms) * u[j] for j in range(spec.n_u)), ca.SX(0))
                         for i in range(spec.n_x)]), x, xx)
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        return ca.Function("plant_step", [x, u, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    def __call__(self, x, u, h):
        if self._step is None:
            self._step = self._build()
        return np.asarray(self._step(x, u, h), dtype=float).reshape(-1)


def _spec_with(spec_text: str, overrides: dict, label: str):
    import yaml
    from ..derive.spec import parse_spec, spec_from_dict
    base = parse_spec(spec_text)          # the spec as written (SpecError if invalid)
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


def plant_spec(outdir, spec_path) -> tuple:
    """(path, label) of the spec a --plant-param plant is built from: ``--spec`` if given, else
    the OUTDIR's own copy (emit.outdir.SPEC_FILE, written by nhmpc-gen).  An OUTDIR from an
    nhmpc-gen before that has none: one line naming --spec."""
    from pathlib import Path
    from ..emit.outdir import SPEC_FILE
    if spec_path is not None:
        return Path(spec_path), "--spec"
    path = Path(outdir) / SPEC_FILE
    if not path.is_file():
        raise ValueError(f"--plant-param needs --spec SPEC.yaml, the spec {outdir} was generated "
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
    base = parse_spec(text)
    meta = controller.meta
    G = [[str(base.G[i, j]) for j in range(base.n_u)] for i in range(base.n_x)]
    if (base.name != controller.name or tuple(base.states) != tuple(controller.states)
            or tuple(base.inputs) != tuple(controller.inputs) or ("G" in meta and G != meta["G"])):
        where = f"{label}: {path}" if label != str(path) else str(path)
        raise ValueError(f"{where} is not the spec {controller.outdir} was generated from "
                         f"(name, states, inputs or G(x) differ)")
    return ParamPlant(text, overrides)
