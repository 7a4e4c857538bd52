"""``pneucas reproduce``: the figure table, the files written, and the summary numbers.

The full 20 s matrix is timed in ``bench/bench_reproduce.py``, not here; these tests run a
reduced set (two runs, 4 s) so they finish in a few seconds.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from pneucas import reproduce as rp
from pneucas.plotting import CLOSED_LOOP_PANELS, OPEN_LOOP_PANELS
from pneucas.reproduce.matrix import RUNS, gain_set
from pneucas.simulate import simulate_closed_loop

DURATION = 4.0  # covers the first ramp plateau (2-4 s), so steady-state error is defined
ONLY = ("smc/ramp/comp", "dabsmc-s2/ramp/comp")


def test_figure_table_covers_chapter_6_without_gaps():
    numbers = [f.number for f in rp.FIGURES]
    assert len(numbers) == len(set(numbers)), "a figure number appears twice"
    chapter6 = sorted(int(n.split(".")[1]) for n in numbers if n.startswith("6."))
    assert chapter6 == [1, 2, 3, 4] + list(range(7, 50))
    assert "4.8" in numbers
    for f in rp.FIGURES:
        assert f.run in rp.RUNS, f"{f.number}: unknown run {f.run}"
        assert f.filename == f"fig{f.number.replace('.', '_')}.png"
        kind = rp.RUNS[f.run].kind
        if kind == "closed":
            assert f.panels in CLOSED_LOOP_PANELS, f.number
        elif kind == "open":
            assert f.panels[5:] in OPEN_LOOP_PANELS, f.number


@pytest.mark.parametrize("number, run, panels", [
    ("6.7", "smc/ramp/nofric", "tracking"), ("6.8", "smc/ramp/nofric", "states"),
    ("6.9", "smc/dsine/nofric", "tracking"), ("6.10", "smc/ramp/uncomp", "tracking"),
    ("6.11", "smc/dsine/uncomp", "tracking"), ("6.12", "smc/ramp/comp", "tracking"),
    ("6.13", "smc/ramp/comp", "states"), ("6.14", "smc/dsine/comp", "tracking"),
    ("6.15", "cascade/ramp/nofric", "tracking"), ("6.21", "cascade/ramp/comp", "states"),
    ("6.23", "backstepping/ramp/nofric", "tracking"), ("6.30", "backstepping/dsine/comp", "tracking"),
    ("6.31", "dabsmc-s1/ramp/nofric", "tracking"), ("6.32", "dabsmc-s1/ramp/nofric", "states"),
    ("6.35", "dabsmc-s1/ramp/uncomp", "states"), ("6.36", "dabsmc-s1/dsine/uncomp", "tracking"),
    ("6.37", "dabsmc-s2/ramp/comp", "tracking"), ("6.38", "dabsmc-s2/ramp/comp", "friction_estimate"),
    ("6.40", "dabsmc-s2/dsine/comp", "friction_estimate"), ("6.41", "dabsmc/ramp/comp", "tracking"),
    ("6.42", "dabsmc/ramp/comp", "acceleration_estimate"), ("6.44", "dabsmc/dsine/comp", "acceleration_estimate"),
    ("6.45", "flowmap", "flow_map"), ("6.46", "dabsmc-obs/ramp/comp", "tracking"),
    ("6.47", "dabsmc-obs/ramp/comp", "pressure_estimate"), ("6.49", "dabsmc-obs/dsine/comp", "pressure_estimate"),
])
def test_figure_mapping_follows_the_thesis_text(number, run, panels):
    fig = {f.number: f for f in rp.FIGURES}[number]
    assert (fig.run, fig.panels) == (run, panels)


def test_runs_cover_the_matrix():
    r = rp.RUNS
    for c in ("smc", "cascade", "backstepping", "dabsmc"):
        for traj in ("ramp", "dsine"):
            assert (r[f"{c}/{traj}/nofric"].friction, r[f"{c}/{traj}/nofric"].compensation) == ("none", "none")
            assert (r[f"{c}/{traj}/uncomp"].friction, r[f"{c}/{traj}/uncomp"].compensation) == ("lugre", "none")
            assert r[f"{c}/{traj}/comp"].compensation == ("adaptive" if c == "dabsmc" else "model")
    assert r["dabsmc-s1/ramp/nofric"].stage == 1 and r["dabsmc-s2/ramp/comp"].stage == 2
    assert r["dabsmc-obs/dsine/comp"].observer == "pressure"


def test_thesis_stage_sets():
    g1, _ = rp.gain_set(rp.RUNS["dabsmc-s1/ramp/nofric"], "thesis")
    g3, _ = rp.gain_set(rp.RUNS["dabsmc/ramp/comp"], "thesis")
    assert all(g1.values[k] == 0.0 for k in ("Gamma1", "Gamma2", "Gamma3", "eta"))
    assert g1.options["acceleration"] == "measured"
    assert {k: g1.values[k] for k in ("k1", "k2", "k3")} == {k: g3.values[k] for k in ("k1", "k2", "k3")}
    assert g3.values["Gamma2"] > 0


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep")
    lines = []
    summary = rp.reproduce(out, progress=lines.append, only=ONLY, duration=DURATION, gain_sets=("thesis",),
                           sensors=("ideal",), jobs=2)
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return out, summary, rows, lines


def test_reduced_run_writes_the_figures_and_summary(reduced):
    out, summary, rows, lines = reduced
    assert summary == out / "summary.md"
    expected = {f.filename for f in rp.FIGURES if f.run in ONLY}
    assert expected == {"fig6_12.png", "fig6_13.png", "fig6_37.png", "fig6_38.png"}
    written = {p.name for p in out.glob("fig*.png")}
    assert written == expected
    for name in expected:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [r["run"] for r in rows] == list(ONLY)
    assert all(r["gain_set"] == "thesis" and r["status"] == "ok" for r in rows)
    with open(out / "summary.csv", newline="") as f:
        assert tuple(next(csv.reader(f))) == rp.SUMMARY_COLUMNS
    text = summary.read_text()
    for heading in ("## Closed loop, thesis gain sets", "## Chapter-6 claims, thesis gains", "## Figures"):
        assert heading in text
    assert all(run in text for run in ONLY)
    assert any(line.startswith("[") for line in lines) and lines[-1].startswith("done in")


def _independent(res):
    """The summary numbers recomputed from the raw columns, without reproduce's code."""
    t, e = res.t, res["e"]
    late = t >= 1.0
    window = (t >= 3.5) & (t <= 4.0)  # last 0.5 s of the plateau 2-4 s
    d = res["F_f_hat"] - res["F_f"]
    return {
        "rms_e_mm": 1e3 * math.sqrt(sum(x * x for x in e) / len(e)),
        "max_e_mm": 1e3 * max(abs(x) for x in e),
        "rms_e_after1s_mm": 1e3 * float(np.sqrt(np.mean(e[late] ** 2))),
        "max_e_after1s_mm": 1e3 * float(np.max(np.abs(e[late]))),
        "ss_e_0.1_mm": 1e3 * float(np.mean(np.abs(e[window]))),
        "ss_e_max_mm": 1e3 * float(np.mean(np.abs(e[window]))),
        "rms_u_V": float(np.sqrt(np.mean(res["u"] ** 2))),
        "ff_err_min_N": float(d.min()), "ff_err_max_N": float(d.max()),
        "ff_err_min_after1s_N": float(d[late].min()), "ff_err_max_after1s_N": float(d[late].max()),
    }


