"""The command line on the user's own actuator (issue 20, SPEC §6): the new flags and keys take
bad input as one line and exit 2 with nothing written, and good input does what they say.

The representative cases run through a real ``pneucas`` process (where a traceback or a stray
warning would show); the rest in-process.
"""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).with_name("data")
SMALL = DATA / "small_cylinder.toml"
PREFIX = "pneucas: error: "


def _one_line(err: str) -> str:
    assert "Traceback" not in err and err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(PREFIX), err
    return err[len(PREFIX):-1]


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


BAD = [  # (id, files {name: text}, argv (OUT = the output), substring of the message)
    ("trajectory-misspelt", {}, ["simulate", "--controller", "smc", "--trajectory", "rmap"], "did you mean ramp?"),
    ("input-misspelt", {}, ["simulate", "--input", "sin"], "did you mean sine"),
    ("sensors-misspelt", {}, ["simulate", "--controller", "smc", "--trajectory", "ramp", "--sensors", "fastrig"],
     "did you mean fast_rig?"),  # issue 21 item 9d
    ("trajectory-missing-file", {}, ["simulate", "--controller", "smc", "--trajectory", "none.toml"],
     "none.toml: cannot read"),
    ("trajectory-bad-kind", {"r.toml": 'kind = "square"\namplitude = 0.01\n'},
     ["simulate", "--controller", "smc", "--trajectory", "r.toml"], "kind: must be one of"),
    ("trajectory-unknown-key", {"r.toml": 'kind = "sine"\namplitude = 0.01\nphase = 1\n'},
     ["simulate", "--controller", "smc", "--trajectory", "r.toml"], "unknown key(s) phase"),
    ("trajectory-leaves-stroke", {"r.toml": 'kind = "sine"\namplitude = 0.3\n'},
     ["simulate", "--controller", "smc", "--trajectory", "r.toml", "--duration", "1"], "outside +-(L/2 - margin)"),
    ("shipped-ramp-on-short-stroke", {}, ["simulate", "--controller", "smc", "--trajectory", "ramp", "--params",
                                          str(SMALL), "--duration", "1"], "of this plant's stroke (L = 0.2 m"),
    ("input-csv-not-increasing", {"u.csv": "t,u\n0,0\n0.002,1\n0.001,0\n"}, ["simulate", "--input", "u.csv"],
     "u.csv"),
    ("input-csv-beyond-u_max", {"u.csv": "t,u\n0,0\n0.001,7\n0.002,0\n"}, ["simulate", "--input", "u.csv"], "u_max"),
    ("verify-params-missing", {}, ["verify", "smc", "--params", "none.toml"], "none.toml"),
    ("verify-box-beyond-stroke", {"b.json": '{"x_p": [1.0, 2.0]}'},
     ["verify", "cascade", "--params", str(SMALL), "--box", "b.json"], "x_p"),
    ("record-measured-without-sensors", {}, ["simulate", "--input", "sine", "--record", "measured"],
     "--record measured needs --sensors"),
    ("sensors-with-input-without-record", {}, ["simulate", "--input", "sine", "--sensors", "fast_rig"],
     "add --record measured"),
    ("substeps-zero", {}, ["simulate", "--controller", "smc", "--trajectory", "ramp", "--substeps", "0"],
     "expected an integer from 1 to 64"),
    ("params-A-and-A1", {"p.toml": "[cylinder]\nA = 9e-4\nA1 = 9e-4\n"},
     ["simulate", "--input", "sine", "--params", "p.toml"], "cylinder.A: sets both areas"),
    ("params-A1-alone", {"p.toml": "[cylinder]\nA1 = 9e-4\n"}, ["simulate", "--input", "sine", "--params", "p.toml"],
     "A2"),
    ("export-trajectory-missing", {}, ["export", "controller", "--controller", "smc", "--trajectory", "none.csv"],
     "none.csv"),
    ("export-substeps-zero", {}, ["export", "plant", "--substeps", "0"], "expected an integer from 1 to 64"),
    ("tune-plant-missing", {"s.toml": 'controller = "smc"\nplant = "none.toml"\nreferences = ["ramp"]\n'
                                      'horizon = 1.5\n[tune]\nlam = [10.0, 1000.0]\n'},
     ["tune", "s.toml"], "none.toml"),
    ("tune-bad-scale", {"s.toml": 'controller = "smc"\nreferences = ["ramp"]\nhorizon = 1.5\n'
                                  '[tune]\nlam = {scale = [2.0, 0.5]}\n'},
     ["tune", "s.toml"], "lam"),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_input_one_line_exit_2_nothing_written(case, run_main, tmp_path, monkeypatch):
    _, files, argv, message = case
    monkeypatch.chdir(tmp_path)
    for name, text in files.items():
        _write(tmp_path, name, text)
    before = sorted(p.name for p in tmp_path.iterdir())
    out = {"verify": ["--json", "OUT.json"], "export": ["--out", "OUT"], "tune": ["--out", "OUT.toml"]}.get(
        argv[0], ["--out", "OUT.csv"])
    rc, stdout, err = run_main(argv + out)
    assert rc == 2 and message in _one_line(err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("case", [BAD[0], BAD[5], BAD[6], BAD[10]], ids=lambda c: c[0])
def test_bad_input_in_a_real_process(case, run_cli, tmp_path):
    _, files, argv, message = case
    for name, text in files.items():
        _write(tmp_path, name, text)
    out = ["--json", "OUT.json"] if argv[0] == "verify" else ["--out", "OUT.csv"]
    rc, stdout, err = run_cli(argv + out, cwd=tmp_path)
    assert rc == 2 and message in _one_line(err), err
    assert not (tmp_path / "OUT.csv").exists() and not (tmp_path / "OUT.json").exists()


def test_simulate_ends_with_the_summary_line_and_says_diverged(run_main, tmp_path):
    """The issue's observation: the thesis DAB-SMC set diverges on the small cylinder (F_hat grows
    without bound); simulate must say so on its last line, not only 'wrote run.csv'."""
    ref = _write(tmp_path, "r.toml", 'kind = "sine"\namplitude = 0.05\nfrequency = 0.5\n')
    rc, out, err = run_main(["simulate", "--controller", "dabsmc", "--trajectory", ref, "--compensation", "adaptive",
                             "--params", SMALL, "--duration", "3", "--out", tmp_path / "run.csv"])
    assert rc == 0, err
    last = out.strip().splitlines()[-1]
    assert last.startswith("RMS e ") and "DIVERGED (" in last, out
    rc, out, err = run_main(["simulate", "--controller", "backstepping", "--trajectory", "ramp", "--compensation",
                             "model", "--duration", "3", "--out", tmp_path / "bs.csv"])
    last = out.strip().splitlines()[-1]
    assert rc == 0 and last.startswith("RMS e ") and "DIVERGED" not in last and "end stop 0.00 s" in last, out


def test_verify_reports_the_files_envelope(run_main, tmp_path):
    import json

    rc, out, err = run_main(["verify", "backstepping", "--params", SMALL, "--json", tmp_path / "v.json"])
    assert rc == 0, err
    report = json.loads((tmp_path / "v.json").read_text())
    assert report["envelope"]["P1"] == [101325.0, 701325.0] and report["envelope"]["x_p"] == [-0.1, 0.1]
    assert "envelope: |v_p| <=" in out


def test_an_iso6358_controller_model_is_refused_with_the_equivalent_nozzle(run_main, tmp_path):
    """The laws' (5.17) is the nozzle: an ISO 6358 design model is refused (never silently the
    nozzle), naming the nozzle with the same choked flow: for the canonical ISO data C = 3.9394e-8
    (canonical.toml: the nozzle's choked flow) that is the canonical C_d w = 0.7 x 0.0226 m."""
    iso = _write(tmp_path, "iso.toml", '[valve]\nflow_model = "iso6358"\n')
    argv = ["simulate", "--controller", "smc", "--trajectory", "ramp", "--duration", "1", "--params", iso]
    rc, out, err = run_main(argv + ["--out", tmp_path / "a.csv"])
    message = _one_line(err)
    assert rc == 2 and "flow_model = 'iso6358' is not supported by the laws" in message
    assert f"C_d w = {0.7 * 0.0226:.4g} m" in message and not (tmp_path / "a.csv").exists()
    nozzle = _write(tmp_path, "model.toml", "")  # the plant stays ISO 6358, the law's model the nozzle
    rc, out, err = run_main(argv + ["--controller-params", nozzle, "--out", tmp_path / "b.csv"])
    assert rc == 0 and (tmp_path / "b.csv").exists(), err


def test_carry_writes_the_carried_set_with_a_label_saying_so(run_main, tmp_path):
    from pneucas.gains import carried, load_gains, shipped
    from pneucas.params import Params, load

    rc, out, err = run_main(["carry", "dabsmc", "--gains", "hand", "--params", SMALL, "--out", tmp_path / "g.toml"])
    assert rc == 0, err
    got = load_gains(tmp_path / "g.toml", "dabsmc")
    want = carried(shipped("dabsmc", "hand"), Params.canonical(), load(SMALL))
    assert (got.values, got.options) == (want.values, want.options)
    assert got.label.endswith(f"carried from the canonical cylinder to {SMALL} (pneucas carry)")
    assert "Gamma1 1.8e+05 -> " in out


@pytest.mark.parametrize("argv,needle", [
    (["carry", "smc", "--gains", "hnd", "--params", str(SMALL)], "no shipped gain set 'hnd' for 'smc'"),
    (["carry", "smc", "--gains", "none.toml", "--params", str(SMALL)], "none.toml"),
    (["carry", "smc", "--params", "none.toml"], "none.toml"),
])
def test_carry_bad_input(argv, needle, run_main, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_main(argv + ["--out", "g.toml"])
    assert rc == 2 and needle in _one_line(err) and not (tmp_path / "g.toml").exists()


def test_the_plot_title_names_the_rig_and_fits_the_figure(run_main, tmp_path, monkeypatch):
    """Issue 21 item 9e: the title was clipped at both edges and did not name the sensors; the
    a_hat line says it is the law's estimate (it may swing where a_p does not)."""
    import pneucas.plotting as plotting

    titles, labels = [], []
    real = plotting.plot_panels

    def spy(res, panels, title="", **kw):
        titles.append(title)
        labels.extend(label for _, lines in panels for _, label, _ in lines)
        return real(res, panels, title, **kw)

    monkeypatch.setattr(plotting, "plot_panels", spy)
    rc, out, err = run_main(["simulate", "--controller", "dabsmc", "--compensation", "adaptive", "--trajectory", "ramp",
                             "--sensors", "fast_rig", "--duration", "0.2", "--out", tmp_path / "r.csv",
                             "--plot", tmp_path / "r.png"])
    assert rc == 0, err
    (title,) = titles
    assert "sensors fast rig" in title.replace("\n", " ") and max(map(len, title.splitlines())) <= 90
    assert any(label.startswith("a_hat (law's estimate") for label in labels)
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
