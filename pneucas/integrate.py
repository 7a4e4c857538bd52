"""Fixed-step explicit Runge-Kutta 4 as CasADi Functions, one step and a whole horizon.

The thesis integrates with classical RK4 at a fixed step of 1 ms (§6.1).  :func:`rk4_step` turns
a right-hand side ``rhs(x, t, w)`` into ``step(x, t, w) -> x_next``; ``w`` (parameters, a held
control) is constant over the step while ``t`` advances through the stage times, so an open-loop
input ``u(t)`` is evaluated at ``t, t + h/2, t + h``.  :func:`horizon` chains ``n`` steps with
``mapaccum`` into one Function returning every state.

:func:`split_step` is the step for a state whose own dynamics are stiff and linear when the
others are frozen (the LuGre bristle state of a real seal, :mod:`pneucas.plant.step`): Strang
splitting of an exact update of that state with RK4 of the others (order 2, see its docstring).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["rk4_step", "split_step", "horizon", "MAX_SUBSTEPS", "SCHEMES"]

SCHEMES = ("rk4", "split")
"""Step schemes: :func:`rk4_step` and :func:`split_step`."""

MAX_SUBSTEPS = 64
"""Most RK4 sub-steps per step.  The sub-steps are unrolled in one SX expression (about 80 kB
each for the plant), so 64 already make a ~5 MB graph; a finer integration should use a smaller
step instead (at the default 1 ms, 64 sub-steps are 16 us RK4 steps)."""


def rk4_step(rhs: ca.Function, h: float, substeps: int = 1, name: str = "rk4_step") -> ca.Function:
    """One step of length ``h`` (s) of classical RK4, split into ``substeps`` equal RK4 steps.

    Parameters
    ----------
    rhs : Function ``(x, t, w) -> xdot`` (any SX-able Function).
    h : step length in s.
    substeps : number of RK4 sub-steps per step (1 = plain RK4 at ``h``).

    Returns
    -------
    Function ``(x, t, w) -> x_next`` with the same input names as ``rhs``.
    """
    x, t, w, dt = _symbols(rhs, h, substeps)
    xk = x
    for i in range(substeps):
        xk = _rk4(rhs, xk, t + i * dt, w, dt)
    return ca.Function(name, [x, t, w], [xk], [rhs.name_in(i) for i in range(3)], ["x_next"])


def split_step(rhs: ca.Function, exact: ca.Function, index: int, h: float, substeps: int = 1,
               name: str = "split_step") -> ca.Function:
    """One step of length ``h`` (s): per sub-step ``dt = h/substeps``, Strang splitting
    ``E(dt/2) o R(dt) o E(dt/2)`` of state ``index``'s exact update ``E`` and RK4 ``R`` of the others.

    ``E(tau)``: ``exact(x, t, w, tau) -> x_index`` advances state ``index`` over ``tau`` with the
    other states (and ``t``) frozen; ``R(dt)``: :func:`rk4_step`'s arithmetic on ``rhs`` with
    row ``index`` of ``rhs`` replaced by 0 (state ``index`` frozen at its value after the first
    half-step, while ``t`` runs through the stage times).  Symmetric, hence second order
    (global error O(dt^2) for smooth dynamics; measured in ``docs/model.md`` "RK4 step");
    the exact part is stable for any stiffness of state ``index``'s own dynamics, so the step's
    stability is that of RK4 on the rest and of the coupling (:mod:`pneucas.plant.step`).

    Returns
    -------
    Function ``(x, t, w) -> x_next``, input names as ``rhs``'s.
    """
    x, t, w, dt = _symbols(rhs, h, substeps)
    n = rhs.size1_in(0)
    if not (isinstance(index, int) and 0 <= index < n):
        raise ValueError(f"index: expected a state index from 0 to {n - 1}, got {index!r}")
    xs, ts, ws = ca.SX.sym("x", n), ca.SX.sym("t"), ca.SX.sym("w", rhs.size1_in(2))
    f = rhs(xs, ts, ws)
    frozen = ca.Function("frozen_rhs", [xs, ts, ws], [ca.vertcat(f[:index], 0, f[index + 1:])])
    xk = x
    for i in range(substeps):
        tk = t + i * dt
        xk = _replace(xk, index, exact(xk, tk, w, dt / 2))
        xk = _rk4(frozen, xk, tk, w, dt)
        xk = _replace(xk, index, exact(xk, tk + dt, w, dt / 2))
    return ca.Function(name, [x, t, w], [xk], [rhs.name_in(i) for i in range(3)], ["x_next"])


def _symbols(rhs: ca.Function, h: float, substeps: int):
    if not (isinstance(substeps, int) and 1 <= substeps <= MAX_SUBSTEPS):
        raise ValueError(f"substeps: expected an integer from 1 to {MAX_SUBSTEPS}, got {substeps!r}")
    if not h > 0:
        raise ValueError(f"h: expected a positive step length in s, got {h!r}")
    return ca.SX.sym("x", rhs.size1_in(0)), ca.SX.sym("t"), ca.SX.sym("w", rhs.size1_in(2)), h / substeps


def _rk4(rhs, xk, tk, w, dt):
    """One classical RK4 step of ``rhs(x, t, w)`` from ``(xk, tk)`` over ``dt`` with ``w`` held."""
    k1 = rhs(xk, tk, w)
    k2 = rhs(xk + dt / 2 * k1, tk + dt / 2, w)
    k3 = rhs(xk + dt / 2 * k2, tk + dt / 2, w)
    k4 = rhs(xk + dt * k3, tk + dt, w)
    return xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _replace(x, index, value):
    return ca.vertcat(x[:index], value, x[index + 1:])


def horizon(step: ca.Function, n: int, block: int = 1000) -> ca.Function:
    """``n`` chained steps: ``(x0, t_grid (nt x n), *w) -> X (nx x n)``, the states after each step.

    ``step`` has inputs ``(x, t, *w)``; every ``w`` is a single column broadcast to all steps
    (so the horizon itself can be mapped over parameter draws); column ``k`` of ``t_grid`` is
    step ``k``'s ``t`` input: its start time, followed by any other per-step data the step takes
    (``nt = step.size1_in(1)``, e.g. sensor noise).  Long horizons are built as ``mapaccum`` over blocks of ``block`` steps, each
    itself a ``mapaccum``: the same computation, but building a 20 000-step Function takes a
    fraction of the time of one flat ``mapaccum``.
    """
    nt = step.size1_in(1)
    ins = [ca.MX.sym(step.name_in(0), step.sparsity_in(0)), ca.MX.sym("t_grid", nt, n)]
    ins += [ca.MX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(2, step.n_in())]
    if n <= block or n % block:
        out = step.mapaccum(n)(ins[0], ins[1], *[ca.repmat(w, 1, n) for w in ins[2:]])
    else:
        inner = horizon(step, block, block)
        x, tg = ca.MX.sym("x", step.sparsity_in(0)), ca.MX.sym("t_grid", nt, block)
        ws = [ca.MX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(2, step.n_in())]
        X_block = inner(x, tg, *ws)
        chunk = ca.Function("block", [x, tg, *ws], [X_block[:, -1], X_block])
        m = n // block
        _, out = chunk.mapaccum("blocks", m, [0], [0])(ins[0], ins[1], *[ca.repmat(w, 1, m) for w in ins[2:]])
    return ca.Function("horizon", ins, [out], [step.name_in(0), "t_grid"] + step.name_in()[2:], ["trajectory"])
