"""Test power for ``pneucas.reproduce`` (issue 21 item 8, group B; ``docs/mutation.md`` section B).

* The claims' judgement rules at their exact boundaries (strict "better", inclusive bounds and
  tolerances), on hand-made summary rows: a case that is missing, failed or evidence only does
  not decide a claim.
* ``run_metrics`` and ``open_loop_findings`` on hand-made runs whose numbers are known in closed
  form (binary sample times, so every boundary sample is exact).
* The text of ``summary.csv``/``summary.md`` pieces, the gain-set and sensor-set lookups, the
  job grouping and the progress line.  No simulation runs here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneucas import Params
from pneucas.reproduce.claims import claims, flow_monotone, metric
from pneucas.reproduce import tables
from pneucas.reproduce.matrix import RUNS, gain_set, sensor_set
from pneucas.reproduce.metrics import open_loop_findings, run_metrics
from pneucas.reproduce.run import Job, _progress_line, _selected
from pneucas.result import SimResult


def _row(run, which="thesis", sensors="ideal", status="ok", **values):
    return {"run": run, "gain_set": which, "sensors": sensors, "status": status} | values


def _claim(rows, cid, **kw):
    return next(c for c in claims(rows, **kw) if c["id"] == cid)


# -- metric -------------------------------------------------------------------------------------------------------


def test_metric_picks_the_row_of_the_gain_set_and_sensors():
    rows = [_row("smc/ramp/comp", rms_e_after1s_mm=1.0), _row("smc/ramp/comp", "hand", rms_e_after1s_mm=2.0),
            _row("smc/ramp/comp", sensors="fast_rig", rms_e_after1s_mm=3.0),
            _row("smc/dsine/comp", status="failed: P2 became -1", rms_e_after1s_mm=4.0)]
    assert metric(rows, "smc/ramp/comp") == 1.0
    assert metric(rows, "smc/ramp/comp", "hand") == 2.0
    assert metric(rows, "smc/ramp/comp", sensors="fast_rig") == 3.0
    assert math.isnan(metric(rows, "smc/dsine/comp"))  # failed: NaN, not its number
    assert math.isnan(metric(rows, "smc/ramp/comp", key="sat_pct"))  # no such column
    assert metric(rows, "cascade/ramp/comp") is None


# -- the claims ---------------------------------------------------------------------------------------------------


def _c1_rows(smc, cascade, back, traj="ramp", cond="comp"):
    return [_row(f"{c}/{traj}/{cond}", rms_e_after1s_mm=v) for c, v in (("smc", smc), ("cascade", cascade),
                                                                         ("backstepping", back))]


def test_c1_needs_a_strict_order_in_every_case_run():
    assert _claim(_c1_rows(1.0, 2.0, 3.0), "C1")["holds"] is True
    assert _claim(_c1_rows(1.0, 2.0, 2.0), "C1")["holds"] is False  # equal is not better
    assert _claim(_c1_rows(2.0, 2.0, 3.0), "C1")["holds"] is False
    rows = _c1_rows(1.0, 2.0, 3.0) + _c1_rows(1.0, 3.0, 2.0, "dsine", "nofric")
    c1 = _claim(rows, "C1")
    assert c1["holds"] is False and c1["detail"].count("(") == 2  # both cases judged
    assert "dsine/nofric: SMC 1, cascade 3, backstepping 2 mm (does not hold)" in c1["detail"]
    assert _claim(_c1_rows(1.0, 2.0, 3.0)[:2], "C1")["holds"] is None  # a controller missing: not run
    assert _claim([], "C1") == {"id": "C1", "claim": _claim([], "C1")["claim"], "holds": None, "detail": "not run"}


def _c2_rows(d, smc, cascade, back, traj="ramp"):
    rows = [_row(f"dabsmc/{traj}/comp", rms_e_after1s_mm=d, max_e_after1s_mm=2 * d)]
    for c, v in (("smc", smc), ("cascade", cascade), ("backstepping", back)):
        if v is not None:
            rows.append(_row(f"{c}/{traj}/comp", rms_e_after1s_mm=v, max_e_after1s_mm=2 * v))
    return rows


def test_c2_compares_with_the_best_classic_that_ran():
    assert _claim(_c2_rows(0.5, 0.6, 0.7, 0.8), "C2")["holds"] is True
    assert _claim(_c2_rows(0.6, 0.6, 0.7, 0.8), "C2")["holds"] is False  # equal is not better
    assert _claim(_c2_rows(0.65, 0.8, 0.6, 0.7), "C2")["holds"] is False  # the best is cascade here
    c2 = _claim(_c2_rows(0.65, 0.8, 0.6, 0.7), "C2")
    assert "best compensated classic cascade 0.6 mm (max 1.2)" in c2["detail"] and "max 1.3" in c2["detail"]
    rows = _c2_rows(0.5, 0.6, None, None)
    rows[1]["status"] = "failed: x"  # a failed classic is not the best
    rows += [_row("cascade/ramp/comp", rms_e_after1s_mm=0.55, max_e_after1s_mm=1.0)]
    c2 = _claim(rows, "C2")
    assert c2["holds"] is True and "classic cascade 0.55 mm" in c2["detail"]
    assert _claim(_c2_rows(0.5, None, None, None), "C2")["holds"] is None  # nothing to compare with
    rows = _c2_rows(0.5, 0.6, 0.7, 0.8) + [_row("dabsmc-neglected/ramp/comp", rms_e_after1s_mm=0.9)]
    c2 = _claim(rows, "C2")
    assert c2["holds"] is True and "F_hat' neglected DAB-SMC 0.9 mm (does not hold)" in c2["detail"]  # evidence only


def _c3_row(run, lo, hi):
    return _row(run, ff_err_min_after1s_N=lo, ff_err_max_after1s_N=hi, ff_err_min_N=lo - 5, ff_err_max_N=hi + 5)


def test_c3_bounds_are_inclusive_and_evidence_rows_do_not_decide():
    assert _claim([_c3_row("dabsmc/ramp/comp", -15.0, 15.0)], "C3")["holds"] is True
    assert _claim([_c3_row("dabsmc/ramp/comp", math.nextafter(-15.0, -16), 0.0)], "C3")["holds"] is False
    assert _claim([_c3_row("dabsmc/ramp/comp", 0.0, math.nextafter(15.0, 16))], "C3")["holds"] is False
    rows = [_c3_row("dabsmc-s2/dsine/comp", -1.0, 1.0), _c3_row("dabsmc-neglected/ramp/comp", -40.0, 40.0)]
    c3 = _claim(rows, "C3")
    assert c3["holds"] is True and "dabsmc-neglected/ramp/comp (evidence only): -40 .. 40 N after 1 s" in c3["detail"]
    assert "(-45 .. 45 N whole run) (does not hold)" in c3["detail"]
    assert _claim([_c3_row("dabsmc/ramp/comp", math.nan, math.nan)], "C3")["holds"] is None  # no friction estimate


def _c4_rows(base, v, base_max=1.0, v_max=1.0, sat=0.0, traj="ramp"):
    return [_row(f"dabsmc/{traj}/comp", rms_e_after1s_mm=base, max_e_after1s_mm=base_max, sat_pct=sat),
            _row(f"dabsmc-obs/{traj}/comp", rms_e_after1s_mm=v, max_e_after1s_mm=v_max)]


def test_c4_tolerance_is_inclusive_and_relative_both_ways():
    assert _claim(_c4_rows(0.5, 0.625), "C4")["holds"] is True  # +25 % exactly (binary fractions)
    assert _claim(_c4_rows(0.5, 0.375), "C4")["holds"] is True  # -25 % exactly
    assert _claim(_c4_rows(0.5, 0.3125), "C4")["holds"] is False  # -37.5 %
    assert _claim(_c4_rows(0.5, 0.5, 1.0, 1.375), "C4")["holds"] is False  # max abs e +37.5 %
    assert _claim(_c4_rows(0.5, 0.5, 1.0, 0.75), "C4")["holds"] is True
    assert _claim(_c4_rows(0.5, 0.625), "C4", rel_tol=0.125)["holds"] is False
    assert _claim(_c4_rows(0.5, 0.5625), "C4", rel_tol=0.125)["holds"] is True
    c4 = _claim(_c4_rows(0.5, 0.625), "C4")
    assert "ramp, stage 3, alpha 1.4: RMS e 0.5 -> 0.625 mm (+25%), max abs e 1 -> 1 mm (+0%) (holds)" in c4["detail"]
    # sat_pct at the target counts (<= 2 %), one ulp above does not
    assert _claim(_c4_rows(0.5, 0.5, sat=2.0), "C4")["holds"] is True
    assert _claim(_c4_rows(0.5, 0.5, sat=math.nextafter(2.0, 3.0)), "C4")["holds"] is None


def test_c4_evidence_rows_are_reported_but_do_not_decide():
    rows = _c4_rows(0.5, 0.5) + [_row("dabsmc-obs-a1/ramp/comp", rms_e_after1s_mm=5.0, max_e_after1s_mm=9.0)]
    c4 = _claim(rows, "C4")
    assert c4["holds"] is True and "alpha 1 (evidence only): RMS e 0.5 -> 5 mm (+900%)" in c4["detail"]
    rows = [_row("dabsmc-s1/dsine/uncomp", rms_e_after1s_mm=1.0, max_e_after1s_mm=2.0, sat_pct=0.0),
            _row("dabsmc-s1-obs/dsine/uncomp", rms_e_after1s_mm=3.0, max_e_after1s_mm=2.0)]
    c4 = _claim(rows, "C4")
    assert c4["holds"] is None and "dsine, stage 1, no compensation (evidence only)" in c4["detail"]


def test_c5_compensation_must_reduce_the_error_strictly():
    rows = [_row("smc/ramp/uncomp", rms_e_after1s_mm=2.0), _row("smc/ramp/comp", rms_e_after1s_mm=1.0)]
    assert _claim(rows, "C5")["holds"] is True
    rows[1]["rms_e_after1s_mm"] = 2.0
    assert _claim(rows, "C5")["holds"] is False
    # DAB-SMC stage 2 (compensated) against stage 1 (uncompensated)
    rows = [_row("dabsmc-s1/dsine/uncomp", rms_e_after1s_mm=2.0), _row("dabsmc-s2/dsine/comp", rms_e_after1s_mm=3.0)]
    c5 = _claim(rows, "C5")
    assert c5["holds"] is False and c5["detail"] == "dabsmc-s2 dsine: 2 -> 3 mm (does not hold)"


def test_c6_targets_are_inclusive_and_the_detail_names_the_feedback():
    at = {"rms_e_after1s_mm": 0.3, "sat_pct": 2.0, "mean_abs_du_V": 0.1}
    rows = [_row(f"dabsmc-obs/{t}/comp", **at) for t in ("ramp", "dsine")]
    c6 = _claim(rows, "C6")
    assert c6["holds"] is True and c6["detail"].startswith("measured: x_p and v_p, exact (ideal feedback); ramp: ")
    rows = [_row(f"dabsmc-obs/{t}/comp", sensors="slow_rig", **at) for t in ("ramp",)]
    c6 = _claim(rows, "C6", sensors="slow_rig")
    assert c6["holds"] is True and c6["detail"].startswith("measured: only the position, by the rig 'slow_rig'")
    rows[0]["sat_pct"] = math.nextafter(2.0, 3.0)
    assert _claim(rows, "C6", sensors="slow_rig")["holds"] is False
    assert _claim(rows, "C6")["holds"] is None  # no ideal row


def test_flow_monotone_reports_the_canonical_flow_non_increasing():
    P = Params.canonical()
    text = flow_monotone(P)
    assert ": yes (largest increase between grid points " in text and "(6.13), (P - P_hat)(m' - m_hat') <= 0, holds" in text
    assert f"(P from {0.5 * P.P_atm / 1e3:.0f} to {1.2 * P.P_s / 1e3:.0f} kPa)" in text  # the grid's ends


# -- run metrics by hand ------------------------------------------------------------------------------------------

DT = 1 / 64  # s: exact in binary, so t = 1, 3.5, 4 s are samples


def _closed(e, u, info, **extra):
    n = e.size
    t = np.arange(n) * DT
    cols = {"e": e, "u": u, "x_p": 0.5 * e, **extra}
    return SimResult(t, tuple(cols), np.column_stack(list(cols.values())), info=info)


def test_run_metrics_on_a_hand_made_ramp_run():
    n = int(4.25 / DT) + 1  # to 4.25 s: the first plateau (2-4 s) ends inside the run
    k = np.arange(n)
    e = 1e-3 * np.where(k % 2 == 0, 1.0, -3.0)  # m
    u = np.where(k % 4 == 0, 5.0, np.where(k % 4 == 1, -5.0, 1.0))  # V: half the samples at +-u_max
    F_f = np.full(n, 10.0)
    F_f_hat = F_f + np.where(k * DT >= 1.0, 2.0, -7.0)  # N: the first second is excluded from *_after1s
    P1 = np.full(n, 3e5)
    P1_hat = P1 + 100.0 * k  # Pa
    res = _closed(e, u, {"trajectory": "ramp", "compensation": "model", "friction": "lugre"}, F_f=F_f,
                  F_f_hat=F_f_hat, P1=P1, P2=P1, P1_hat=P1_hat, P2_hat=P1)
    m = run_metrics(res, 5.0)
    late = k >= 64  # t >= 1 s, sample 64 included
    assert m["rms_e_mm"] == pytest.approx(math.sqrt((1 + 9) / 2) if n % 2 == 0 else
                                          math.sqrt((np.sum(k % 2 == 0) * 1 + np.sum(k % 2 == 1) * 9) / n), rel=1e-12)
    assert m["max_e_mm"] == pytest.approx(3.0, rel=1e-12) and m["max_abs_x_p_mm"] == pytest.approx(1.5, rel=1e-12)
    n_late_even = np.sum(late & (k % 2 == 0))
    assert m["rms_e_after1s_mm"] == pytest.approx(math.sqrt((n_late_even + 9 * (late.sum() - n_late_even)) / late.sum()),
                                                  rel=1e-12)
    assert m["sat_pct"] == 100 * np.sum(k % 4 < 2) / n  # |u| >= u_max: the limit itself counts
    assert m["rms_u_V"] == pytest.approx(math.sqrt(np.mean(u ** 2)), rel=1e-12)
    assert m["mean_abs_du_V"] == pytest.approx(np.mean(np.abs(np.diff(u))), rel=1e-12)
    window = (k >= 224) & (k <= 256)  # 3.5 .. 4.0 s, both ends
    assert m["ss_e_0.1_mm"] == pytest.approx(1e3 * np.mean(np.abs(e[window])), rel=1e-12)
    assert m["ss_e_max_mm"] == m["ss_e_0.1_mm"]
    assert all(math.isnan(m[f"ss_e_{lv}_mm"]) for lv in ("0.05", "0.025", "0.0125", "0"))  # plateaus not reached
    assert (m["ff_err_min_N"], m["ff_err_max_N"], m["ff_err_min_after1s_N"], m["ff_err_max_after1s_N"]) == \
        (-7.0, 2.0, 2.0, 2.0)
    assert m["p_err_max_after1s_kPa"] == pytest.approx(0.1 * (n - 1), rel=1e-12)
    assert m["p_err_final_kPa"] == pytest.approx(0.1 * (n - 1), rel=1e-12)


def test_run_metrics_leave_out_what_does_not_apply():
    n = 129  # 2 s
    e = np.linspace(-1e-3, 1e-3, n)
    u = np.full(n, 5.0)
    res = _closed(e, u, {"trajectory": "dsine", "compensation": "model", "friction": "none"},
                  F_f=np.zeros(n), F_f_hat=np.ones(n))
    m = run_metrics(res, 6.0)  # a 6 V limit: nothing saturates
    assert m["sat_pct"] == 0.0 and m["mean_abs_du_V"] == 0.0
    assert math.isnan(m["ss_e_max_mm"]) and math.isnan(m["ss_e_0.1_mm"])  # not a ramp
    assert all(math.isnan(m[k]) for k in ("ff_err_min_N", "ff_err_max_after1s_N", "p_err_final_kPa"))  # no friction
    short = _closed(e[:60], u[:60], {"trajectory": "ramp"})  # under 1 s
    m = run_metrics(short)
    assert math.isnan(m["rms_e_after1s_mm"]) and math.isnan(m["max_e_after1s_mm"])
    assert m["sat_pct"] == 100.0


def test_open_loop_findings_count_deadband_intervals_by_hand():
    """u inside the deadband (|u| <= u_db, the edge included) on samples 10..29 (20 samples,
    0.3125 s) and 40..44 (5 samples, 0.078 s < 0.1 s: too short), and from 60 to the end."""
    P = Params.canonical()
    n = 80
    k = np.arange(n)
    u = np.full(n, 2.0)
    u[10:30] = P.u_db  # on the edge: inside
    u[40:45] = -0.1
    u[60:] = 0.0
    v = 1e-3 * (k + 1)  # m/s
    F_f = -(k + 2.0)  # N
    P1, P2 = 2e5 + 1e3 * k, 4e5 - 1e3 * k
    x_p = 1e-3 * (k - 30.0)
    t = k * DT
    cols = {"u": u, "v_p": v, "F_f": F_f, "P1": P1, "P2": P2, "x_p": x_p}
    res = SimResult(t, tuple(cols), np.column_stack(list(cols.values())))
    f = open_loop_findings(res, P)
    # runs (samples since entering): settled from the 4th sample of an interval on (3 DT = 0.047 < 0.05 s)
    assert f["v_p_max_in_deadband"] == pytest.approx(1e-3 * 80) and f["F_f_max_in_deadband"] == 81.0
    assert f["deadband_intervals"] == 2  # ends 29 and 79 (the last sample ends one)
    assert f["v_p_end_deadband"] == pytest.approx(1e-3 * 80) and f["F_f_end_deadband"] == 81.0
    assert (f["P_min_kPa"], f["P_max_kPa"]) == (pytest.approx(200 - 0 * 1), pytest.approx(400.0))
    assert (f["x_p_min_mm"], f["x_p_max_mm"]) == (pytest.approx(-30.0), pytest.approx(49.0))
    assert f["v_p_max"] == pytest.approx(0.08) and f["F_f_max"] == 81.0 and f["F_f_final"] == 81.0
    # without the final interval the two ends are 29 (counted) and 44 (too short)
    cut = SimResult(t[:55], tuple(cols), np.column_stack(list(cols.values()))[:55])
    f = open_loop_findings(cut, P)
    assert f["deadband_intervals"] == 1 and f["v_p_end_deadband"] == pytest.approx(0.03) and f["F_f_end_deadband"] == 31.0
    assert f["v_p_max_in_deadband"] == pytest.approx(0.045)  # sample 44 (settled, in the short interval)
    never = SimResult(t[:9], tuple(cols), np.column_stack(list(cols.values()))[:9])
    f = open_loop_findings(never, P)
    assert f["deadband_intervals"] == 0 and math.isnan(f["v_p_end_deadband"]) and f["v_p_max_in_deadband"] == 0.0


# -- tables, gain sets, jobs --------------------------------------------------------------------------------------


def test_fmt_and_csv_text():
    assert tables._fmt(math.nan) == "" and tables._fmt(1 / 3) == "0.3333" and tables._fmt(1 / 3, 10) == "0.3333333333"
    assert tables._fmt(7) == "7" and tables._fmt("ok") == "ok"
    row = dict.fromkeys(tables.SUMMARY_COLUMNS, math.nan) | {"run": "smc/ramp/comp", "rms_e_mm": 2 / 3}
    lines = tables.csv_text([row]).splitlines()
    assert lines[0] == ",".join(tables.SUMMARY_COLUMNS)
    cells = lines[1].split(",")
    assert cells[0] == "smc/ramp/comp" and cells[tables.SUMMARY_COLUMNS.index("rms_e_mm")] == "0.6666666667"
    assert cells.count("") == len(tables.SUMMARY_COLUMNS) - 2


def test_claims_matrix_puts_each_columns_verdict_side_by_side():
    rows = _c1_rows(1.0, 2.0, 3.0) + [_row(f"{c}/ramp/comp", "hand", rms_e_after1s_mm=v)
                                      for c, v in (("smc", 3.0), ("cascade", 2.0), ("backstepping", 1.0))]
    L = tables.claims_matrix(rows, [("thesis", "ideal"), ("hand", "ideal"), ("thesis", "fast_rig")])
    assert L[0] == "| claim | thesis, ideal feedback | hand, ideal feedback | thesis, fast_rig |"
    assert L[1] == "|---|---|---|---|"
    c1 = next(line for line in L if line.startswith("| **C1**"))
    assert c1.endswith("| holds | **does not hold** | not evaluated |")
    assert len(L) == 2 + 6


def test_gain_set_lookups():
    with pytest.raises(ValueError, match="gain_sets: unknown gain set 'best'"):
        gain_set(RUNS["smc/ramp/comp"], "best")
    g, note = gain_set(RUNS["dabsmc-s1/ramp/nofric"], "thesis")
    assert note == "dabsmc_thesis_stage1.toml" and g.values["Gamma1"] == 0.0
    g, note = gain_set(RUNS["dabsmc-obs-a1/ramp/comp"], "thesis")
    assert g.observer["alpha"] == 1.0 and g.label.endswith("; observer alpha = 1") and g.options["fhat_dot"] == "exact"
    g, _ = gain_set(RUNS["dabsmc-obs/ramp/comp"], "thesis")
    assert "alpha" not in g.observer  # no override: the set's (default 1.4)
    assert gain_set(RUNS["smc/ramp/uncomp"], "tuned") == (None, "tuned sets: compensated runs (DAB-SMC stage 3) only")
    assert gain_set(RUNS["dabsmc-s2/ramp/comp"], "tuned")[0] is None  # stage 2
    g, note = gain_set(RUNS["smc/ramp/comp"], "tuned")
    assert note == "smc_tuned.toml (tuning/results/smc/report.md)"
    assert sensor_set("ideal") is None and sensor_set("fast_rig").position_noise > 0


def test_selected_and_job_grouping():
    assert _selected("smc/ramp/comp", None) and _selected("smc/ramp/comp", ["cascade/*", "smc/*/comp"])
    assert not _selected("smc/ramp/comp", ["smc/dsine/*"]) and not _selected("smc/ramp/comp", [])
    obs, plain = RUNS["dabsmc-obs/ramp/comp"], RUNS["dabsmc-obs-a1/ramp/comp"]
    a, b = Job(obs, "thesis", "ideal", gain_set(obs, "thesis")[0]), Job(plain, "thesis", "ideal",
                                                                        gain_set(plain, "thesis")[0])
    assert a.config()[-2:] == (1.4, "ideal") and b.config()[-2:] == (1.0, "ideal")  # alpha splits the builds
    smc = RUNS["smc/ramp/comp"]
    c = Job(smc, "thesis", "fast_rig", gain_set(smc, "thesis")[0])
    assert c.config()[-2:] == (None, "fast_rig") and c.key == ("smc/ramp/comp", "thesis", "fast_rig")
    assert Job(RUNS["open/sine"]).config() == ("open", "open/sine")


def test_progress_line():
    smc = RUNS["smc/ramp/comp"]
    job = Job(smc, "thesis", "ideal", gain_set(smc, "thesis")[0])
    rec = {"status": "ok", "sim_s": 1.25, "fig_s": 0.5, "metrics": {"rms_e_mm": 0.123, "max_e_mm": 4.567}}
    assert _progress_line(job, rec) == ("smc/ramp/comp [thesis, ideal]: rms e 0.12 mm, max |e| 4.57 mm "
                                        "(1.2 s sim, 0.5 s draw)")
    rec = {"status": "failed: P2 became -1", "sim_s": 0.0, "fig_s": 0.0, "metrics": {}}
    assert _progress_line(job, rec) == "smc/ramp/comp [thesis, ideal]: failed: P2 became -1 (0.0 s sim, 0.0 s draw)"
    opened = Job(RUNS["open/sine"], figures=("a", "b"))
    rec = {"status": "ok", "sim_s": 2.0, "fig_s": 1.0, "metrics": {"P_min_kPa": 200.4, "P_max_kPa": 399.6}}
    assert _progress_line(opened, rec) == "open/sine: P 200..400 kPa (2.0 s sim, 2 fig, 1.0 s draw)"
    static = Job(RUNS["flowmap"])
    assert _progress_line(static, rec) == "flowmap: drawn (2.0 s sim, 1.0 s draw)"


def _closed_jobs():
    runs = ("smc/ramp/comp", "dabsmc-s2/ramp/comp", "dabsmc-obs/ramp/comp")
    jobs = [Job(RUNS[r], "thesis", "ideal", gain_set(RUNS[r], "thesis")[0]) for r in runs]
    jobs.append(Job(RUNS["smc/ramp/comp"], "tuned", "ideal", gain_set(RUNS["smc/ramp/comp"], "tuned")[0]))
    metrics = {"rms_e_mm": 1.5, "max_e_mm": 3.0, "rms_e_after1s_mm": 0.75, "max_e_after1s_mm": 2.0, "sat_pct": 0.5}
    records = {j.key: {"status": "ok", "metrics": dict(metrics)} for j in jobs}
    records[jobs[1].key]["status"] = "failed: P2 became -1 at t = 2 s"
    return jobs, records


def test_summary_rows_fill_each_column_by_its_rule():
    jobs, records = _closed_jobs()
    jobs.insert(0, Job(RUNS["open/sine"]))  # not a row
    rows = tables.summary_rows(jobs, records, 4.0)
    assert [(r["run"], r["gain_set"]) for r in rows] == [("smc/ramp/comp", "thesis"), ("dabsmc-s2/ramp/comp", "thesis"),
                                                         ("dabsmc-obs/ramp/comp", "thesis"), ("smc/ramp/comp", "tuned")]
    smc, s2, obs, _ = rows
    assert (smc["stage"], s2["stage"], obs["stage"]) == ("", 2, 3)  # a stage only for DAB-SMC
    assert (smc["observer_alpha"], obs["observer_alpha"]) == ("", 1.4)  # alpha only with the observer
    assert (smc["fhat_dot"], s2["fhat_dot"]) == ("", "exact")  # fhat_dot only for adaptive compensation
    assert s2["status"] == "failed: P2 became -1 at t = 2 s" and smc["duration_s"] == 4.0
    assert smc["rms_e_after1s_mm"] == 0.75 and math.isnan(smc["ss_e_0.1_mm"])  # not in the record: NaN
    assert set(smc) == set(tables.SUMMARY_COLUMNS)


def test_pivot_cells():
    rows = [_row("smc/ramp/comp", rms_e_after1s_mm=0.5, max_e_after1s_mm=1.25),
            _row("cascade/ramp/comp", status="failed: x", rms_e_after1s_mm=1.0, max_e_after1s_mm=1.0)]
    L = tables._pivot(rows, "thesis", "ideal")
    assert len(L) == 2 + 6 and L[1] == "|---|---|" + "---|" * 8
    comp = next(line for line in L if line.startswith("| ramp | friction, friction compensation |"))
    cells = comp.split(" | ")[2:]
    assert cells[0] == "0.5 (1.25)" and cells[1] == "failed" and cells[2] == "–"
    assert L[2].startswith("| ramp | no friction |") and L[-1].startswith("| dsine | friction, friction compensation |")


def test_markdown_headings_say_which_runs_the_figures_show():
    jobs, records = _closed_jobs()
    rows = tables.summary_rows(jobs, records, 4.0)
    L = tables.markdown(rows, jobs, records, Params.canonical(), [], {}, 4.0, {"ideal": "the thesis's ideal feedback"})
    heads = [line for line in L if line.startswith("## Closed loop")]
    assert heads == ["## Closed loop, thesis gain sets, ideal feedback — the figures show these runs",
                     "## Closed loop, tuned gain sets, ideal feedback"]
    assert "- dabsmc-s2/ramp/comp: failed: P2 became -1 at t = 2 s" in L
    assert "- sensors **ideal**: the thesis's ideal feedback" in L
    assert not any(line.startswith("## Open-loop") or line.startswith("## Pressure observer") for line in L)


def test_markdown_lists_an_alpha_override_as_a_gain_set_of_its_own():
    """The observer-alpha run (alpha = 1) uses the stage-3 gains with another alpha: the gain-set
    list names both, the override with its alpha; the same set on another run is listed once."""
    runs = ("dabsmc/ramp/comp", "dabsmc-obs/ramp/comp", "dabsmc-obs-a1/ramp/comp")
    jobs = [Job(RUNS[r], "thesis", "ideal", gain_set(RUNS[r], "thesis")[0]) for r in runs]
    records = {j.key: {"status": "ok", "metrics": {}} for j in jobs}
    rows = tables.summary_rows(jobs, records, 4.0)
    L = tables.markdown(rows, jobs, records, Params.canonical(), [], {}, 4.0, {})
    sets = [line for line in L if line.startswith("- **thesis** dabsmc stage 3: ")]
    assert len(sets) == 2 and sum("; observer alpha = 1 (" in line for line in sets) == 1, sets


def _open_record(P_min, P_max, v_end):
    f = {"P_min_kPa": P_min, "P_max_kPa": P_max, "x_p_min_mm": -1.0, "x_p_max_mm": 2.0, "v_p_max": 0.25,
         "F_f_max": 30.0, "deadband_intervals": 3, "v_p_end_deadband": v_end, "F_f_end_deadband": 12.5,
         "v_p_max_in_deadband": 0.01, "F_f_final": 4.0}
    return {"status": "ok", "metrics": f}


def test_open_loop_findings_are_judged_against_the_thesis_text():
    """Pressures within 200-400 kPa (inclusive), motion stopped if |v_p| < 1e-3 m/s at the ends."""
    job = Job(RUNS["open/dsine"])
    L = tables._open_loop([job], {job.key: _open_record(200.0, 400.0, 9.99e-4)}, 20.0)
    assert "| dsine | 200.0 .. 400.0 | -1.00 .. 2.00 | 0.250 | 30.0 | 3 | 1.0e-03 | 12.5 | 4.00 |" in L
    verdict = next(line for line in L if line.startswith("- dsine:"))
    assert "(within 200-400 kPa)" in verdict and "the motion stops in the deadband" in verdict
    assert "4.00 N at t = 20 s" in verdict
    L = tables._open_loop([job], {job.key: _open_record(199.5, 400.0, 1e-3)}, 20.0)
    verdict = next(line for line in L if line.startswith("- dsine:"))
    assert "(not within 200-400 kPa)" in verdict and "does not stop" in verdict
    L = tables._open_loop([job], {job.key: _open_record(200.0, 400.5, 0.0)}, 20.0)
    assert "(not within 200-400 kPa)" in next(line for line in L if line.startswith("- dsine:"))
    failed = {job.key: {"status": "failed: P1 became -1", "metrics": {}}}
    L = tables._open_loop([job], failed, 20.0)
    assert "| dsine | failed: P1 became -1 | | | | | | | |" in L and not any(x.startswith("- dsine") for x in L)
    assert tables._open_loop([], {}, 20.0) == []


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_draw_picks_the_figure_of_its_panels(tmp_path):
    """At 90 dpi with fixed margins: n panels are 8 in x (2.3 n + 0.6) in, a failed run's message
    8 x 3 in (``plotting``), so the pixel size of each PNG says which was drawn."""
    from pneucas.reproduce.figures import draw
    from pneucas.reproduce.matrix import Figure

    n = 65
    t = np.arange(n) * DT
    cols = {c: np.linspace(0.0, 1e-3, n) for c in ("u", "x_p", "v_p", "x_d", "e")}
    res = SimResult(t, tuple(cols), np.column_stack(list(cols.values())))
    P = Params.canonical()
    draw(Figure("9.1", "open/sine", "open_motion", "a"), res, tmp_path, P)
    assert _png_size(tmp_path / "fig9_1.png") == (720, round(90 * (2.3 * 3 + 0.6)))
    draw(Figure("9.2", "smc/ramp/comp", "tracking", "b"), res, tmp_path, P, label="thesis")
    assert _png_size(tmp_path / "fig9_2.png") == (720, round(90 * (2.3 * 3 + 0.6)))
    draw(Figure("9.3", "smc/ramp/comp", "tracking", "c"), None, tmp_path, P, error="P2 became -1", label="thesis")
    assert _png_size(tmp_path / "fig9_3.png") == (720, 270)


def test_plateaus_of_a_whole_20_s_ramp_run_by_hand():
    """e is a different constant on each plateau's last 0.5 s (and 5 mm elsewhere): each
    ss_e is that constant, the largest is ss_e_max."""
    n = 20 * 64 + 1
    t = np.arange(n) * DT
    e = np.full(n, 5e-3)
    levels = {0.1: 1e-4, 0.05: 3e-4, 0.025: 2e-4, 0.0125: 4e-4, 0.0: 0.5e-4}  # plateau x_d -> e, m
    for (start, end, x_d) in ((2, 4, 0.1), (6, 8, 0.05), (10, 12, 0.025), (14, 16, 0.0125), (18, 20, 0.0)):
        e[(t >= end - 0.5) & (t <= end)] = -levels[x_d]
    res = _closed(e, np.zeros(n), {"trajectory": "ramp"})
    m = run_metrics(res)
    for x_d, v in levels.items():
        assert m[f"ss_e_{x_d:g}_mm"] == pytest.approx(v * 1e3, rel=1e-12), x_d
    assert m["ss_e_max_mm"] == pytest.approx(0.4, rel=1e-12)


def test_run_group_times_and_the_unmatched_pattern_message(tmp_path):
    import time

    from pneucas.reproduce import reproduce
    from pneucas.reproduce.matrix import FIGURES
    from pneucas.reproduce.run import _run_group

    fig = next(f for f in FIGURES if f.run == "flowmap")
    t0 = time.perf_counter()
    (rec,) = _run_group([Job(RUNS["flowmap"], figures=(fig,))], str(tmp_path), Params.canonical(), 1.0, False)
    wall = time.perf_counter() - t0
    assert rec["key"] == ("flowmap", "", "") and rec["status"] == "ok" and rec["metrics"] == {}
    assert 0.0 <= rec["sim_s"] <= rec["fig_s"] <= wall  # nothing to simulate; drawing took the time
    assert (tmp_path / fig.filename).exists()
    with pytest.raises(ValueError) as info:
        reproduce(tmp_path / "x", only=["nope/*"])
    assert str(info.value) == f"only: no run matches nope/*; run ids are e.g. {', '.join(list(RUNS)[:4])}"
    assert not (tmp_path / "x").exists()


def test_derived_thesis_stages_equal_the_shipped_stage_files(tmp_path, monkeypatch):
    """Without the stage files (an install that lacks them: the lookup folder is empty) stages 1
    and 2 are derived from the thesis set (Gamma1..3 = eta = 0, measured acceleration), and the
    derivation gives exactly the shipped files' gains and options."""
    import pneucas.reproduce.matrix as matrix

    runs = {1: RUNS["dabsmc-s1/ramp/nofric"], 2: RUNS["dabsmc-s2/ramp/comp"]}
    shipped_sets = {s: gain_set(r, "thesis")[0] for s, r in runs.items()}
    monkeypatch.setattr(matrix, "SHIPPED_DIR", tmp_path)
    for s, r in runs.items():
        g, note = gain_set(r, "thesis")
        assert note == f"derived from dabsmc_thesis.toml (no dabsmc_thesis_stage{s}.toml)"
        assert g.values == shipped_sets[s].values and g.options == shipped_sets[s].options
        assert [g.values[k] for k in ("Gamma1", "Gamma2", "Gamma3", "eta")] == [0.0] * 4
        assert g.label.startswith(f"thesis Table 6.3, stage {s} (")
    assert gain_set(runs[1], "hand") == (None, "dabsmc_hand_stage1.toml not shipped")  # hand sets are not derived


