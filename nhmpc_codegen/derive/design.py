"""The whole derivation, spec -> Design (emit/report.py serialises it: design.json, report.md).

    spec --lie_algebra--> LieAlgebraAtSetpoint --privileged--> PrivilegedCoordinates
         --nilpotent--> NilpotentApproximation --cost--> StageCost (+ witness)
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .domain import Domain, check_setpoint_in_domain, vehicle_domain
from .cost import StageCost, quadratic_cost, tailored_cost
from .lie_algebra import LieAlgebraAtSetpoint, lie_algebra_at_setpoint
from .nilpotent import NilpotentApproximation, nilpotent_approximation
from .privileged import PrivilegedCoordinates, privileged_coordinates
from .scaling import dilation_chart
from .spec import VehicleSpec
from .symmetry import detect_planar_symmetry, lift, reduced_setpoint
from .witness import QuadraticWitnesses, quadratic_witnesses


@dataclass(frozen=True)
class Design:
    spec: VehicleSpec
    lie: LieAlgebraAtSetpoint
    privileged: PrivilegedCoordinates
    nilpotent: NilpotentApproximation
    tailored: StageCost            # eq:MPC_cost (always derived, for the report)
    cost: StageCost                # what the controller uses: tailored or quadratic (spec.cost.type)
    witnesses: QuadraticWitnesses
    domain: Domain                 # where G(x) is finite (domain.py)
    tuning: object = None          # tune.Tuning when nhmpc-gen chose the weights
    actuated: object = None        # actuators.ActuatedSystem for a spec with `actuators:`
                                   # (then lie .. witnesses are the kinematic vehicle's, and
                                   # tailored / cost those of the extended system)

    @property
    def controller_spec(self) -> VehicleSpec:
        """The system the OCP and the C code are generated from: the spec, or for a spec
        with `actuators:` its extended system (states x then w, with drift)."""
        return self.spec if self.actuated is None else self.actuated.spec


def weights_source(design: Design) -> str:
    """'spec' (explicit), 'tuned' (study/tuning.py chose the omitted ones) or 'prior' (omitted, not
    tuned: --derive-only or --tune-budget 0; spec.prior_weights)."""
    if not design.spec.cost.auto_weights:
        return "spec"
    return "tuned" if design.tuning is not None else "prior"


def with_tuned_weights(design: Design, tuning) -> Design:
    """The design with the tuner's weights in the spec's cost and in both stage costs."""
    q, r = tuple(tuning.state_weights), tuple(tuning.input_weights)
    spec = dataclasses.replace(design.spec, cost=dataclasses.replace(
        design.spec.cost, state_weights=q, input_weights=r))
    tailored = dataclasses.replace(design.tailored, state_weights=q, input_weights=r)
    cost = tailored if design.cost.type == "tailored" else design.cost
    actuated = design.actuated
    if actuated is not None:     # issue 36: the extended system's spec carries them too
        actuated = dataclasses.replace(actuated, spec=dataclasses.replace(
            actuated.spec, cost=dataclasses.replace(actuated.spec.cost, state_weights=q,
                                                    input_weights=r)))
    return dataclasses.replace(design, spec=spec, tailored=tailored, cost=cost, tuning=tuning,
                               actuated=actuated)


def derive(spec: VehicleSpec) -> Design:
    if spec.actuators:
        return _derive_actuated(spec)
    domain = vehicle_domain(spec)
    check_setpoint_in_domain(spec, domain)
    sym = detect_planar_symmetry(spec) if spec.runtime_setpoint else None
    if sym is not None:
        # z(x; d) = z'(g_d^-1 x; g_d^-1 d): derive at the reduced setpoint, then lift (symmetry.py)
        reduced = dataclasses.replace(spec, setpoint=reduced_setpoint(spec, sym))
        lie = lie_algebra_at_setpoint(reduced)
        pc = lift(privileged_coordinates(reduced, lie), sym, spec)
    else:
        lie = lie_algebra_at_setpoint(spec)
        pc = privileged_coordinates(spec, lie)
    # a run-time setpoint's approximation is reported at the nominal d (the origin); the
    # cost only needs (r, s), i.e. the weights, which do not depend on d
    na = nilpotent_approximation(spec, lie, pc.at(dict(zip(spec.setpoint, spec.nominal_setpoint)))
                                 if spec.runtime_setpoint else pc)
    chart = dilation_chart(pc, na, spec.setpoint_symbols)
    # both costs carry this derivation's domain: the OCP's <name>_domain (ocp.stage_functions)
    # is built from it, not from a second derivation
    tailored = tailored_cost(spec, pc.z, na.r, na.s, regularity=pc.frame_determinant, chart=chart,
                             domain=domain)
    cost = tailored if spec.cost.type == "tailored" else \
        quadratic_cost(spec, chart=chart, regularity=pc.frame_determinant, domain=domain)
    return Design(spec=spec, lie=lie, privileged=pc, nilpotent=na, tailored=tailored, cost=cost,
                  witnesses=quadratic_witnesses(spec), domain=domain)


def _derive_actuated(spec: VehicleSpec) -> Design:
    """issue 36: Sec. 3's derivation for the kinematic vehicle (velocities as inputs), then
    the extended system's weights, homogeneous approximation and tailored cost
    (actuators.py); the chart is (z(x), w).  Run-time setpoints are refused by the spec."""
    from .actuators import actuated_system, check_cost_homogeneity, extended_chart, kinematic_spec
    kin = kinematic_spec(spec)
    domain = vehicle_domain(kin)
    check_setpoint_in_domain(kin, domain)
    lie = lie_algebra_at_setpoint(kin)
    pc = privileged_coordinates(kin, lie)
    na = nilpotent_approximation(kin, lie, pc)
    witnesses = quadratic_witnesses(kin)
    act = actuated_system(spec, pc, na, witnesses)
    chart = extended_chart(dilation_chart(pc, na, ()), act.r[spec.n_x:])
    coords = tuple(pc.z) + tuple(act.z_symbols[spec.n_x:])
    tailored = tailored_cost(act.spec, coords, act.r, act.s, regularity=pc.frame_determinant,
                             chart=chart, domain=domain)
    check_cost_homogeneity(tailored, act.z_symbols, act.u_symbols, act.r, act.s)
    cost = tailored if spec.cost.type == "tailored" else \
        quadratic_cost(act.spec, chart=chart, regularity=pc.frame_determinant, domain=domain)
    return Design(spec=spec, lie=lie, privileged=pc, nilpotent=na, tailored=tailored, cost=cost,
                  witnesses=witnesses, domain=domain, actuated=act)
