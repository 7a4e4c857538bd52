"""The plant linearized at an equilibrium by CasADi's exact Jacobians (SPEC §5 ``pneucas linearize``).

Operating point (:func:`equilibrium`): piston at ``x_p``, at rest (``v_p = 0``), bristles relaxed
(``z = 0``), spool closed (``x_v = 0``, valve command inside the deadband, ``u_e = 0``), and
chamber pressures at which the piston force ``A1 P1 - A2 P2 - P_atm (A1 - A2)`` ((2.22) with two
areas, SPEC §6) is zero: ``P2 = P1 + kappa (P1 - P_atm)``, ``kappa = (A1 - A2)/A2``
(:func:`pneucas.params.balancing_pressure`; ``P2 = P1`` for a symmetric cylinder).  A closed
spool stops both mass flows (2.7), so (2.21) leaves the pressure *level* undetermined: every
balancing pair is an equilibrium.  The level taken is the cap side's §6.1 initial pressure
(``P1_0``, 305.9 kPa for the canonical set) unless ``pressure`` says otherwise.

Linearization (:func:`linearize`): ``dx/dt = A dx + B du_e``, ``y = C dx`` with

* the input ``u_e``, the valve command beyond the deadband (V).  The plant is affine in ``u_e``
  ((2.1) is the only equation it enters), so ``B = df/du`` anywhere on the linear branch beyond
  the deadband (slope 1) is exact; a linear model has no deadband and no +-u_max limit.
* friction as its presliding linearization: LuGre (3.10) at ``z = 0, v = 0`` gives
  ``z' = v`` and ``F_f = sigma0 z + (sigma1 + sigma2) v`` (the ``|v| z / g`` term vanishes
  to first order).
* the closed spool as a one-sided derivative.  The orifice flow switches at ``x_v = 0`` between
  supply and exhaust ((2.7): chamber 1 charges for ``A_v > 0`` and exhausts for ``A_v < 0``),
  so the flow gains differ on the two sides; ``direction = +1`` linearizes for an opening
  towards chamber 1 (``u_e > 0``, piston extending), ``-1`` for the other side.  The column of
  ``A`` in ``x_v`` is the Jacobian at ``x_v = direction * 1e-150 m`` (the flows are linear in
  ``A_v`` on each side, and the spool model (2.1) treats ``|x_v| < 1e-200 m`` as at rest, so the
  exact point 0 would give the spool no relaxation); every other column is taken at ``x_v = 0``.

The pneumatic stiffness of the double-acting cylinder is ``K_p = r (A1^2 P1/V1 + A2^2 P2/V2)``
(N/m; ``r A^2 (P1/V1 + P2/V2)`` for one area), and without friction the mechanical pair of
poles is ``+-j omega_n`` with ``omega_n^2 = K_p / M`` (:func:`natural_frequency`; derivation in
``docs/linearization.md``).  The plant is built with the file's ``flow_model``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .params import Params, balancing_pressure
from .plant import STATES, build_plant

__all__ = ["Linearization", "equilibrium", "linearize", "natural_frequency", "pneumatic_stiffness",
           "frequency_response", "bode_figure", "OUTPUTS", "NOTE"]

OUTPUTS = ("x_p", "v_p", "P1", "P2")
"""Outputs of the linear model (the signals a rig measures)."""
NOTE = ("linear model: input u_e is the valve command beyond the deadband (V); it has no deadband and no "
        "+-u_max limit, and the flow gains are those of one side of the closed spool (see direction)")
_SPOOL_OFFSET = 1e-150  # m; see the module docstring


@dataclass(frozen=True)
class Linearization:
    """``dx' = A dx + B du_e, y = C dx + D du_e`` about ``operating_point`` (SI units).

    Attributes
    ----------
    A, B, C, D : system matrices (6x6, 6x1, 4x6, 4x1).
    states, inputs, outputs : signal names.
    operating_point : state values (and ``u_e = 0``) of the equilibrium.
    friction : plant friction model ("lugre" or "none").
    direction : +1 (spool opening towards chamber 1) or -1; see the module docstring.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    operating_point: dict
    friction: str
    direction: int

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A`` (1/s), sorted by real part then imaginary part."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.lexsort((ev.imag, ev.real))]

    def to_dict(self) -> dict:
        """The ``LIN.json`` object (SPEC §5)."""
        return {"A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(), "D": self.D.tolist(),
                "states": list(self.states), "inputs": list(self.inputs), "outputs": list(self.outputs),
                "operating_point": self.operating_point,
                "poles": [{"re": float(p.real), "im": float(p.imag)} for p in self.poles],
                "friction": self.friction, "direction": self.direction, "note": NOTE}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"


