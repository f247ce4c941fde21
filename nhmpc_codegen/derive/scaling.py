"""Stage 5b: the dilation chart the OCP is solved in (scale-invariant NLP).

The paper writes the OCP eq:mpc_optprob_specific "in the privileged coordinates": the
actual dynamics, expressed in z.  The nilpotent approximation eq:system_approx is
homogeneous under the dilation delta_lambda (z_i -> lambda^{r_i} z_i, u_j -> lambda^{s_j} u_j,
eq:MPC_cost -> lambda^d), so near the setpoint the OCP looks the same at every scale
if it is written in

    z_hat_i = z_i / rho^{r_i},   u_hat_j = u_j / rho^{s_j},   cost / rho^d,

with rho a homogeneous norm of z(x_0) chosen per solve by the runtime.  This module
carries what the OCP needs for that: the exact, polynomial chart between the
deviation xi = x - d and z (Bellaiche's map eq:Trafo1Bellaiche / eq:Trafo2Bellaiche
and its triangular inverse), checked symbolically, and the dilation degrees (r, s, d).
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .nilpotent import NilpotentApproximation
from .privileged import DerivationBug, PrivilegedCoordinates


@dataclass(frozen=True)
class DilationChart:
    r: tuple                       # dilation degrees of z (the weights), ints
    s: tuple                       # dilation degrees of u, ints
    A_T: sp.Matrix                 # xi = x - d = A^T y (eq:Trafo1Bellaiche); entries may hold d
    A_T_inv: sp.Matrix             # y = A^{-T} xi
    z_of_y: tuple                  # eq:Trafo2Bellaiche, polynomials in y_symbols
    y_of_z: tuple                  # its exact triangular inverse, polynomials in z_symbols
    y_symbols: tuple
    z_symbols: tuple
    setpoint_symbols: tuple        # run-time setpoint symbols in A_T / z_of_y, else ()


def dilation_chart(pc: PrivilegedCoordinates, na: NilpotentApproximation,
                   setpoint_symbols: tuple = ()) -> DilationChart:
    n = len(pc.z)
    ys = sp.symbols(f"y1:{n + 1}", real=True)
    zs = sp.symbols(f"z1:{n + 1}", real=True)
    A_T_inv = pc.A_T.inv(method="LU")
    if setpoint_symbols:
        A_T_inv = A_T_inv.applyfunc(sp.trigsimp)
    chart = DilationChart(r=tuple(int(v) for v in na.r), s=tuple(int(v) for v in na.s),
                          A_T=pc.A_T, A_T_inv=A_T_inv, z_of_y=tuple(pc.z_of_y),
                          y_of_z=tuple(pc.y_of_z), y_symbols=ys, z_symbols=zs,
                          setpoint_symbols=tuple(setpoint_symbols))
    verify_inverse(chart)
    return chart


def verify_inverse(chart: DilationChart) -> None:
    """z(y(z)) == z exactly (polynomial identity); raises DerivationBug otherwise."""
    back = [sp.expand(e.subs(dict(zip(chart.y_symbols, chart.y_of_z)), simultaneous=True))
            for e in chart.z_of_y]
    for j, (bj, zj) in enumerate(zip(back, chart.z_symbols)):
        if sp.expand(bj - zj) != 0:
            raise DerivationBug(f"inverse of the privileged coordinates failed: z{j + 1}(y(z)) = {bj}")