def test_summary_numbers_equal_an_independent_computation(reduced):
    _, _, rows, _ = reduced
    row = next(r for r in rows if r["run"] == "dabsmc-s2/ramp/comp")
    gains, _ = rp.gain_set(rp.RUNS["dabsmc-s2/ramp/comp"], "thesis")
    res = simulate_closed_loop("dabsmc", "ramp", gains, friction="lugre", compensation="adaptive", duration=DURATION)
    for key, value in _independent(res).items():
        assert float(row[key]) == pytest.approx(value, rel=1e-8, abs=1e-9), key
    assert row["ss_e_0.05_mm"] == "" and row["p_err_max_after1s_kPa"] == ""  # plateau not reached, no observer


def test_bad_arguments():
    with pytest.raises(ValueError, match="no run matches"):
        rp.reproduce("/tmp/unused-pneucas-rep", only=["nope/*"])
    with pytest.raises(ValueError, match="gain set"):
        rp.reproduce("/tmp/unused-pneucas-rep", gain_sets=("best",))


def test_output_does_not_depend_on_the_worker_count(reduced, tmp_path):
    _, _, rows, _ = reduced
    rp.reproduce(tmp_path, only=["smc/ramp/comp"], duration=DURATION, gain_sets=("thesis",), sensors=("ideal",), jobs=1)
    with open(tmp_path / "summary.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row == next(r for r in rows if r["run"] == "smc/ramp/comp")


def test_dabsmc_runs_exact_by_default_and_neglected_as_own_rows():
    for traj in ("ramp", "dsine"):
        for name in ("dabsmc-s2", "dabsmc", "dabsmc-obs"):
            exact, neglected = rp.RUNS[f"{name}/{traj}/comp"], rp.RUNS[f"{name}-neglected/{traj}/comp"]
            assert dict(exact.options) == {"fhat_dot": "exact"} and dict(neglected.options) == {"fhat_dot": "neglected"}
            assert (exact.stage, exact.observer) == (neglected.stage, neglected.observer)
            for which in ("thesis", "hand"):
                assert rp.gain_set(exact, which)[0].options["fhat_dot"] == "exact"
                assert rp.gain_set(neglected, which)[0].options["fhat_dot"] == "neglected"
    # the figures show the exact law
    assert all("neglected" not in f.run for f in rp.FIGURES)
    # a tuned set (it pins "neglected": tuned before the option existed) runs the exact law in the default rows
    tuned, note = rp.gain_set(rp.RUNS["dabsmc/ramp/comp"], "tuned")
    if tuned is not None:
        assert tuned.options["fhat_dot"] == "exact" and note == "dabsmc_tuned.toml (tuning/results/dabsmc/report.md)"
    assert rp.gain_set(rp.RUNS["dabsmc-s1/ramp/uncomp"], "tuned")[0] is None  # tuned for the compensated loop only


def test_rig_sensors_rows_equal_a_direct_simulation(tmp_path):
    from pneucas.sensors import shipped_sensors

    only = ("dabsmc-obs/ramp/comp",)
    rp.reproduce(tmp_path, only=only, duration=1.5, gain_sets=("thesis",), sensors=("ideal", "fast_rig"), jobs=1)
    with open(tmp_path / "summary.csv", newline="") as f:
        rows = {r["sensors"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"ideal", "fast_rig"}
    assert rows["ideal"]["figures"] and not rows["fast_rig"]["figures"]  # figures: thesis set, ideal feedback
    assert {p.name for p in tmp_path.glob("fig*.png")} == {"fig6_46.png", "fig6_47.png"}
    gains, _ = rp.gain_set(rp.RUNS[only[0]], "thesis")
    for name, sensors in (("ideal", None), ("fast_rig", shipped_sensors("fast_rig"))):
        res = simulate_closed_loop("dabsmc", "ramp", gains, compensation="adaptive", observer="pressure", duration=1.5,
                                   sensors=sensors)
        late = res.t >= 1.0
        assert float(rows[name]["rms_e_after1s_mm"]) == pytest.approx(1e3 * np.sqrt(np.mean(res.e[late] ** 2)), rel=1e-8)
        assert float(rows[name]["mean_abs_du_V"]) == pytest.approx(np.mean(np.abs(np.diff(res.u))), rel=1e-8)
    assert rows["ideal"]["rms_e_after1s_mm"] != rows["fast_rig"]["rms_e_after1s_mm"]
    text = (tmp_path / "summary.md").read_text()
    assert "| claim | thesis, ideal feedback | thesis, fast_rig |" in text


def _row(run, **values):
    base = {"run": run, "gain_set": "thesis", "sensors": "ideal", "status": "ok"}
    return base | values


def test_claim_c6_uses_the_tracking_targets():
    """C6 (only the displacement needed, with the observer) holds when both references track:
    RMS e after 1 s <= 0.3 mm, <= 2 % saturated, mean |du| <= 0.1 V."""
    good = {"rms_e_after1s_mm": 0.29, "sat_pct": 1.9, "mean_abs_du_V": 0.09}
    rows = [_row("dabsmc-obs/ramp/comp", **good), _row("dabsmc-obs/dsine/comp", **good)]
    assert next(c for c in rp.claims(rows) if c["id"] == "C6")["holds"] is True
    for key, bad in (("rms_e_after1s_mm", 0.31), ("sat_pct", 2.1), ("mean_abs_du_V", 0.11), ("rms_e_after1s_mm", math.nan)):
        rows = [_row("dabsmc-obs/ramp/comp", **good), _row("dabsmc-obs/dsine/comp", **(good | {key: bad}))]
        assert next(c for c in rp.claims(rows) if c["id"] == "C6")["holds"] is False, key
    assert next(c for c in rp.claims([]) if c["id"] == "C6")["holds"] is None


def test_claim_c4_is_not_judged_on_a_saturated_loop():
    """Two loops in the same ±5 V limit cycle have the same error: that says nothing about the
    observer, so such a case does not count."""
    sat = {"rms_e_after1s_mm": 20.0, "max_e_after1s_mm": 34.0, "sat_pct": 95.0}
    rows = [_row(f"{run}/{traj}/comp", **sat) for run in ("dabsmc", "dabsmc-obs") for traj in ("ramp", "dsine")]
    c4 = next(c for c in rp.claims(rows) if c["id"] == "C4")
    assert c4["holds"] is None and "saturates" in c4["detail"]
    ok = {"rms_e_after1s_mm": 0.1, "max_e_after1s_mm": 0.5, "sat_pct": 0.0}
    rows = [_row(f"dabsmc/{t}/comp", **ok) for t in ("ramp", "dsine")] + \
        [_row(f"dabsmc-obs/{t}/comp", **(ok | {"rms_e_after1s_mm": 0.124})) for t in ("ramp", "dsine")]
    assert next(c for c in rp.claims(rows) if c["id"] == "C4")["holds"] is True
    rows[-1]["rms_e_after1s_mm"] = 0.126
    assert next(c for c in rp.claims(rows) if c["id"] == "C4")["holds"] is False


def test_the_tuned_sets_ship_with_the_package():
    """An installed ``pneucas reproduce`` has the tuned sets (issue 21 item 9a: they lived in the
    source checkout's tuning/results, which pip does not install): they are package data."""
    import tomllib
    from importlib.resources import files

    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text(encoding="utf-8"))
    assert "data/gains/*.toml" in pyproject["tool"]["setuptools"]["package-data"]["pneucas"]
    for controller in ("smc", "cascade", "backstepping", "dabsmc"):
        assert files("pneucas").joinpath("data", "gains", f"{controller}_tuned.toml").is_file()
        g, note = gain_set(next(r for r in RUNS.values() if r.controller == controller and r.compensation != "none"
                                and r.stage in (0, 3)), "tuned")
        assert g is not None and note.startswith(f"{controller}_tuned.toml"), note
