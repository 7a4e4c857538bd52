"""The tuning cost of one reference as generated, compiled C (with the VM as fallback).

For one closed loop (one reference) and one horizon, :func:`run_costs` builds two MX Functions of
the same inputs, gains and widths being inputs, not constants:

- ``smoothed(g, x0, T, p_plant, p_ctrl, eps, w) -> J``: the per-run cost of
  :func:`pneucas.tuning.engine.run_cost` along the smoothed closed loop (surrogate widths
  ``eps``, :func:`pneucas.tuning.smooth.parametric_smooth`), weights ``w = [w_e, w_u, w_du]``;
- ``exact(g, x0, T, p_plant, p_ctrl, w) -> J``: the same cost on the exact closed loop,

``T`` being the step's second input at every sample (today the sample times, ``1 x (n+1)``).
CasADi generates C for both and for the smoothed cost's reverse-mode derivative
``adj1_<name>`` (one adjoint sweep through the horizon: the gradient of a scalar cost in all
gains at once); the file is compiled once through the hash-keyed cache of
:mod:`pneucas.codegen.toolchain` (:func:`~pneucas.codegen.toolchain.shared_library`) and loaded
with ``casadi.external``, which finds the derivative by its name.  Building the reverse
derivative and the source takes seconds, so a warm cache is found without them: an index file
named by a fingerprint of the per-step Functions and the horizon points to the library.  Since gains, widths, weights,
parameters and initial state are inputs, the source and its cache key depend on the structure
alone (controller, options, reference, friction, compensation, observer, dt, horizon, which
operations are smoothed): a new start point, spec weight or homotopy stage reuses the library.

Reverse, not forward mode: measured by ``bench/bench_tuning_gradient.py`` on the DAB-SMC
spec (6 s): the forward gradient in all 10 gain directions is 3.1x slower than the reverse one
on the VM, and its generated C source is 483 MB (529x the reverse one's), too large to compile.

Without a C compiler (or with ``backend="vm"``) the same MX Functions run on the CasADi VM:
same values, slower.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..codegen.csource import casadi_sources
from ..codegen.compiled import use_compiled
from ..codegen.toolchain import SHARED_FLAGS, cache_dir, shared_library
from ..integrate import horizon
from .smooth import parametric_smooth

__all__ = ["RunCosts", "run_costs", "cost_of"]


def cost_of(e, u, w, dt: float, n: int):
    """Per-run cost ``w[0] mean(e^2) + w[1] mean(u^2) + w[2] mean(((u_k - u_{k-1})/dt)^2)`` of
    rows ``e``, ``u`` with ``n`` samples (``w`` numbers or symbols)."""
    du = (u[:, 1:] - u[:, :-1]) / dt
    return w[0] * ca.sumsqr(e) / n + w[1] * ca.sumsqr(u) / n + w[2] * ca.sumsqr(du) / (n - 1)


@dataclass(frozen=True)
class RunCosts:
    """The per-run cost Functions of one closed loop (see the module docstring).

    ``smoothed``/``exact``: Functions (externals when ``compiled``); ``eps_ids``: the smoothed
    instructions of the step and of the outputs, in the order of the ``eps`` input;
    ``generate_time``/``compile_time``: s spent building and generating the code / compiling it
    (about 0 on a cache hit); ``library``: the shared library's path ("" on the VM).
    """

    smoothed: ca.Function
    exact: ca.Function
    step_ids: tuple
    output_ids: tuple
    compiled: bool
    generate_time: float
    compile_time: float
    library: str = ""


def _cost_functions(step, outputs, i_e, i_u, n, dt, name, first=0):
    """MX Function of the cost through ``n`` steps of ``step`` with outputs ``outputs``, costing
    samples ``first..n``; ``step``/``outputs`` take ``(X, T, p_plant, p_ctrl, g, *extra)`` (the
    same extra inputs)."""
    n_extra = step.n_in() - 5
    g = ca.MX.sym("g", step.sparsity_in(4))
    x0 = ca.MX.sym("x0", step.sparsity_in(0))
    T = ca.MX.sym("T", step.size1_in(1), n + 1)
    pp, pc = ca.MX.sym("p_plant", step.sparsity_in(2)), ca.MX.sym("p_ctrl", step.sparsity_in(3))
    extra = [ca.MX.sym(step.name_in(5 + i), step.sparsity_in(5 + i)) for i in range(n_extra)]
    w = ca.MX.sym("w", 3)
    X = ca.horzcat(x0, horizon(step, n)(x0, T[:, :-1], pp, pc, g, *extra))
    Y = outputs.map(n + 1)(X, T, pp, pc, g, *extra)
    J = cost_of(Y[i_e, first:], Y[i_u, first:], ca.vertsplit(w), dt, n + 1 - first)
    return ca.Function(name, [g, x0, T, pp, pc, *extra, w], [J],
                       ["g", "x0", "T", "p_plant", "p_ctrl", *[e.name() for e in extra], "w"], ["J"])


def _combined_eps(step_s, out_s):
    """Step and outputs with one ``eps`` input: step's widths first, then the outputs'."""
    ins = [ca.SX.sym(step_s.name_in(i), step_s.sparsity_in(i)) for i in range(5)]
    ns, no = step_s.numel_in(5), out_s.numel_in(5)
    eps = ca.SX.sym("eps", ns + no)
    step = ca.Function("step_eps", [*ins, eps], step_s.call([*ins, eps[:ns]]), [*step_s.name_in()[:5], "eps"], ["X_next"])
    out = ca.Function("outputs_eps", [*ins, eps], out_s.call([*ins, eps[ns:]]), [*step_s.name_in()[:5], "eps"], ["y"])
    return step, out


def _fingerprint(step: ca.Function, outputs: ca.Function, i_e: int, i_u: int, n: int, dt: float, first: int) -> str:
    """SHA-256 of everything the generated source depends on: the (smoothed) step and outputs
    Functions, the horizon, this module's text and CasADi's version (no code generation)."""
    h = hashlib.sha256()
    for part in (step.serialize(), outputs.serialize(), f"{i_e} {i_u} {n} {first} {dt!r} {ca.__version__}",
                 Path(__file__).read_text(encoding="utf-8")):
        h.update(part.encode() if isinstance(part, str) else bytes(part))
    return h.hexdigest()


def run_costs(cl, n: int, step_scales: dict, output_scales: dict, backend: str | None = None,
              first: int = 0) -> RunCosts:
    """The smoothed and exact per-run cost Functions of closed loop ``cl`` over ``n`` steps,
    costing samples ``first..n`` (the spec's ``settle``).

    ``step_scales``/``output_scales``: argument scales of the non-smooth instructions of
    ``cl.step``/``cl.outputs`` (:func:`pneucas.tuning.smooth.argument_scales`); only which are
    nonzero matters here (the widths themselves are inputs).  ``backend``: "compiled" (C, the
    VM if no compiler is found), "vm", or ``None`` for ``$PNEUCAS_BACKEND`` (default: compiled).

    A warm cache is found from a fingerprint of the Functions (:func:`_fingerprint`, an index
    file next to the libraries), so neither the reverse derivative nor the source is built again.
    """
    t0 = time.perf_counter()
    step_s, step_ids = parametric_smooth(cl.step, step_scales)
    out_s, out_ids = parametric_smooth(cl.outputs, output_scales)
    step_e, out_e = _combined_eps(step_s, out_s)
    i_e, i_u = cl.signals.index("e"), cl.signals.index("u")
    tag = f"{cl.config['controller']}_{cl.config['trajectory']}".replace("-", "_")
    names = (f"tuning_smoothed_{tag}", f"tuning_exact_{tag}")
    ids = (tuple(step_ids), tuple(out_ids))
    compiled = use_compiled("compiled" if backend is None else backend)
    if compiled:
        index = cache_dir() / "tuning" / f"{_fingerprint(step_e, out_e, i_e, i_u, n, cl.dt, first)}.path"
        path = Path(index.read_text(encoding="utf-8").strip()) if index.is_file() else None
        if path is not None and path.is_file():
            ext = [ca.external(name, str(path)) for name in names]
            return RunCosts(*ext, *ids, True, time.perf_counter() - t0, 0.0, str(path))
    smoothed = _cost_functions(step_e, out_e, i_e, i_u, n, cl.dt, names[0], first)
    exact = _cost_functions(cl.step, cl.outputs, i_e, i_u, n, cl.dt, names[1], first)
    if not compiled:
        return RunCosts(smoothed, exact, *ids, False, time.perf_counter() - t0, 0.0)
    source, _ = casadi_sources([smoothed, smoothed.reverse(1), exact], "pneucas_tuning")
    generated = time.perf_counter()
    path = shared_library(source, "pneucas_tuning", SHARED_FLAGS)
    compiled_at = time.perf_counter()
    index.parent.mkdir(parents=True, exist_ok=True)
    tmp = index.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(str(path), encoding="utf-8")
    os.replace(tmp, index)  # atomic: a concurrent run reads the old index or the new one
    ext = [ca.external(name, str(path)) for name in names]
    return RunCosts(*ext, *ids, True, generated - t0, compiled_at - generated, str(path))
