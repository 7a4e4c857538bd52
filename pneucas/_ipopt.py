"""The CasADi side of an IPOPT iteration callback, shared by the tuner and the identifier.

CasADi calls an ``iteration_callback`` with the solver's outputs (``f, x, g, lam_x, lam_g,
lam_p``) after every IPOPT iteration; returning 1 asks IPOPT to stop.  :class:`IterationCallback`
declares that signature once; a subclass sets its own attributes, calls ``super().__init__``
with the problem sizes and implements :meth:`IterationCallback.eval`.
"""

from __future__ import annotations

import signal
import threading

import casadi as ca

__all__ = ["IterationCallback", "SigintFlag"]


class SigintFlag:
    """While active (main thread only), Ctrl-C sets the event ``flag`` instead of raising
    ``KeyboardInterrupt``: CasADi would swallow that exception inside the iteration callback
    (IPOPT then ends with "NonIpopt_Exception_Thrown" and a CasADi warning); the callback reads
    the flag and returns 1, and the caller raises after the solver has returned."""

    def __init__(self):
        self.flag, self._old = threading.Event(), None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, lambda signum, frame: self.flag.set())
        return self.flag

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


class IterationCallback(ca.Callback):
    """An IPOPT iteration callback for ``nx`` variables and ``ng`` constraints, named ``name``."""

    def __init__(self, name: str, nx: int, ng: int):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        sizes = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng}
        name = ca.nlpsol_out(i)
        return ca.Sparsity.dense(sizes[name]) if name in sizes else ca.Sparsity(0, 0)

    @staticmethod
    def value(arg, name: str):
        """The solver output ``name`` (``"f"``, ``"x"``, ``"g"``, ...) among ``eval``'s arguments."""
        return arg[ca.nlpsol_out().index(name)]
