"""Gain tuning with IPOPT: specs, smooth surrogates, the engine and its reports."""

from .engine import TuningError, TuningResult, minimize, tune
from .spec import SpecError, TuningSpec, load_spec

__all__ = ["TuningError", "TuningResult", "minimize", "tune", "SpecError", "TuningSpec", "load_spec"]
