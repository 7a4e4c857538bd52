"""The four control laws of thesis chapter 5 behind one interface.

A :class:`Design` names a law's gains, the friction compensations it supports and its internal
states; :meth:`Design.evaluate` returns, for one sample, the demanded ``b A_v`` and the rates
of the internal states.  :mod:`pneucas.closedloop` turns that into a voltage and a simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from . import backstepping, cascade, dabsmc, smc
from .base import LawResult, Measurement, model_acceleration, valve_command
from .friction_comp import model_friction, no_friction

__all__ = ["Design", "DESIGNS", "design", "Measurement", "LawResult", "valve_command"]


@dataclass(frozen=True)
class Design:
    """A control law of chapter 5.

    Attributes
    ----------
    name : "smc", "cascade", "backstepping" or "dabsmc".
    gains : gain names, in the order of the gain vector.
    compensations : friction compensations supported ("none", "model" or "adaptive").
    """

    name: str
    gains: tuple[str, ...]
    compensations: tuple[str, ...]

    def states(self, compensation: str) -> tuple[str, ...]:
        """Names of the law's internal states for ``compensation``."""
        self.check(compensation)
        if compensation == "model":
            return ("z_hat",)
        if compensation == "adaptive":
            return dabsmc.ADAPTIVE_STATES
        return ()

    def check(self, compensation: str) -> None:
        if compensation not in self.compensations:
            raise ValueError(f"compensation: {compensation!r} is not available for {self.name}; "
                             f"expected one of {', '.join(self.compensations)}")

    def evaluate(self, m: Measurement, xi: dict, g, p, compensation: str, options: dict,
                 acceleration_observer: bool = False) -> LawResult:
        """The law at one sample: ``xi`` internal states by name, ``g`` gains and ``p`` nominal
        parameters by attribute, ``options`` as in :mod:`pneucas.gains`.

        ``acceleration_observer``: SMC, cascade and backstepping replace ``m.a_p`` by the
        model-based ``(A2 P_L - F_hat)/M`` of (2.22) with their own friction estimate
        (:func:`.base.model_acceleration`; DAB-SMC has its observer (5.134), option ``acceleration``).
        """
        self.check(compensation)
        if self.name == "dabsmc":
            return dabsmc.law(m, xi, g, p, compensation == "adaptive", options["acceleration"], options["variant"],
                              options.get("fhat_dot", dabsmc.FHAT_DOT[0]), options.get("v_smooth", 0.0))
        fric = model_friction(m.v_p, xi["z_hat"], p, options["k_sm"]) if compensation == "model" else no_friction()
        if acceleration_observer:
            m = replace(m, a_p=model_acceleration(m, fric.F_hat, p))
        res = _CLASSIC[self.name].law(m, fric, g, p)
        return LawResult(res.N, {**fric.state_rates, **res.state_rates}, {**res.signals, "F_f_hat": fric.F_hat})


_CLASSIC = {"smc": smc, "cascade": cascade, "backstepping": backstepping}

DESIGNS = {
    "smc": Design("smc", smc.GAINS, ("none", "model")),
    "cascade": Design("cascade", cascade.GAINS, ("none", "model")),
    "backstepping": Design("backstepping", backstepping.GAINS, ("none", "model")),
    "dabsmc": Design("dabsmc", dabsmc.GAINS, ("none", "adaptive")),
}


def design(name: str) -> Design:
    """The design called ``name``; unknown names raise ``ValueError`` listing the known ones."""
    if name not in DESIGNS:
        raise ValueError(f"controller: unknown controller {name!r}; expected one of {', '.join(DESIGNS)}")
    return DESIGNS[name]
