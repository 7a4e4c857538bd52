"""The operating envelope claims are decided on, derived from the parameter file, and user boxes.

Every entry comes from the file (SI units):

- ``P1, P2, P_hat, P``: ``[P_atm, P_s]`` (the full supply range);
- ``x_p``, reference ``x_d``: ``[-L/2, L/2]``;
- ``v_p``: ``|v_p| <= v_valve``, the valve-limited speed (:func:`valve_velocity`): the largest
  volume rate the fully open valve can deliver into a chamber, ``w x_v_max psi*(P_s) R T/P_atm``
  (choked mass flow (2.7) at ``A_v = w x_v_max`` from ``P_s``, as volume at the lowest chamber
  pressure ``P_atm``), divided by the smaller piston area.  By (2.21), ``P' = alpha (R T m' -
  P V')/V``, a chamber expanding at ``V' = A_i |v_p|`` with ``|v_p| > v_valve`` has ``P' < 0`` at
  every ``P >= P_atm`` whatever the valve does: a faster piston is only a transient in which an
  expanding chamber's pressure falls;
- ``z`` and the model estimate ``z_hat``: ``|z| <= F_S/sigma0`` (LuGre bound);
  DAB-SMC observers ``|z0_hat| <= 4 F_S/sigma0``, ``|z1_hat| <= 8 L``;
- adaptive estimates: ``sigma0_hat`` in ``[0, 2 sigma0]``, ``sigma1_hat`` in ``[0, 2000 c]``,
  ``sigma12_hat`` in ``[-20 c, 20 c]`` N s/m with ``c = sqrt(sigma0 M)`` the critical damping of
  the bristle-mass oscillator (the scale of sigma1 in LuGre practice);
- reference derivatives: ``|x_d^(k)| <= v_valve w_ref^(k-1)``, ``w_ref = 2 v_valve/L`` (1/s,
  the rate of a reference crossing the half stroke at the velocity bound), ``k = 1..4``;
- valve area ``A_v``: ``|A_v| <= w x_v_max``; voltage ``|u| <= u_max``; observer ``alpha`` in
  ``[1, r]``.

The thesis's file (``Params.canonical()``) keeps the envelope of the earlier rounds for the
entries where what the thesis-gain loops visit (``pneucas simulate`` of all four designs on ramp
and dsine; DAB-SMC, the widest, reaches |v_p| = 2.07 m/s, sigma1_hat up to 3.9e4 N s/m,
sigma12_hat in [-25, 183] N s/m; the shipped references stay below 0.13, 0.11, 0.19, 0.66 for
x_d' ... x_d'''') gave a tighter box: :data:`THESIS_BOX`, each entry inside the derived one
(v_valve = 18.7 m/s there), so its verdicts are decided on a sub-box of the derived envelope.
The derived ``|z1_hat| <= 8 L`` is the earlier 4 m (the loop reaches 1.76 m).  With
``P_s = 509851.1`` Pa the DAB-SMC loop briefly compresses a chamber to 513 kPa, outside.

A user box (``--box FILE.json`` or ``.toml``: ``{"v_p": [-1, 1], ...}``) replaces entries; entries
with a physical limit (:data:`LIMITED`: pressures, stroke, velocity up to ``v_valve``, bristle
deflection, valve area, voltage, ``alpha``) must stay inside it, or :class:`BoxError` names the
entry and the limit.  Estimates and reference derivatives have no physical limit and may be
widened.

References
----------
Thesis (2.5)-(2.7), (2.21), (3.10); SPEC §1, §6 ("verify").
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from .._toml import read_toml
from ..params import Params

__all__ = ["envelope", "load_box", "BoxError", "THESIS_BOX", "describe", "valve_velocity", "derivation", "LIMITED",
           "VALVE_VELOCITY"]

THESIS_BOX = {"v_p": (-2.5, 2.5), "xd1": (-1.0, 1.0), "xd2": (-10.0, 10.0), "xd3": (-100.0, 100.0),
              "xd4": (-1000.0, 1000.0), "sigma1_hat": (0.0, 1e5), "sigma12_hat": (-1e3, 1e3)}
"""Entries of the thesis's file narrower than derived, from its simulated loops (module docstring)."""

VALVE_VELOCITY = ("v_valve = w x_v_max psi*(P_s) R T / (P_atm min(A1, A2)), "
                  "psi*(P_s) = C_d P_s/sqrt(T) sqrt(r/R (2/(r+1))^((r+1)/(r-1))) (choked nozzle, SPEC §1)")
"""The velocity bound's formula, as reported."""

LIMITED = ("P1", "P2", "P", "P_hat", "x_p", "x_d", "v_p", "z", "z_hat", "A_v", "u", "alpha")
"""Entries a user box may narrow but not widen (module docstring)."""


class BoxError(ValueError):
    """An invalid user box (one line naming the entry)."""


def _areas(p: Params) -> tuple[float, float]:
    return p.A1, p.A2


def valve_velocity(p: Params) -> dict:
    """The valve-limited piston speed and its parts (module docstring), SI units.

    ``{"m_dot_max": kg/s, "Q_max": m^3/s, "A_min": m^2, "value": m/s}``: ``m_dot_max = w x_v_max
    psi*(P_s)``, ``Q_max = m_dot_max R T/P_atm``, ``value = Q_max/A_min``.
    """
    psi_star = p.C_d * p.P_s / math.sqrt(p.T) * math.sqrt(p.r / p.R * (2 / (p.r + 1)) ** ((p.r + 1) / (p.r - 1)))
    m_dot = p.w * p.x_v_max * psi_star  # (2.7), choked, fully open
    Q = m_dot * p.R * p.T / p.P_atm  # ideal gas at the lowest chamber pressure, supply temperature (2.21)
    A_min = min(_areas(p))
    return {"m_dot_max": m_dot, "Q_max": Q, "A_min": A_min, "value": Q / A_min}


