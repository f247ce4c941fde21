"""Python access to a generated controller (cffi ABI mode on OUTDIR/lib<name>.so).

The C declarations, status and error tables and option names come from the "interface"
section of OUTDIR/controller.json, which codegen writes from the same data (interface.py)
that fills <name>.h: nothing here copies the C interface by hand."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..emit import interface as _interface

# this package's tables (interface.py); a Controller uses the ones recorded in its own
# OUTDIR/controller.json, i.e. those of the library it loads
STATUS_NAMES = {c.code: c.name for c in _interface.STATUSES}
OPTION_NAMES = tuple(f.name for f in _interface.OPTIONS)


class NotBuiltError(OSError):
    """OUTDIR was generated but lib<name>.so has not been built (run make -C OUTDIR)."""


# <name>_MAX_ABS_STATE (templates/vehicle.h.j2, NH_MAX_ABS_STATE): |x_i|, |d_i| and |x_i - d_i|
# above it are refused; below it any site's own frame is a state (the NLP sees only x - d)
MAX_ABS_STATE = 1e12

def _plain(v) -> str:
    """A vector as plain numbers: [0.5, 0.3, 0.785...] (repr of floats, not np.float64(...))."""
    return "[" + ", ".join(repr(float(x)) for x in np.asarray(v, dtype=float).reshape(-1)) + "]"


@dataclass(repr=False)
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
    x_pred: np.ndarray = None   # input_delay > 0: the predicted state the OCP started from
    at_rest: bool = False   # inside the parking tolerance: u = 0, no solve (spec `tolerance:`)
    x_hat: np.ndarray = None    # spec `noise:`: the filtered state the solve used

    def __repr__(self):  # compact: the plans are summarised by their shapes
        sp = "None" if self.setpoint is None else _plain(self.setpoint)
        return (f"SolveStats(status={self.status} ({self.status_name}), fallback={self.fallback}, "
                f"anytime={self.anytime}, "
                f"iterations={self.iterations}, solve_ms={self.solve_ms:.3f}, "
                f"value={self.value:.6g}, plan_u=<{'x'.join(map(str, self.plan_u.shape))}>, "
                f"plan_x=<{'x'.join(map(str, self.plan_x.shape))}>, setpoint={sp})")


def _without_repeats(poly: np.ndarray) -> np.ndarray:
    """The polygon without a vertex equal to the one before it (nor a last equal to the
    first, a closed ring): the same polygon, which shapely accepts and the C side refuses
    as touching itself (<name>_set_obstacles counts vertices, not points)."""
    keep = [i for i in range(len(poly)) if not np.array_equal(poly[i], poly[i - 1])]
    return poly[keep] if keep else poly[:1]


def read_metadata(outdir) -> dict:
    """controller.json (written by codegen.generate), refined by design.json if present."""
    outdir = Path(outdir)
    meta = json.loads((outdir / "controller.json").read_text(encoding="utf-8"))
    design = outdir / "design.json"
    if design.exists():
        d = json.loads(design.read_text(encoding="utf-8"))
        # with `actuators:` (issue 36) design.json's states are the vehicle's, the
        # controller's (x, then the velocities w) are controller.json's
        keys = ("name", "inputs") if "actuators" in d else ("name", "states", "inputs", "setpoint")
        for key in keys:
            if key in d:
                meta[key] = d[key]
    return meta


class Controller:
    """One MPC controller instance.  ``Controller(outdir, max_time=10.0)`` etc.

    Options: max_iter, tol, max_time (s), print_level, zero_initial_guess (bool); change
    them later with :meth:`set_options`.  Raises NotBuiltError if lib<name>.so is missing.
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
        # mpc.input_delay (s): <name>_solve predicts through it (controller.json has the key
        # only for a controller generated with a delay)
        self.input_delay = float(self.meta.get("input_delay", 0.0))
        # the spec's parking tolerance per state (None without `tolerance:`; stats.at_rest)
        tol = self.meta.get("tolerance")
        self.tolerance = None if tol is None else np.asarray(tol, dtype=float)
        # the spec's input rate limits per input, units per second (inf: none for that input;
        # None without `input_rate_bounds:`): <name>_solve keeps |u - u_last| <= rate * dt
        rates = self.meta.get("input_rate_bounds")
        self.rate_bounds = None if rates is None else np.array(
            [np.inf if r is None else float(r) for r in rates])
        # the spec's measurement noise per state (None without `noise:`; the C side filters)
        noise = self.meta.get("noise")
        self.noise = None if noise is None else np.asarray(noise, dtype=float)
        iface = self.meta.get("interface")
        if iface is None:
            raise NotBuiltError(f"{self.outdir}: controller.json has no C interface description "
                                "(generated by an older nhmpc-codegen): regenerate it")
        self.status_names = {int(k): v for k, v in iface["statuses"].items()}
        self._errors = {int(k): v for k, v in iface["errors"].items()}
        self._option_types = dict(iface["options"])
        self._check_options(option_overrides)
        lib = self.outdir / f"lib{n}.so"
        if not lib.is_file():
            raise NotBuiltError(f"{self.outdir}: controller not built: run make -C {self.outdir}")
        self._ffi = ffi = cffi.FFI()
        ffi.cdef(iface["cdef"])
        self._lib = ffi.dlopen(str(lib.resolve()))
        opt, self.options = self._options_struct(option_overrides)
        self._solve = getattr(self._lib, f"{n}_solve")
        self._h = getattr(self._lib, f"{n}_create")(opt)
        if self._h == ffi.NULL:
            raise RuntimeError(f"{n}_create failed (invalid options {self.options}?)")
        self._x = ffi.new("double[]", self.nx)
        self._u = ffi.new("double[]", self.nu)
        self._xn = ffi.new("double[]", self.nx)
        self._st = ffi.new(f"{n}_stats *")

    def _check_options(self, opts) -> None:
        unknown = set(opts) - set(self._option_types)
        if unknown:
            raise TypeError(f"unknown controller option(s): {', '.join(sorted(unknown))} "
                            f"(known: {', '.join(self._option_types)})")

    def _options_struct(self, changes, base=None):
        """A <name>_options struct: ``base`` (None: the spec's defaults) plus ``changes``."""
        opt = self._ffi.new(f"{self.name}_options *")
        if base is None:
            getattr(self._lib, f"{self.name}_default_options")(opt)
        else:
            for k, v in base.items():
                setattr(opt, k, v)
        for k, v in changes.items():
            setattr(opt, k, int(v) if self._option_types[k] == "int" else float(v))
        return opt, {k: getattr(opt, k) for k in self._option_types}

    def _live(self) -> None:
        """RuntimeError once the controller is closed (its C handle destroyed)."""
        if self._h is None:
            raise RuntimeError("controller is closed")

    @staticmethod
    def _vector(values, n: int, what: str) -> np.ndarray:
        """``values`` as a flat float array of length n (ValueError naming ``what`` otherwise)."""
        v = np.asarray(values, dtype=float).reshape(-1)
        if v.size != n:
            raise ValueError(f"expected {n} {what}, got {v.size}")
        return v

    def _doubles(self, v):
        """A C double[] copy of ``v`` for one call."""
        return self._ffi.new("double[]", [float(x) for x in np.asarray(v, float).reshape(-1)])

    def set_options(self, **changes) -> None:
        """Change options of the live controller (warm start kept), e.g.
        ``c.set_options(max_iter=2)``; the others keep their current values.
        Raises ValueError (controller unchanged) if the C side refuses them."""
        self._live()
        self._check_options(changes)
        opt, new = self._options_struct(changes, base=self.options)
        err = getattr(self._lib, f"{self.name}_set_options")(self._h, opt)
        if err != 0:
            raise ValueError(f"{self.name}_set_options: {self._errors.get(err, err)} "
                             f"({', '.join(f'{k}={v}' for k, v in changes.items())})")
        self.options = new

    def solve(self, x):
        """One MPC step: returns (u, SolveStats)."""
        self._live()
        x = self._vector(x, self.nx, "state values")
        for i in range(self.nx):
            self._x[i] = x[i]
        self._solve(self._h, self._x, self._u, self._st)
        st, ffi = self._st, self._ffi
        u = np.frombuffer(ffi.buffer(self._u, 8 * self.nu), dtype=float).copy()
        plan_u = np.frombuffer(ffi.buffer(st.plan_u), dtype=float).copy().reshape(self.H, self.nu)
        plan_x = np.frombuffer(ffi.buffer(st.plan_x), dtype=float).copy().reshape(self.H + 1, self.nx)
        name = self.status_names.get(int(st.status), "unknown")
        x_pred = (np.array([st.x_pred[i] for i in range(self.nx)]) if self.input_delay > 0
                  else None)
        return u, SolveStats(status=int(st.status), status_name=name, fallback=bool(st.fallback),
                             anytime=bool(st.anytime),
                             iterations=int(st.iterations), solve_ms=float(st.solve_ms),
                             value=float(st.value), plan_u=plan_u, plan_x=plan_x,
                             setpoint=np.array([st.setpoint[i] for i in range(self.nx)]),
                             x_pred=x_pred,
                             x_hat=(None if self.noise is None else
                                    np.array([st.x_hat[i] for i in range(self.nx)])),
                             at_rest=self.tolerance is not None and bool(st.at_rest))

    def prepare(self, x0, budget: float = 10.0) -> int:
        """The first-solve budget (<name>_prepare): a cold solve from x0 with ``budget``
        seconds before the loop starts; it warm-starts the first solve(x0).  Returns its status."""
        self._live()
        buf = self._doubles(self._vector(x0, self.nx, "state values"))
        return int(getattr(self._lib, f"{self.name}_prepare")(self._h, buf, float(budget), self._ffi.NULL))

    def plant_step(self, x, u, dt=None, substeps=None):
        """The library's reference plant: RK4 on x' = G(x) u (bit-identical to the C demo)."""
        dt = self.dt if dt is None else float(dt)
        substeps = 10 * self.substeps if substeps is None else int(substeps)
        plant = getattr(self._lib, f"{self.name}_plant_step")
        plant(self._doubles(x), self._doubles(u), dt, substeps, self._xn)
        return np.array([self._xn[i] for i in range(self.nx)])

    def set_setpoint(self, d):
        """Steer to a new setpoint d (``setpoint: runtime`` controllers; no rebuild).
        Raises ValueError, one line naming what is wrong, if d is not finite, beyond
        MAX_ABS_STATE, not a regular point or outside the rows (unchanged then)."""
        self._live()
        d = self._vector(d, self.nx, "setpoint values")
        for i, v in enumerate(d):
            if not np.isfinite(v):
                raise ValueError(f"setpoint {_plain(d)} rejected: d_{i + 1} = {v} is not finite")
            if abs(v) > MAX_ABS_STATE:
                raise ValueError(f"setpoint {_plain(d)} rejected: |d_{i + 1}| = {abs(v):g} exceeds "
                                 f"{MAX_ABS_STATE:g}, where a double's spacing is over 1e-4 (a "
                                 "tenth of the 1e-3 a vehicle parks to)")
        if getattr(self._lib, f"{self.name}_set_setpoint")(self._h, self._doubles(d)) != 0:
            kind = "a regular point" if self.meta.get("runtime_setpoint") else \
                f"this controller's fixed setpoint {_plain(self.setpoint)}"
            where = " inside the domain, state_bounds and path_constraints" \
                if self.meta.get("runtime_setpoint") else ""
            if self.has_obstacles and self.meta.get("runtime_setpoint"):
                where += ", with its footprint grown by the margin off the obstacles"
            raise ValueError(f"setpoint {_plain(d)} rejected: must be {kind}{where}")
        self.setpoint = d.copy()

    @property
    def has_obstacles(self) -> bool:
        """True for a controller generated with `obstacles:` (issue 34)."""
        return "obstacles" in self.meta

    def set_obstacles(self, obstacles) -> None:
        """The obstacles for the next solves (<name>_set_obstacles, issue 34): a list of
        simple polygons, each a (k, 2) array of vertices in the setpoint's coordinates,
        convex or not; [] removes them.  Raises ValueError, one line naming the obstacle and
        what is wrong (too many, too few or many vertices, not finite, not simple, meeting
        the footprint at the setpoint); the obstacles are unchanged then."""
        from .footprint import check_obstacles
        self._live()
        ob = self.meta.get("obstacles")
        if ob is None:
            raise RuntimeError(f"set_obstacles: {self.name} was generated without `obstacles:` "
                               "(its OCP has no obstacle rows)")
        polys = [_without_repeats(p) for p in check_obstacles(obstacles, ob["max"],
                                                                ob["max_vertices"])]
        n = len(polys)
        nv = self._ffi.new("int[]", max(1, n))
        xy = self._ffi.new("double[]", max(1, 2 * sum(len(p) for p in polys)))
        k = 0
        for i, p in enumerate(polys):
            nv[i] = len(p)
            for a, b in p:
                xy[k], xy[k + 1] = float(a), float(b)
                k += 2
        err = getattr(self._lib, f"{self.name}_set_obstacles")(self._h, n, nv, xy)
        if err != 0:
            name = self._errors.get(err, str(err))
            if name == "obstacle_at_setpoint":
                raise ValueError(f"obstacles rejected: the footprint at the setpoint "
                                 f"{_plain(self.setpoint)}, grown by its margin, meets one")
            raise ValueError(f"obstacles rejected ({name})")

    def route(self) -> np.ndarray:
        """The route prepare() found around the obstacles (<name>_route, issue 34): the states
        from the vehicle's progress along it to its end, an (n, nx) array; (0, nx) without a
        route (none found, none planned, a new setpoint since, or its last leg reached)."""
        self._live()
        if self.meta.get("obstacles") is None:
            return np.zeros((0, self.nx))
        fn = getattr(self._lib, f"{self.name}_route")
        n = int(fn(self._h, 0, self._ffi.NULL))
        buf = self._ffi.new("double[]", max(1, n * self.nx))
        fn(self._h, n, buf)
        return np.array([buf[i] for i in range(n * self.nx)]).reshape(n, self.nx)

    @property
    def weights(self) -> tuple:
        """The cost weights (q, r) of eq:MPC_cost the next solves use (<name>_get_weights)."""
        self._live()
        q = self._ffi.new("double[]", self.nx)
        r = self._ffi.new("double[]", self.nu)
        getattr(self._lib, f"{self.name}_get_weights")(self._h, q, r)
        return np.array(list(q)), np.array(list(r))

    def set_weights(self, state_weights, input_weights) -> None:
        """New cost weights q (one per state) and r (one per input) of eq:MPC_cost for the
        next solves, without a rebuild (<name>_set_weights; warm start kept).
        Raises ValueError (weights unchanged) on a wrong length or a weight not finite > 0."""
        self._live()
        q = np.asarray(state_weights, dtype=float).reshape(-1)
        r = np.asarray(input_weights, dtype=float).reshape(-1)
        if q.size != self.nx or r.size != self.nu:
            raise ValueError(f"expected {self.nx} state weights and {self.nu} input weights, "
                             f"got {q.size} and {r.size}")
        set_weights = getattr(self._lib, f"{self.name}_set_weights")
        err = set_weights(self._h, self._doubles(q), self._doubles(r))
        if err != 0:
            raise ValueError(f"weights rejected ({self._errors.get(err, err)}): q = {_plain(q)}, "
                             f"r = {_plain(r)}; every weight must be finite and > 0")

    @property
    def last_input(self) -> np.ndarray:
        """The input applied last (<name>_get_last_input): the previous solve's u, zero after
        create, or the one given to :meth:`set_last_input`; the next solve's input stays
        within rate_bounds * dt of it.  Only for a controller with input rate limits."""
        self._live()
        self._require_rates("last_input")
        u = self._ffi.new("double[]", self.nu)
        getattr(self._lib, f"{self.name}_get_last_input")(self._h, u)
        return np.array(list(u))

    def set_last_input(self, u) -> None:
        """Tell the controller which input the drive applies now (<name>_set_last_input,
        clipped to the input bounds), e.g. before the first solve of a vehicle that already
        moves: the next solve's input stays within rate_bounds * dt of it."""
        self._live()
        self._require_rates("set_last_input")
        getattr(self._lib, f"{self.name}_set_last_input")(
            self._h, self._doubles(self._vector(u, self.nu, "input values")))

    def _require_rates(self, what: str) -> None:
        if self.rate_bounds is None:
            raise RuntimeError(f"{what}: {self.name} has no input_rate_bounds (the C API has "
                               "no last input then)")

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
