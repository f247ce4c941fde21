"""Python access to a generated controller (cffi ABI mode on OUTDIR/lib<name>.so)."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

STATUS_NAMES = ("ok", "acceptable", "max_iter", "timeout", "solver_failure", "invalid_input",
                "no_memory", "invalid_setpoint", "state_out_of_bounds")
OPTION_NAMES = ("max_iter", "tol", "max_time", "print_level", "zero_initial_guess")

_CDEF = """
typedef struct {{ int max_iter; double tol; double max_time; int print_level;
                  int zero_initial_guess; }} {n}_options;
typedef struct {{ int status; int fallback; int anytime; int iterations; double solve_ms; double value;
                  double plan_u[{pu}]; double plan_x[{px}]; double setpoint[{nx}]; }} {n}_stats;
typedef struct {n}_handle {n}_handle;
void {n}_default_options({n}_options *opt);
{n}_handle *{n}_create(const {n}_options *opt);
int {n}_solve({n}_handle *h, const double *x, double *u, {n}_stats *stats);
int {n}_prepare({n}_handle *h, const double *x0, double budget_s, {n}_stats *stats);
void {n}_reset({n}_handle *h);
void {n}_destroy({n}_handle *h);
int {n}_set_setpoint({n}_handle *h, const double *d);
void {n}_get_setpoint(const {n}_handle *h, double *d);
void {n}_plant_step(const double *x, const double *u, double dt, int substeps, double *x_next);
"""


@dataclass
class SolveStats:
    status: int
    status_name: str
    fallback: bool
    iterations: int
    solve_ms: float
    value: float
    plan_u: np.ndarray      # (H, nu)
    plan_x: np.ndarray      # (H+1, nx)
    setpoint: np.ndarray = None   # the setpoint d this solve steered to
    anytime: bool = False   # the applied plan is the cut solve's rolled-out iterate


def read_metadata(outdir) -> dict:
    """controller.json (written by codegen.generate), refined by design.json if present."""
    outdir = Path(outdir)
    meta = json.loads((outdir / "controller.json").read_text(encoding="utf-8"))
    design = outdir / "design.json"
    if design.exists():
        d = json.loads(design.read_text(encoding="utf-8"))
        for key in ("name", "states", "inputs", "setpoint"):
            if key in d:
                meta[key] = d[key]
    return meta


class Controller:
    """One MPC controller instance.  ``Controller(outdir, max_time=10.0)`` etc.

    Options: max_iter, tol, max_time (s), print_level, zero_initial_guess (bool).
    """

    def __init__(self, outdir, **option_overrides):
        import cffi

        self.outdir = Path(outdir)
        self.meta = read_metadata(self.outdir)
        self.name = n = self.meta["name"]
        self.states = tuple(self.meta["states"])
        self.inputs = tuple(self.meta["inputs"])
        self.nx, self.nu, self.H = len(self.states), len(self.inputs), int(self.meta["H"])
        self.dt = float(self.meta["dt"])
        self.substeps = int(self.meta.get("substeps", 1))
        self.setpoint = np.asarray(self.meta["setpoint"], dtype=float)
        self.bounds = np.asarray(self.meta["input_bounds"], dtype=float)
        unknown = set(option_overrides) - set(OPTION_NAMES)
        if unknown:
            raise TypeError(f"unknown controller option(s): {', '.join(sorted(unknown))}")
        self._ffi = ffi = cffi.FFI()
        ffi.cdef(_CDEF.format(n=n, pu=self.H * self.nu, px=(self.H + 1) * self.nx, nx=self.nx))
        self._lib = ffi.dlopen(str((self.outdir / f"lib{n}.so").resolve()))
        opt = ffi.new(f"{n}_options *")
        getattr(self._lib, f"{n}_default_options")(opt)
        for k, v in option_overrides.items():
            setattr(opt, k, int(v) if k in ("max_iter", "print_level", "zero_initial_guess") else float(v))
        self.options = {k: getattr(opt, k) for k in OPTION_NAMES}
        self._solve = getattr(self._lib, f"{n}_solve")
        self._h = getattr(self._lib, f"{n}_create")(opt)
        if self._h == ffi.NULL:
            raise RuntimeError(f"{n}_create failed (invalid options?)")
        self._x = ffi.new("double[]", self.nx)
        self._u = ffi.new("double[]", self.nu)
        self._xn = ffi.new("double[]", self.nx)
        self._st = ffi.new(f"{n}_stats *")

    def solve(self, x):
        """One MPC step: returns (u, SolveStats)."""
        if self._h is None:
            raise RuntimeError("controller is closed")
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self.nx:
            raise ValueError(f"expected {self.nx} state values, got {x.size}")
        for i in range(self.nx):
            self._x[i] = x[i]
        self._solve(self._h, self._x, self._u, self._st)
        st, ffi = self._st, self._ffi
        u = np.frombuffer(ffi.buffer(self._u, 8 * self.nu), dtype=float).copy()
        plan_u = np.frombuffer(ffi.buffer(st.plan_u), dtype=float).copy().reshape(self.H, self.nu)
        plan_x = np.frombuffer(ffi.buffer(st.plan_x), dtype=float).copy().reshape(self.H + 1, self.nx)
        name = STATUS_NAMES[st.status] if 0 <= st.status < len(STATUS_NAMES) else "unknown"
        return u, SolveStats(status=int(st.status), status_name=name, fallback=bool(st.fallback),
                             anytime=bool(st.anytime),
                             iterations=int(st.iterations), solve_ms=float(st.solve_ms),
                             value=float(st.value), plan_u=plan_u, plan_x=plan_x,
                             setpoint=np.array([st.setpoint[i] for i in range(self.nx)]))

    def prepare(self, x0, budget: float = 10.0) -> int:
        """The first-solve budget (<name>_prepare): a cold solve from x0 with ``budget``
        seconds before the loop starts; it warm-starts the first solve(x0).  Returns its status."""
        if self._h is None:
            raise RuntimeError("controller is closed")
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.nx:
            raise ValueError(f"expected {self.nx} state values, got {x0.size}")
        buf = self._ffi.new("double[]", [float(v) for v in x0])
        return int(getattr(self._lib, f"{self.name}_prepare")(self._h, buf, float(budget), self._ffi.NULL))

    def plant_step(self, x, u, dt=None, substeps=None):
        """The library's reference plant: RK4 on x' = G(x) u (bit-identical to the C demo)."""
        dt = self.dt if dt is None else float(dt)
        substeps = 10 * self.substeps if substeps is None else int(substeps)
        xa = self._ffi.new("double[]", [float(v) for v in np.asarray(x, float).reshape(-1)])
        ua = self._ffi.new("double[]", [float(v) for v in np.asarray(u, float).reshape(-1)])
        getattr(self._lib, f"{self.name}_plant_step")(xa, ua, dt, substeps, self._xn)
        return np.array([self._xn[i] for i in range(self.nx)])

    def set_setpoint(self, d):
        """Steer to a new setpoint d (``setpoint: runtime`` controllers; no rebuild).
        Raises ValueError if d is not finite or not a regular point (unchanged then)."""
        if self._h is None:
            raise RuntimeError("controller is closed")
        d = np.asarray(d, dtype=float).reshape(-1)
        if d.size != self.nx:
            raise ValueError(f"expected {self.nx} setpoint values, got {d.size}")
        buf = self._ffi.new("double[]", [float(v) for v in d])
        if getattr(self._lib, f"{self.name}_set_setpoint")(self._h, buf) != 0:
            kind = "a regular point" if self.meta.get("runtime_setpoint") else \
                f"this controller's fixed setpoint {list(self.setpoint)}"
            raise ValueError(f"setpoint {list(d)} rejected: must be finite and {kind}")
        self.setpoint = d.copy()

    def reset(self):
        if self._h is not None:
            getattr(self._lib, f"{self.name}_reset")(self._h)

    def close(self):
        if getattr(self, "_h", None) is not None:
            getattr(self._lib, f"{self.name}_destroy")(self._h)
            self._h = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
