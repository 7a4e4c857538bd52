"""What every control law shares: the design model's pneumatic terms, the valve command, and
the law interface.

Design model (thesis §5 intro).  The laws assume a static valve ``x_v = k_v u`` (5.9), so
``A_v = w k_v u`` (5.10) and ``u = A_v/(w k_v)`` (5.11), and write the pressure-difference
dynamics as ``P_Delta' = p + b A_v`` (5.18) with

- ``p = -r A v_p (P1/V1 + P2/V2)`` (5.14; the printed second denominator ``V_o1`` is ``V_o2``),
- ``b = r R T (psi_1/V1 + psi_2/V2)`` (5.17), ``psi_i`` chosen by the switching rule (5.3).

Two piston areas (SPEC §6; the thesis's cylinder is symmetric).  With ``A1`` on the cap side
and ``A2`` on the rod side the piston force is ``A1 P1 - A2 P2 - P_atm (A1 - A2)``
(:func:`pneucas.plant.piston.pneumatic_force`).  The laws keep the thesis's form with

- the *load pressure* ``P_L = F_p/A2 = (P1 - P2) + kappa (P1 - P_atm)``, ``kappa = (A1 -
  A2)/A2``, in place of ``P_Delta = P1 - P2``, and the area ``A2`` in place of ``A``: the
  force is ``A2 P_L`` exactly;
- ``P_L' = lam P1' - P2'``, ``lam = A1/A2`` (``P_atm`` constant), so along the design model
  (static valve, ``alpha = r``) ``P_L' = p + b A_v`` (5.18) with
  ``p = -r A2 v_p (lam^2 P1/V1 + P2/V2)`` (5.14) (from ``lam A1 = lam^2 A2``) and
  ``b = r R T (lam psi_1/V1 + psi_2/V2)`` (5.17).

For a symmetric cylinder ``kappa`` is exactly 0.0 and ``lam`` exactly 1.0, so every
expression performs the thesis's floating-point operations (``x + 0.0 kappa``, ``1.0 x``): the
results do not move by one bit.  :func:`load_pressure` is the one place these are formed.

Resolving ``b`` without circularity.  ``b`` depends on the sign of ``A_v`` (charging chamber 1
and exhausting chamber 2 for ``A_v >= 0``, the reverse for ``A_v < 0``), while the law gives
``A_v = N/b`` for a demanded rate ``N`` (Pa/s).  Both branches ``b+`` and ``b-`` are positive
whenever ``P_atm < P_i < P_s``, so ``sign(A_v) = sign(N)``: the law takes ``b = b+`` if
``N >= 0`` and ``b = b-`` otherwise, then ``A_v = N/b``.  No iteration, no guess.  The
printed (5.34) ``b_hat = sign(A_v) sqrt(b_min b_max)`` would instead make ``A_v sign(A_v) =
|A_v|`` and could never produce a negative area; pneucas uses the state-dependent model ``b``
above for every law (the geometric-mean constant is a robustness device of [13] that the
thesis never evaluates numerically).  To keep ``b`` positive if a pressure estimate leaves
``(P_atm, P_s)``, each ``psi`` is floored at 1 % of its choked value.

References
----------
Thesis (5.9)-(5.18), (5.34); SPEC §2 "Controllers", §6 (two areas).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..plant import chamber, flow, valve

__all__ = ["Measurement", "LawResult", "AreaRatios", "area_ratios", "load_pressure", "model_acceleration",
           "check_design_valve",
           "pneumatic_terms", "control_gain", "valve_command", "measured_acceleration"]


@dataclass(frozen=True)
class Measurement:
    """Signals a law sees at one sample (CasADi expressions).

    ``x_p`` m, ``v_p`` m/s, ``a_p`` m/s^2 (acceleration sensor of Fig. 5.1, used where a design
    calls for ``v_p'`` and no observer replaces it), ``P1, P2`` Pa (measured, or the pressure
    observer's estimates), and the reference ``xd = (x_d, x_d', x_d'', x_d''')``.
    """

    x_p: ca.SX
    v_p: ca.SX
    a_p: ca.SX
    P1: ca.SX
    P2: ca.SX
    xd: tuple


@dataclass(frozen=True)
class LawResult:
    """Output of a control law at one sample.

    ``N``: the demanded ``b A_v`` (Pa/s) — converted to ``A_v`` and ``u`` by
    :func:`valve_command`; ``state_rates``: ``name -> d/dt`` of the law's internal states;
    ``signals``: named diagnostics logged by the simulation (errors, surfaces, estimates).
    """

    N: ca.SX
    state_rates: dict = field(default_factory=dict)
    signals: dict = field(default_factory=dict)


@dataclass(frozen=True)
class AreaRatios:
    """``kappa = (A1 - A2)/A2`` and ``lam = A1/A2`` (dimensionless; 0.0 and 1.0 exactly when
    ``A1 == A2``)."""

    kappa: ca.SX
    lam: ca.SX


def area_ratios(p: SimpleNamespace) -> AreaRatios:
    """The area ratios of the design model with two areas (module docstring)."""
    return AreaRatios((p.A1 - p.A2) / p.A2, p.A1 / p.A2)


def load_pressure(m: Measurement, p: SimpleNamespace):
    """Load pressure ``P_L = (P1 - P2) + kappa (P1 - P_atm)``, Pa: the piston force over ``A2``.

    Replaces the thesis's ``P_Delta = P1 - P2`` (5.12) in every law; equal to it, bit for bit,
    for a symmetric cylinder.
    """
    return (m.P1 - m.P2) + area_ratios(p).kappa * (m.P1 - p.P_atm)


def model_acceleration(m: Measurement, F_hat, p: SimpleNamespace):
    """Model acceleration ``(A2 P_L - F_hat)/M`` (m/s^2): (2.22) with the friction estimate
    ``F_hat``, as in (5.29) and (5.134) with ``P_Delta A`` -> ``P_L A2``."""
    return (load_pressure(m, p) * p.A2 - F_hat) / p.M


def check_design_valve(p) -> None:
    """Refuse a controller model whose valve is not the nozzle of (5.17).

    The laws' ``b`` (5.17) is built on the isentropic nozzle (``C_d``, ``w``); an ISO 6358 model
    (``flow_model = "iso6358"``) would be silently replaced by a nozzle it does not describe.
    The message gives the nozzle with the same choked flow at full opening,
    ``C_d w = C rho0 sqrt(T0) / (x_v_max sqrt(r/R (2/(r+1))^((r+1)/(r-1))))``, as a starting point.

    Raises ``ValueError`` (one line) for ``p.flow_model != "nozzle"``.
    """
    if p.flow_model == "nozzle":
        return
    choked = np.sqrt(p.r / p.R * (2 / (p.r + 1)) ** ((p.r + 1) / (p.r - 1)))
    cdw = p.C * flow.RHO0_ISO * np.sqrt(flow.T0_ISO) / (p.x_v_max * choked)
    raise ValueError(f"controller model: valve.flow_model = {p.flow_model!r} is not supported by the laws, whose design "
                     f"valve (5.17) is the nozzle: give --controller-params a file with flow_model = \"nozzle\" and "
                     f"your valve's C_d, w (the nozzle with this valve's choked flow has C_d w = {cdw:.4g} m)")


def pneumatic_terms(m: Measurement, p: SimpleNamespace):
    """``(p_term, b_plus, b_minus)`` of (5.14) and (5.17) at the measured state, two areas.

    ``p_term = -r A2 v_p (lam^2 P1/V1 + P2/V2)`` Pa/s; ``b_plus`` (``A_v >= 0``) and ``b_minus``
    (``A_v < 0``) ``= r R T (lam psi_1/V1 + psi_2/V2)`` in Pa/(m^2 s): ``P_L' = p + b A_v``.
    ``lam^2`` is written ``lam*lam`` so that it is exactly 1.0 for ``A1 == A2``.
    """
    V1, V2 = chamber.volumes(m.x_p, p.V01, p.V02, p.A1, p.A2, p.L)
    lam = area_ratios(p).lam
    p_term = -p.r * p.A2 * m.v_p * (lam * lam * m.P1 / V1 + m.P2 / V2)  # (5.14), two areas
    gas = (p.C_d, p.T, p.R, p.r)
    floor = 0.01 * p.C_d * p.P_s / ca.sqrt(p.T) * ca.sqrt(p.r / p.R * (2 / (p.r + 1)) ** ((p.r + 1) / (p.r - 1)))

    def psi(P_from, P_to):
        return ca.fmax(flow.nozzle_flux(P_from, P_to, *gas), floor)

    rRT = p.r * p.R * p.T
    b_plus = rRT * (lam * psi(p.P_s, m.P1) / V1 + psi(m.P2, p.P_atm) / V2)  # (5.17), A_v >= 0
    b_minus = rRT * (lam * psi(m.P1, p.P_atm) / V1 + psi(p.P_s, m.P2) / V2)  # (5.17), A_v < 0
    return p_term, b_plus, b_minus


def control_gain(N, b_plus, b_minus):
    """The branch of ``b`` consistent with ``sign(A_v) = sign(N)`` (see module docstring)."""
    return ca.if_else(N >= 0, b_plus, b_minus)


def valve_command(N, m: Measurement, p: SimpleNamespace, deadband_inverse: bool = False, width: float = 0.0):
    """``(u, A_v)``: the voltage realizing the demanded ``b A_v = N`` (5.11), limited to ``+-u_max``.

    With ``deadband_inverse`` the valve deadband is pre-compensated, ``u + sign(u) u_db``
    (off by default, as in the thesis); with ``width > 0`` (V) the jump is smoothed,
    ``u + u_db u / sqrt(u^2 + width^2)`` (a pneucas option: continuous in ``u``, leaving a
    residual deadband narrower than ``u_db``).
    """
    _, b_plus, b_minus = pneumatic_terms(m, p)
    A_v = N / control_gain(N, b_plus, b_minus)
    u = A_v / (p.w * p.k_v)  # (5.11)
    if deadband_inverse:
        u = u + (ca.sign(u) if width == 0 else u / ca.sqrt(u**2 + width**2)) * p.u_db
    return valve.limit_input(u, p.u_max), A_v


def residual_deadband(u_db: float, width: float) -> float:
    """Half-width (V, of the command before the inverse) of the deadband that the smoothed
    inverse of :func:`valve_command` leaves: the root ``r`` of ``r + u_db r/sqrt(r^2 + width^2)
    = u_db`` (0 for ``width = 0``: the sign form cancels the deadband; 0.081 V for the canonical
    ``u_db = 0.55 V`` and ``width = 0.05 V``)."""
    if width == 0 or u_db == 0:
        return 0.0
    from scipy.optimize import brentq

    return float(brentq(lambda r: r + u_db * r / np.hypot(r, width) - u_db, 0.0, u_db, xtol=1e-15))


def measured_acceleration(x, p: SimpleNamespace, friction: str):
    """The plant's true ``v_p'`` at state ``x`` (an ideal accelerometer); independent of ``u``."""
    from ..plant import equations

    return equations(x, 0.0, p, friction)["xdot"][3]
