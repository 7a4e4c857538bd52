"""Every file a command reads is an input for the output checks, including files a spec names
(issue 21 item 1): an output that would replace one is refused in one line, exit 2, the file
unchanged.  Real processes."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CANONICAL = ROOT / "pneucas" / "data" / "canonical.toml"


def _refused(run_cli, argv, tmp_path, victim: Path, needle: str):
    before = victim.read_bytes()
    rc, out, err = run_cli(argv, cwd=tmp_path)
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err and needle in err, err
    assert victim.read_bytes() == before


def test_tune_out_equal_to_controller_params(run_cli, tmp_path):
    shutil.copy(CANONICAL, tmp_path / "c.toml")
    shutil.copy(ROOT / "tuning" / "smc.toml", tmp_path / "s.toml")
    _refused(run_cli, ["tune", "s.toml", "--controller-params", "c.toml", "--out", "c.toml"], tmp_path,
             tmp_path / "c.toml", "would overwrite the input 'c.toml'")


@pytest.mark.parametrize("key", ["base_gains", "plant", "controller_model"])
def test_tune_out_equal_to_a_file_the_spec_names(key, run_cli, tmp_path):
    src = ROOT / "pneucas" / "data" / "gains" / "smc_hand.toml" if key == "base_gains" else CANONICAL
    shutil.copy(src, tmp_path / "mine.toml")
    (tmp_path / "s.toml").write_text(f'controller = "smc"\ncompensation = "model"\n{key} = "mine.toml"\n'
                                     'references = ["ramp"]\nhorizon = 1.5\n[tune]\nlam = [10.0, 1000.0]\n'
                                     '[[scenarios]]\nname = "nominal"\n', encoding="utf-8")
    _refused(run_cli, ["tune", "s.toml", "--out", "mine.toml"], tmp_path, tmp_path / "mine.toml",
             "would overwrite the input 'mine.toml'")


def test_fmu_export_over_its_controller_params(run_cli, tmp_path):
    (tmp_path / "fmu").mkdir()
    victim = tmp_path / "fmu" / "smc_closed_loop.fmu"
    shutil.copy(CANONICAL, victim)
    _refused(run_cli, ["export", "closed-loop", "--controller", "smc", "--format", "fmu", "--controller-params",
                       victim, "--out", "fmu"], tmp_path, victim, "would overwrite the input")


def test_simulate_out_equal_to_its_reference_or_input_file(run_cli, tmp_path):
    (tmp_path / "u.csv").write_text("t,u\n0,0\n0.001,1\n0.002,0\n", encoding="utf-8")
    _refused(run_cli, ["simulate", "--input", "u.csv", "--out", "u.csv"], tmp_path, tmp_path / "u.csv",
             "would overwrite the input 'u.csv'")
    (tmp_path / "r.csv").write_text("t,x_d\n" + "".join(f"{i * 0.1},0\n" for i in range(8)), encoding="utf-8")
    _refused(run_cli, ["simulate", "--controller", "smc", "--trajectory", "r.csv", "--out", "r.csv"], tmp_path,
             tmp_path / "r.csv", "would overwrite the input 'r.csv'")
