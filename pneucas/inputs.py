"""Open-loop test inputs of §6.1 as symbolic functions of time (V)."""

from __future__ import annotations

import casadi as ca

__all__ = ["INPUTS", "open_loop_input"]


def _sine(t):
    return 1.2 * ca.sin(2 * ca.pi * t)  # (6.1)


def _dsine(t):
    return 1.2 * ca.sin(2 * ca.pi * t) * ca.exp(-0.16 * t)  # (6.2)


INPUTS = {"sine": _sine, "dsine": _dsine}


def open_loop_input(name: str, t):
    """The open-loop voltage ``u(t)`` called ``name`` ("sine" (6.1) or "dsine" (6.2))."""
    if name not in INPUTS:
        raise ValueError(f"input: unknown open-loop input {name!r}; expected one of {', '.join(INPUTS)}")
    return INPUTS[name](t)
