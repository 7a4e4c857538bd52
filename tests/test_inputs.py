"""Recorded open-loop commands (``--input U.csv``, SPEC §6): the zero-order hold by hand, the spool's
exact RK4 response to it, the replay of an experiment file against the identification model, and
the refusals (off the step grid, beyond u_max, longer than the file)."""

from __future__ import annotations

import numpy as np
import pytest

from pneucas.identify.experiments import design
from pneucas.identify.model import simulate_held
from pneucas.inputs import InputError, load_input
from pneucas.params import Params
from pneucas.simulate import simulate_open_loop

P = Params.canonical()


def _write(path, rows, header="t,u"):
    path.write_text(header + "\n" + "".join(f"{t!r},{u!r}\n" for t, u in rows))
    return path


def test_zero_order_hold_by_hand(tmp_path):
    inp = load_input(_write(tmp_path / "u.csv", [(0.0, 1.0), (0.003, -2.0), (0.01, 0.5)], "t [s],u [V]"))
    assert inp.end == 0.01
    # each step holds the row at its start: rows at steps 0, 3, 10
    np.testing.assert_array_equal(inp.samples(1e-3, 10), [1, 1, 1, -2, -2, -2, -2, -2, -2, -2, 0.5])
    np.testing.assert_array_equal(inp.samples(5e-4, 8), [1] * 6 + [-2] * 3)  # a finer step, same hold


def test_spool_follows_the_held_input_exactly(tmp_path):
    """x_v' = (-x_v + k_v u_e)/tau is linear and decoupled: RK4 multiplies the distance to its target
    k_v u_e by R = 1 - h/tau + (h/tau)^2/2 - (h/tau)^3/6 + (h/tau)^4/24 per step (u_e = u - u_db)."""
    inp = load_input(_write(tmp_path / "u.csv", [(0.0, 2.0), (0.005, -1.5), (0.012, 0.0)]))
    res = simulate_open_loop(inp, P, duration=0.012)
    z = -1e-3 / P.tau
    R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    x, want = 0.0, [0.0]
    for k in range(12):
        u_e = 2.0 - P.u_db if k < 5 else -(1.5 - P.u_db)
        x = P.k_v * u_e + (x - P.k_v * u_e) * R
        want.append(x)
    np.testing.assert_allclose(res.x_v, want, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(res.u, inp.samples(1e-3, 12))


def test_inside_the_deadband_nothing_moves(tmp_path):
    inp = load_input(_write(tmp_path / "u.csv", [(0.0, 0.9 * P.u_db), (0.05, -0.9 * P.u_db), (0.1, 0.0)]))
    res = simulate_open_loop(inp, P, friction="none")
    assert res.t[-1] == 0.1  # the run lasts to the file's last t
    np.testing.assert_array_equal(res.data[:, :6], np.tile(P.initial_state(), (res.t.size, 1)))


def test_an_experiment_file_replays_as_the_identification_model_sees_it(tmp_path):
    d = design("steps", duration=1.2)
    path = tmp_path / "steps.csv"
    np.savetxt(path, np.column_stack([d.t, d.u]) + 0.0, delimiter=",", fmt="%.17g", header="t,u", comments="")
    inp = load_input(path)
    for backend in ("vm", "compiled"):
        res = simulate_open_loop(inp, P, backend=backend)
        assert np.array_equal(res.t, d.t) and np.array_equal(res.u, d.u)
        np.testing.assert_array_equal(res.data[:, :6], simulate_held(P, d.u, 1e-3))


@pytest.mark.parametrize("rows, kwargs, message", [
    ([(0.0, 1.0), (0.0025, 0.0), (0.01, 0.0)], {}, r"^u\.csv: row 3: t = 0\.0025 s is not a whole multiple of "
                                                   r"dt = 0\.001 s"),
    ([(0.0, 1.0), (0.01, 0.0)], {"duration": 0.02}, r"^duration: 0\.02 s is longer than the input u\.csv "
                                                    r"\(last row at t = 0\.01 s\)$"),
    ([(0.0, 1.0), (0.005, 5.5), (0.01, 0.0)], {}, r"^u\.csv: row 3: u = 5\.5 V is beyond u_max = 5\.0 V of this "
                                                  r"valve"),
])
def test_bad_replays_are_refused_in_one_line(tmp_path, rows, kwargs, message):
    inp = load_input(_write(tmp_path / "u.csv", rows))
    with pytest.raises(InputError, match=message):
        simulate_open_loop(inp, P, **kwargs)


@pytest.mark.parametrize("text, message", [
    ("t,v\n0,1\n1,2\n", r"missing column 'u' \(expected t \[s\], u \[V\]\)$"),
    ("t,u [mV]\n0,1\n1,2\n", r"column 'u' is in 'mV'; expected 'V'$"),
    ("t,u\n0,1\n", r"1 data rows, expected at least 2$"),
    ("t,u\n0.5,1\n1,2\n", r"row 2: t must start at 0, got 0\.5$"),
    ("t,u\n0,1\n1,inf\n", r"row 3, column u: 'inf' is not a finite number$"),
])
def test_bad_input_files_are_refused_in_one_line(tmp_path, text, message):
    path = tmp_path / "u.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_input(path)


def test_a_shipped_input_name_still_works_and_an_unknown_one_is_refused():
    assert simulate_open_loop("sine", duration=0.01).t[-1] == 0.01
    with pytest.raises(InputError, match=r"^input: unknown open-loop input 'square'"):
        simulate_open_loop("square", duration=0.01)