def _derived(p: Params) -> dict:
    zmax = p.F_S / p.sigma0
    v = valve_velocity(p)["value"]
    w_ref = 2 * v / p.L
    c = math.sqrt(p.sigma0 * p.M)
    return {
        "P1": (p.P_atm, p.P_s), "P2": (p.P_atm, p.P_s), "P": (p.P_atm, p.P_s), "P_hat": (p.P_atm, p.P_s),
        "v_p": (-v, v), "x_p": (-p.L / 2, p.L / 2), "z": (-zmax, zmax), "z_hat": (-zmax, zmax),
        "z0_hat": (-4 * zmax, 4 * zmax), "z1_hat": (-8 * p.L, 8 * p.L),
        "sigma0_hat": (0.0, 2 * p.sigma0), "sigma1_hat": (0.0, 2000 * c), "sigma12_hat": (-20 * c, 20 * c),
        "x_d": (-p.L / 2, p.L / 2), **{f"xd{k}": (-v * w_ref ** (k - 1), v * w_ref ** (k - 1)) for k in range(1, 5)},
        "A_v": (-p.w * p.x_v_max, p.w * p.x_v_max), "u": (-p.u_max, p.u_max), "alpha": (1.0, p.r),
    }


def envelope(params: Params, box: dict | None = None) -> dict:
    """``name -> (lo, hi)`` of every coordinate a claim may range over (module docstring).

    Raises :class:`BoxError` for a ``box`` entry that is unknown, not finite ``lo <= hi``, or
    (for :data:`LIMITED` entries) leaves the file's derived limit.
    """
    limits = _derived(params)
    env = dict(limits)
    if params == Params.canonical():
        env |= THESIS_BOX
    for name, value in (box or {}).items():
        if name not in env:
            raise BoxError(f"box: unknown coordinate {name!r} (expected one of {', '.join(env)})")
        lo, hi = (float(x) for x in value)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise BoxError(f"box: {name} must be [lo, hi] with finite lo <= hi, got [{lo!r}, {hi!r}]")
        L, H = limits[name]
        if name in LIMITED and not L <= lo <= hi <= H:
            raise BoxError(f"box: {name} = [{lo:.6g}, {hi:.6g}] leaves the parameter file's limit [{L:.10g}, {H:.10g}]")
        env[name] = (lo, hi)
    return env


def derivation(params: Params, env: dict) -> dict:
    """How the envelope's velocity and estimate bounds follow from the file (JSON-ready)."""
    v = valve_velocity(params)
    c = math.sqrt(params.sigma0 * params.M)
    thesis = params == Params.canonical()
    return {
        "v_p": {"formula": VALVE_VELOCITY, **v, "used": list(env["v_p"]),
                "source": "thesis file: the simulated thesis-gain loops' bound 2.5 m/s (2.07 reached), inside v_valve"
                if thesis else "v_valve"},
        "reference": {"formula": "|x_d^(k)| <= v_valve w_ref^(k-1), w_ref = 2 v_valve/L", "w_ref": 2 * v["value"] / params.L,
                      "source": "thesis file: the earlier bounds 1, 10, 100, 1000 (shipped references below 0.13, "
                                "0.11, 0.19, 0.66)" if thesis else "derived"},
        "estimates": {"z, z_hat": "F_S/sigma0", "z0_hat": "4 F_S/sigma0", "z1_hat": "8 L",
                      "sigma0_hat": "[0, 2 sigma0]", "sigma1_hat": "[0, 2000 c]", "sigma12_hat": "[-20 c, 20 c]",
                      "c = sqrt(sigma0 M)": c,
                      "source": "thesis file: sigma1_hat [0, 1e5], sigma12_hat [-1e3, 1e3] (simulated 3.9e4; "
                                "-25 to 183)" if thesis else "derived"},
    }


def describe(env: dict, names) -> dict:
    """The entries of ``env`` for ``names``, as JSON-ready lists."""
    return {n: [float(env[n][0]), float(env[n][1])] for n in names}


def _unique(path, pairs) -> dict:
    """A JSON object whose keys are unique (json keeps the last of repeated keys silently)."""
    seen = set()
    for key, _ in pairs:
        if key in seen:
            raise BoxError(f"{path}: {key!r} is given twice")
        seen.add(key)
    return dict(pairs)


def load_box(path: str | Path) -> dict:
    """A user box from JSON or TOML: ``{name: [lo, hi]}`` with finite ``lo <= hi``.

    Whether it lies inside a file's limits is checked by :func:`envelope` (it needs the file)."""
    path = Path(path)
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text(), object_pairs_hook=lambda pairs: _unique(path, pairs))
        except (OSError, ValueError) as exc:
            if isinstance(exc, BoxError):
                raise
            raise BoxError(f"{path}: cannot read the box ({exc.__class__.__name__}: {exc})") from None
    else:
        data = read_toml(path, "box file", BoxError)  # TOML itself refuses a repeated key
    if not isinstance(data, dict):
        raise BoxError(f"{path}: the box must be a table name = [lo, hi]")
    known = _derived(Params.canonical())
    out = {}
    for name, value in data.items():
        if name not in known:
            raise BoxError(f"{path}: unknown coordinate {name!r} (expected one of {', '.join(known)})")
        ok = isinstance(value, list) and len(value) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) < float("inf") for v in value)
        if not ok or value[0] > value[1]:
            raise BoxError(f"{path}: {name} must be [lo, hi] with finite lo <= hi, got {value!r}")
        out[name] = (float(value[0]), float(value[1]))
    return out
