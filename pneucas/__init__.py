"""pneucas: CasADi toolkit for servo-pneumatic actuators with friction (DAB-SMC thesis)."""

from .params import ParameterError, Params

__all__ = ["ParameterError", "Params"]
__version__ = "0.1.0"