def test_plateaus_are_where_the_ramp_holds_still():
    """``PLATEAUS`` against the reference itself (6.6, corrected): x_d is the level and x_d' is 0
    from each plateau's start to its end, and moving 50 ms before its start."""
    from pneucas.references import reference
    from pneucas.reproduce.metrics import PLATEAUS

    ramp = reference("ramp")
    for start, end, level in PLATEAUS:
        x_d, xd1 = ramp(np.linspace(start, end, 33))[:2]
        np.testing.assert_allclose(x_d, level, rtol=0, atol=1e-12)
        np.testing.assert_allclose(xd1, 0.0, rtol=0, atol=1e-9)
        before = ramp(start - 0.05)
        assert abs(before[0, 0] - level) > 1e-9 and abs(before[1, 0]) > 1e-7, start  # m, m/s: still moving


def test_flow_monotone_names_the_grid_in_kpa_for_another_atmosphere():
    """The grid's ends in kPa rounded to whole kPa: 0.5 P_atm = 50.4995 kPa prints 50 (a divisor
    of 999 would print 51)."""
    P = Params.canonical().replace(P_atm=100999.0)
    assert f"(P from 50 to {1.2 * P.P_s / 1e3:.0f} kPa)" in flow_monotone(P)


def test_reproduce_sums_the_timings_of_its_jobs(tmp_path):
    """The last progress line sums the jobs' times: a static item has no simulation, so 0.0 s
    simulation, and its drawing time at most the wall time."""
    import re

    from pneucas.reproduce import reproduce

    lines = []
    reproduce(tmp_path, progress=lines.append, only=["flowmap"], gain_sets=("thesis",), sensors=("ideal",), jobs=1)
    m = re.fullmatch(r"done in (\d+\.\d) s \(summed over workers: simulation incl\. builds (-?\d+\.\d) s, figures "
                     r"(-?\d+\.\d) s\)", lines[-1])
    assert m, lines[-1]
    wall, sim, fig = map(float, m.groups())
    assert sim == 0.0 and 0.0 <= fig <= wall + 0.05
    assert lines[-3].startswith("[1/1] flowmap: drawn (0.0 s sim, 1 fig, ")
