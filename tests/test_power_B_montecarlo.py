"""Test power for ``pneucas.montecarlo`` (issue 21 item 8, group B; ``docs/mutation.md`` section B).

Each validated limit of a spec at its exact boundary (draws >= 1, seed >= 0, a uniform width
in [0, 1), a normal one in [0, 1/3), a port in 1..65535), the draws recomputed from the seed
by a second generator, and the written ``draws.csv``/``summary.json`` of a hand-made batch
result checked value by value.  No simulation runs here (the executors are in
``tests/test_montecarlo.py``).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pneucas import Params
from pneucas.batch import FRICTION_GROUP, METRICS, BatchResult
from pneucas.montecarlo import SpecError, check_scheduler, load_spec, make_draws, summary, write_results

HEAD = 'controller = "smc"\nduration = 0.3\n'


def _spec(tmp_path, body, name="mc.toml"):
    path = tmp_path / name
    path.write_text(HEAD + body)
    return path


@pytest.mark.parametrize("body,message", [
    ("draws = 0\nseed = 1\n", "draws: expected a positive integer, got 0"),
    ("draws = true\nseed = 1\n", "draws: expected a positive integer, got True"),
    ("draws = 2.0\nseed = 1\n", "draws: expected a positive integer, got 2.0"),
    ("draws = 1\nseed = -1\n", "seed: expected a non-negative integer, got -1"),
    ("draws = 1\nseed = false\n", "seed: expected a non-negative integer, got False"),
    ("seed = 1\n", "draws: missing"),
    ("draws = 1\n", "seed: missing"),
    ("draws = 1\nseed = 1\n[distributions]\nM = { uniform = 1.0 }\n", "uniform width must be in [0, 1), got 1.0"),
    ("draws = 1\nseed = 1\n[distributions]\nM = { uniform = -0.1 }\n", "uniform width must be in [0, 1), got -0.1"),
    ("draws = 1\nseed = 1\n[distributions]\nM = { normal = 0.3333333333333334 }\n", "normal width must be in [0, 0.333)"),
    ("draws = 1\nseed = 1\n[distributions]\nM = { normal = 0.1, uniform = 0.1 }\n", "expected { uniform = W }"),
    ("draws = 1\nseed = 1\n[distributions]\nM = { gamma = 0.1 }\n", "expected { uniform = W }"),
    ("draws = 1\nseed = 1\n[distributions]\nM = {}\n", "expected { uniform = W }"),
    ("draws = 1\nseed = 1\n[distributions]\nM = 0.1\n", "expected { uniform = W }"),
    ("draws = 1\nseed = 1\ndistributions = 3\n", "distributions: expected a table"),
    ("draws = 1\nseed = 1\n[distributions]\nM = { uniform = nan }\n", "distributions.M.uniform: must be finite"),
    ("draws = 1\nseed = 1\ndt = 0.0\n", "dt"),
    ("draws = 1\nseed = 1\nparams = \"missing.toml\"\n", "missing.toml"),
])
def test_a_spec_limit_one_step_out_is_refused_naming_the_key(tmp_path, body, message):
    with pytest.raises(SpecError) as info:
        load_spec(_spec(tmp_path, body))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_spec_at_every_limit_is_accepted(tmp_path):
    """The closed ends: one draw, seed 0, widths 0 and one ulp below the open ends."""
    below_third = math.nextafter(1 / 3, 0.0)
    spec = load_spec(_spec(tmp_path, f"draws = 1\nseed = 0\n[distributions]\nM = {{ uniform = 0.0 }}\n"
                                     f"F_C = {{ uniform = {math.nextafter(1.0, 0.0)!r} }}\n"
                                     f"tau = {{ normal = {below_third!r} }}\n"))
    assert spec.draws == 1 and spec.seed == 0
    assert spec.distributions == {"M": ("uniform", 0.0), "F_C": ("uniform", math.nextafter(1.0, 0.0)),
                                  "tau": ("normal", below_third)}
    assert spec.base == Params.canonical() and spec.scenario.dt == 1e-3 and spec.scenario.duration == 0.3


def test_draws_are_the_seeds_generator_in_sorted_name_order(tmp_path):
    """Recomputed with a second generator: one ``default_rng(seed)`` drawing each distribution in
    sorted name order, ``n`` values at a time; a normal clipped to +-3 sd; groups scale together."""
    n, seed = 50, 11
    spec = load_spec(_spec(tmp_path, f"draws = {n}\nseed = {seed}\n[distributions]\nM = {{ uniform = 0.2 }}\n"
                                     "friction = { normal = 0.3 }\nA = { uniform = 0.05 }\n"))
    draws, factors = make_draws(spec)
    rng = np.random.default_rng(seed)
    fA = rng.uniform(0.95, 1.05, n)  # "A" < "M" < "friction"
    fM = rng.uniform(0.8, 1.2, n)
    z = rng.standard_normal(n)
    fF = 1 + 0.3 * np.minimum(np.maximum(z, -3.0), 3.0)
    assert factors["A"].tolist() == fA.tolist() and factors["M"].tolist() == fM.tolist()
    assert factors["friction"].tolist() == fF.tolist()
    base = spec.base
    for i, d in enumerate(draws):
        assert d.params.A1 == base.A1 * fA[i] and d.params.A2 == base.A2 * fA[i]
        assert d.params.M == base.M * fM[i]
        assert [getattr(d.params, k) for k in FRICTION_GROUP] == [getattr(base, k) * fF[i] for k in FRICTION_GROUP]
        assert d.params.tau == base.tau


def test_a_normal_factor_is_clipped_at_three_standard_deviations(tmp_path):
    n = 4000  # P(|z| > 3) = 0.27 %: about 11 draws beyond the clip
    spec = load_spec(_spec(tmp_path, f"draws = {n}\nseed = 3\n[distributions]\ntau = {{ normal = 0.1 }}\n"))
    _, factors = make_draws(spec)
    z = np.random.default_rng(3).standard_normal(n)
    assert np.sum(np.abs(z) > 3) > 0
    assert factors["tau"].min() == 1 - 0.3 and factors["tau"].max() == 1 + 0.3
    np.testing.assert_array_equal(factors["tau"][np.abs(z) <= 3], 1 + 0.1 * z[np.abs(z) <= 3])


def test_a_draw_outside_the_parameter_domain_names_the_draw(tmp_path):
    """A drawn F_C above F_S (each drawn on its own) is refused as that draw."""
    spec = load_spec(_spec(tmp_path, "draws = 200\nseed = 5\n[distributions]\nF_C = { uniform = 0.9 }\n"))
    with pytest.raises(SpecError, match=r"^draw \d+: "):
        make_draws(spec)


@pytest.mark.parametrize("address", ["local", "tcp://h:1", "tcp://h:65535", "tls://10.0.0.1:8786", "h:8786",
                                     "tcp://[::1]:8786"])
def test_scheduler_addresses_at_the_port_limits_are_accepted(address):
    check_scheduler(address)


@pytest.mark.parametrize("address", ["tcp://h:0", "tcp://h:65536", "udp://h:8786", "tcp://h:", "tcp://h:8x",
                                     "tcp://:1", "Local"])
def test_scheduler_addresses_beyond_them_are_refused(address):
    with pytest.raises(SpecError, match=r"^scheduler: .* is not a scheduler address"):
        check_scheduler(address)


def _batch(spec, ok):
    n = len(ok)
    metrics = {m: np.arange(n, dtype=float) * (j + 1) / 7 for j, m in enumerate(METRICS)}
    for m in METRICS:
        metrics[m][~ok] = math.nan
    errors = tuple("" if good else f"P2 became -1 at t = {i} s" for i, good in enumerate(ok))
    return BatchResult(spec.scenario, metrics, ok, errors)


def test_summary_and_draws_csv_of_a_hand_made_batch(tmp_path):
    spec = load_spec(_spec(tmp_path, "draws = 5\nseed = 2\n[distributions]\nM = { uniform = 0.1 }\n"
                                     "A = { normal = 0.01 }\n"))
    ok = np.array([True, False, True, True, False])
    result = _batch(spec, ok)
    _, factors = make_draws(spec)
    paths = write_results(result, factors, spec, tmp_path / "out")
    assert [p.name for p in paths] == ["draws.csv", "summary.json", "histograms.png"]
    rows = [r.split(",") for r in (tmp_path / "out" / "draws.csv").read_text().splitlines()]
    assert rows[0] == ["draw", "factor_A", "factor_M", "ok", *METRICS]
    assert len(rows) == 6
    for i, row in enumerate(rows[1:]):
        assert row[:4] == [str(i), repr(float(factors["A"][i])), repr(float(factors["M"][i])), str(int(ok[i]))]
        want = ["nan"] * len(METRICS) if not ok[i] else [repr(i * (j + 1) / 7) for j in range(len(METRICS))]
        assert row[4:] == want
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s == summary(result, spec)
    assert (s["draws"], s["succeeded"], s["failed"], s["seed"], s["controller"]) == (5, 3, 2, 2, "smc")
    assert s["failures"] == [{"draw": 1, "error": "P2 became -1 at t = 1 s"}, {"draw": 4, "error": "P2 became -1 at t = 4 s"}]
    assert s["distributions"] == {"A": {"normal": 0.01}, "M": {"uniform": 0.1}}
    good = np.array([0.0, 2.0, 3.0]) / 7  # rms_e of draws 0, 2, 3
    assert s["metrics"]["rms_e"] == {"median": float(np.median(good)), "p95": float(np.percentile(good, 95)),
                                     "max": 3 / 7}
