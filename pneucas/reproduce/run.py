"""Executing the reproduction: jobs (run x gain set x sensor set), grouped by CasADi build
configuration and spread over worker processes; the driver :func:`reproduce`."""

from __future__ import annotations

import fnmatch
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from .._pool import completed, fork_context, worker_pool
from ..gains import Gains
from ..params import Params
from ..result import SimulationError, atomic_write
from .figures import draw
from .matrix import FIGURES, GAIN_SETS, RUNS, Figure, Run, gain_set, sensor_set
from .metrics import open_loop_findings, run_metrics
from .tables import csv_text, markdown, summary_rows

__all__ = ["reproduce"]


@dataclass(frozen=True)
class Job:
    """One simulation: a run with a gain set and a sensor set, and the figures drawn from it."""

    run: Run
    which: str = ""  # gain set ("" for open-loop and static items)
    sensors: str = ""  # "ideal" or a shipped rig ("" for open-loop and static items)
    gains: Gains | None = None
    figures: tuple[Figure, ...] = ()

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.run.id, self.which, self.sensors)

    def config(self) -> tuple:
        """Jobs with the same configuration share one CasADi build (run them in one worker)."""
        r = self.run
        if r.kind != "closed":
            return (r.kind, r.id)
        g = self.gains
        return (r.controller, r.trajectory, r.friction, r.compensation, r.observer, tuple(sorted(g.options.items())),
                float(g.observer.get("alpha", 1.4)) if r.observer != "none" else None, self.sensors)


def _run_group(jobs: list[Job], out: str, params: Params, duration: float, write_csv: bool) -> list[dict]:
    """Simulate a group of jobs sharing one CasADi build, draw their figures; returns one
    record per job with its metrics and timings."""
    from ..simulate import simulate_closed_loop, simulate_open_loop

    out = Path(out)
    records = []
    for job in jobs:
        r = job.run
        rec = {"key": job.key, "status": "ok", "sim_s": 0.0, "fig_s": 0.0, "metrics": {}}
        t0 = time.perf_counter()
        res, error = None, ""
        try:
            if r.kind == "open":
                res = simulate_open_loop(r.trajectory, params, "lugre", duration=duration)
                res.to_csv(out / f"open_loop_{r.trajectory}.csv")
                rec["metrics"] = open_loop_findings(res, params)
            elif r.kind == "closed":
                res = simulate_closed_loop(r.controller, r.trajectory, job.gains, params, r.friction, r.compensation,
                                           r.observer, duration=duration, sensors=sensor_set(job.sensors))
                rec["metrics"] = run_metrics(res, params.u_max)
                if write_csv:
                    rig = "" if job.sensors == "ideal" else f"_{job.sensors}"
                    res.to_csv(out / f"run_{r.id.replace('/', '_')}_{job.which}{rig}.csv")
        except SimulationError as exc:
            error = str(exc)
            rec["status"] = f"failed: {error}"
        t1 = time.perf_counter()
        if res is not None and r.kind == "closed" and job.figures:
            from ..plotting import with_estimate_errors

            res = with_estimate_errors(res)
        for fig in job.figures:
            draw(fig, res, out, params, error, job.gains.label if job.gains is not None else "")
        rec["sim_s"], rec["fig_s"] = t1 - t0, time.perf_counter() - t1
        records.append(rec)
    return records


def _selected(run_id: str, only: Iterable[str] | None) -> bool:
    return only is None or any(fnmatch.fnmatchcase(run_id, pat) for pat in only)


def _jobs(runs, gain_sets, sensors):
    """The jobs of ``runs``; figures go to the thesis set with ideal feedback."""
    figures_of = {}
    for fig in FIGURES:
        figures_of.setdefault(fig.run, []).append(fig)
    job_list, notes, skipped = [], {}, []
    for r in runs:
        if r.kind != "closed":
            job_list.append(Job(r, figures=tuple(figures_of.get(r.id, ()))))
            continue
        for which in gain_sets:
            g, note = gain_set(r, which)
            if g is None:
                skipped.append((r.id, which, note))
                continue
            notes[(r.id, which)] = note
            for s in sensors:
                figs = tuple(figures_of.get(r.id, ())) if (which, s) == ("thesis", "ideal") else ()
                job_list.append(Job(r, which, s, g, figs))
    return job_list, notes, skipped