def equilibrium(params: Params, x_p: float = 0.0, pressure: float | None = None) -> np.ndarray:
    """Equilibrium state ``[x_v, P1, P2, v_p, x_p, z]`` = ``[0, P, P2(P), 0, x_p, 0]``: ``P`` on the
    cap side, ``P2(P)`` balancing it (see the module docstring; ``P2 = P`` for ``A1 == A2``).

    Raises
    ------
    ValueError if ``x_p`` is not strictly inside the stroke (the end stops act from +-L/2), or
    ``pressure`` or its balancing rod-side pressure is outside ``[P_atm, P_s]``.
    """
    x_p = float(x_p)
    if not (np.isfinite(x_p) and abs(x_p) < params.L / 2):
        raise ValueError(f"x_p: expected a position inside the stroke (|x_p| < L/2 = {params.L / 2:g} m), got {x_p!r}")
    level = params.P1_0 if pressure is None else float(pressure)
    if not (np.isfinite(level) and params.P_atm <= level <= params.P_s):
        raise ValueError(f"pressure: expected a cap-side pressure in [P_atm, P_s] = [{params.P_atm:g}, {params.P_s:g}] "
                         f"Pa (the chambers cannot leave it), got {pressure!r}")
    rod = balancing_pressure(level, params.P_atm, params.A1, params.A2)
    if not params.P_atm <= rod <= params.P_s:
        raise ValueError(f"pressure: {level!r} Pa on the cap side needs {rod!r} Pa on the rod side to balance "
                         f"the force, outside [P_atm, P_s] = [{params.P_atm:g}, {params.P_s:g}] Pa")
    return np.array([0.0, level, rod, 0.0, x_p, 0.0])


def linearize(params: Params | None = None, x_p: float = 0.0, *, friction: str = "lugre",
              pressure: float | None = None, direction: int = 1) -> Linearization:
    """The plant linearized at :func:`equilibrium` by CasADi's exact Jacobians.

    Examples
    --------
    >>> lin = linearize(x_p=0.0, friction="none")
    >>> bool(abs(lin.poles.imag).max() > 0)
    True
    """
    params = Params.canonical() if params is None else params
    if direction not in (1, -1):
        raise ValueError(f"direction: expected +1 or -1, got {direction!r}")
    x_eq = equilibrium(params, x_p, pressure)
    f = build_plant(friction, params.flow_model).f
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u")
    pv = params.vector()
    jac = ca.Function("plant_jacobians", [x, u], [ca.jacobian(f(x, u, pv), x), ca.jacobian(f(x, u, pv), u)])
    A = np.array(jac(x_eq, 0.0)[0])
    x_side = x_eq.copy()
    x_side[0] = direction * _SPOOL_OFFSET
    A[:, 0] = np.array(jac(x_side, 0.0)[0])[:, 0]  # the one-sided derivative in x_v
    # on the branch beyond the deadband u_e = u -+ u_db with slope 1; any point of it gives the same B
    B = np.array(jac(x_side, direction * (params.u_db + params.u_max) / 2)[1])
    C = np.zeros((len(OUTPUTS), 6))
    for i, name in enumerate(OUTPUTS):
        C[i, STATES.index(name)] = 1.0
    op = dict(zip(STATES, map(float, x_eq))) | {"u_e": 0.0}
    return Linearization(A, B, C, np.zeros((len(OUTPUTS), 1)), STATES, ("u_e",), OUTPUTS, op, friction, direction)


def pneumatic_stiffness(params: Params, x_p: float = 0.0, pressure: float | None = None) -> float:
    """``K_p = alpha (A1^2 P1/V1 + A2^2 P2/V2)`` at the equilibrium, N/m (``alpha = r`` in the plant).

    The force ``A1 P1 - A2 P2`` changes with ``x_p`` through (2.21): a closed chamber keeps its
    mass, ``dP_i/P_i = -alpha dV_i/V_i``, with ``dV1 = A1 dx``, ``dV2 = -A2 dx``; so
    ``dF/dx = -alpha (A1^2 P1/V1 + A2^2 P2/V2)`` (``docs/linearization.md``).
    """
    x = equilibrium(params, x_p, pressure)
    V1 = params.V01 + params.A1 * (params.L / 2 + x[4])  # (2.18), two areas
    V2 = params.V02 + params.A2 * (params.L / 2 - x[4])
    return params.alpha * (params.A1 ** 2 * x[1] / V1 + params.A2 ** 2 * x[2] / V2)


def natural_frequency(params: Params, x_p: float = 0.0, pressure: float | None = None) -> float:
    """Closed-form ``omega_n = sqrt(K_p / M)`` of the double-acting cylinder without friction, rad/s."""
    return float(np.sqrt(pneumatic_stiffness(params, x_p, pressure) / params.M))


def frequency_response(lin: Linearization, omega: np.ndarray, output: str = "x_p") -> np.ndarray:
    """``G(j omega) = C (j omega I - A)^-1 B + D`` from ``u_e`` to ``output``, complex array."""
    i = lin.outputs.index(output)
    eye = np.eye(lin.A.shape[0])
    return np.array([(lin.C[i] @ np.linalg.solve(1j * w * eye - lin.A, lin.B[:, 0])) + lin.D[i, 0] for w in omega])


def bode_figure(lin: Linearization, output: str = "x_p", omega: np.ndarray | None = None):
    """Bode plot (magnitude in dB of ``output``/``u_e``, phase in degrees) as a matplotlib figure."""
    import matplotlib.pyplot as plt

    omega = np.logspace(-1, 4, 600) if omega is None else omega
    G = frequency_response(lin, omega, output)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    ax_m.semilogx(omega, 20 * np.log10(np.abs(G)))
    ax_m.set_ylabel(f"|{output}/u_e| (dB re 1 {'m' if output == 'x_p' else 'SI'}/V)")
    ax_p.semilogx(omega, np.degrees(np.unwrap(np.angle(G))))
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("omega (rad/s)")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    op = lin.operating_point
    fig.suptitle(f"plant linearized at x_p = {op['x_p']:g} m, P = {op['P1'] / 1e3:.1f} kPa, friction "
                 f"{lin.friction}\n(no deadband, no +-u_max limit in a linear model)", fontsize=9)
    fig.tight_layout()
    return fig