def reproduce(out: Path, params: Params | None = None, progress: Callable[[str], None] = lambda s: None, *,
              only: Iterable[str] | None = None, duration: float = 20.0, gain_sets: Iterable[str] = GAIN_SETS,
              sensors: Iterable[str] = ("ideal", "fast_rig", "slow_rig"), jobs: int | None = None,
              write_csv: bool = False) -> Path:
    """Run every reproduced scenario, write the figures (``figN_M.png``), ``summary.csv`` and
    ``summary.md``; returns the path of ``summary.md``.

    Parameters
    ----------
    out : output folder (created if missing).
    params : plant parameters (default canonical).
    progress : called with one line per step (the CLI prints them).
    only : run-id patterns (``fnmatch``, e.g. ``"smc/ramp/*"``) restricting the runs (and so the
        figures); default all of :data:`~pneucas.reproduce.matrix.RUNS`.
    duration : s of every run (20 in the thesis; shorter runs are for tests).
    gain_sets : of "thesis" (figures + summary rows), "hand" and "tuned" (summary rows, where
        available).
    sensors : "ideal" (the thesis's feedback; figures) and/or shipped rig names
        (:func:`pneucas.sensors.shipped_sensors`): every closed-loop run once per sensor set.
    jobs : worker processes (default ``min(2, cpu count)``; 1 = in this process).
    write_csv : also write every closed-loop run as ``run_<id>_<set>[_<rig>].csv``.
    """
    t_start = time.perf_counter()
    params = Params.canonical() if params is None else params
    out = Path(out)
    only = None if only is None else tuple(only)
    gain_sets, sensors = tuple(gain_sets), tuple(sensors)
    unknown = [s for s in gain_sets if s not in GAIN_SETS]
    if unknown:
        raise ValueError(f"gain_sets: unknown gain set {unknown[0]!r}; expected one of {', '.join(GAIN_SETS)}")
    labels = {s: "the thesis's ideal feedback" if s == "ideal" else sensor_set(s).label for s in sensors}
    runs = [r for r in RUNS.values() if _selected(r.id, only)]
    if not runs:
        raise ValueError(f"only: no run matches {', '.join(only)}; run ids are e.g. {', '.join(list(RUNS)[:4])}")
    out.mkdir(parents=True, exist_ok=True)
    job_list, notes, skipped = _jobs(runs, gain_sets, sensors)
    for reason in sorted({n for _, _, n in skipped}):
        progress(f"skipped: {reason}")

    groups: dict[tuple, list[Job]] = {}
    for job in job_list:
        groups.setdefault(job.config(), []).append(job)
    group_list = list(groups.values())
    n_closed = sum(j.run.kind == "closed" for j in job_list)
    n_figs = sum(len(j.figures) for j in job_list)
    jobs = max(1, min(2, os.cpu_count() or 1)) if jobs is None else max(1, int(jobs))
    progress(f"reproduce: {n_closed} closed-loop runs ({duration:g} s each), {len(job_list) - n_closed} other items, "
             f"{n_figs} figures, {len(group_list)} build configurations, {jobs} worker process(es) -> {out}")

    # expensive groups first, for a balanced pool
    order = sorted(range(len(group_list)), key=lambda i: -(len(group_list[i]) + sum(len(j.figures) for j in group_list[i])))
    records: dict[tuple, dict] = {}
    t_sim = t_fig = 0.0

    def report(group, recs):
        nonlocal t_sim, t_fig
        for job, rec in zip(group, recs):
            records[job.key] = rec
            t_sim += rec["sim_s"]
            t_fig += rec["fig_s"]
            progress(f"[{len(records)}/{len(job_list)}] {_progress_line(job, rec)}")

    args = (str(out), params, duration, write_csv)
    if jobs == 1:
        for i in order:
            report(group_list[i], _run_group(group_list[i], *args))
    else:
        with worker_pool(jobs, fork_context()) as pool:
            futures = {pool.submit(_run_group, group_list[i], *args): i for i in order}
            for fut in completed(futures):
                report(group_list[futures[fut]], fut.result())

    rows = summary_rows(job_list, records, duration)
    csv_path = out / "summary.csv"
    atomic_write(csv_path, lambda f: f.write(csv_text(rows)))
    lines = markdown(rows, job_list, records, params, skipped, notes, duration, labels)
    summary = out / "summary.md"
    atomic_write(summary, lambda f: f.write("\n".join(lines) + "\n"))
    wall = time.perf_counter() - t_start
    progress(f"wrote {csv_path} ({len(rows)} rows) and {summary}")
    progress(f"done in {wall:.1f} s (summed over workers: simulation incl. builds {t_sim:.1f} s, figures {t_fig:.1f} s)")
    return summary


def _progress_line(job: Job, rec: dict) -> str:
    m = rec["metrics"]
    what = job.run.id + (f" [{job.which}, {job.sensors}]" if job.which else "")
    if rec["status"] != "ok":
        detail = rec["status"]
    elif job.run.kind == "closed":
        detail = f"rms e {m['rms_e_mm']:.2f} mm, max |e| {m['max_e_mm']:.2f} mm"
    elif job.run.kind == "open":
        detail = f"P {m['P_min_kPa']:.0f}..{m['P_max_kPa']:.0f} kPa"
    else:
        detail = "drawn"
    figs = f", {len(job.figures)} fig" if job.figures else ""
    return f"{what}: {detail} ({rec['sim_s']:.1f} s sim{figs}, {rec['fig_s']:.1f} s draw)"
