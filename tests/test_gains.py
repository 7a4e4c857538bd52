"""Gain sets: the shipped files, and bad gain files giving one-line :class:`GainError` messages that
name the field -- in the library and through ``pneucas simulate --gains`` (exit 2, one stderr
line, no traceback, no output file)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pneucas.controllers import DESIGNS
from pneucas.gains import SHIPPED_DIR, GainError, Gains, load_gains, shipped

PREFIX = "pneucas: error: "
HAND_LABEL = "hand-tuned (pneucas), not from the thesis"

SMC = 'controller = "smc"\n[gains]\nlam = 150.0\neta = 3.6e7\nphi = 200.0\n'
DAB = ('controller = "dabsmc"\n[gains]\nk1 = 80.0\nk2 = 80.0\nk3 = 400.0\nGamma1 = 0.0\nGamma2 = 0.0\nGamma3 = 0.0\n'
       'eta = 0.0\ngamma0 = 1e-7\ngamma1 = 1e-5\ngamma12 = 1e-5\n')

# id -> (file content (str, bytes, or None = no file), expected message; "{path}" = the file name)
BAD = {
    "unknown-gain": (SMC + "kappa = 1.0\n", "{path}: gains.kappa: unknown gain for smc (expected lam, eta, phi)"),
    "missing-gain": (SMC.replace("phi = 200.0\n", ""), "{path}: gains: missing phi for smc"),
    "negative": (SMC.replace("lam = 150.0", "lam = -150.0"), "{path}: gains.lam: must be >= 0, got -150.0"),
    "non-numeric": (SMC.replace("lam = 150.0", 'lam = "150"'),
                    "{path}: gains.lam: must be a real number, got str '150'"),
    "boolean": (SMC.replace("lam = 150.0", "lam = true"), "{path}: gains.lam: must be a real number, got bool True"),
    "nan": (SMC.replace("lam = 150.0", "lam = nan"), "{path}: gains.lam: must be finite, got nan"),
    "huge-int": (SMC.replace("lam = 150.0", "lam = 1" + "0" * 400),
                 "{path}: gains.lam: must be finite, got an integer too large for a float"),
    "zero-divisor-phi": (SMC.replace("phi = 200.0", "phi = 0.0"), "{path}: gains.phi: must be > 0, got 0.0"),
    "zero-divisor-gamma": (DAB.replace("gamma0 = 1e-7", "gamma0 = 0"), "{path}: gains.gamma0: must be > 0, got 0"),
    "unknown-option": (SMC + '[options]\nacceleration = "measured"\n',
                       "{path}: options.acceleration: unknown option for smc (expected deadband_inverse, k_sm, "
                       "deadband_width)"),
    "bad-option-choice": (DAB + '[options]\nacceleration = "guess"\n',
                          "{path}: options.acceleration: must be one of measured, observer, got 'guess'"),
    "bad-option-variant": (DAB + '[options]\nvariant = "corrected"\n',
                           "{path}: options.variant: must be one of derived, printed, got 'corrected'"),
    "bad-option-fhat_dot": (DAB + '[options]\nfhat_dot = "zero"\n',
                            "{path}: options.fhat_dot: must be one of exact, neglected, got 'zero'"),
    "negative-v_smooth": (DAB + "[options]\nv_smooth = -1e-3\n", "{path}: options.v_smooth: must be >= 0, got -0.001"),
    "negative-stiffness-estimate": (DAB + "[initial]\nsigma0_hat = -5\n",
                                    "{path}: initial.sigma0_hat: must be > 0, got -5"),
    "zero-stiffness-estimate": (DAB + "[initial]\nsigma0_hat = 0.0\n",
                                "{path}: initial.sigma0_hat: must be > 0, got 0.0"),
    "negative-damping-estimate": (DAB + "[initial]\nsigma12_hat = -1.0\n",
                                  "{path}: initial.sigma12_hat: must be >= 0, got -1.0"),
    "bad-option-bool": (SMC + "[options]\ndeadband_inverse = 1\n",
                        "{path}: options.deadband_inverse: must be true or false, got 1"),
    "negative-deadband_width": (SMC + "[options]\ndeadband_inverse = true\ndeadband_width = -0.2\n",
                                "{path}: options.deadband_width: must be >= 0, got -0.2"),
    "deadband_width-without-inverse": (SMC + "[options]\ndeadband_width = 0.2\n",
                                       "{path}: options.deadband_width: 0.2 V smooths the deadband inverse, which is "
                                       "off (set deadband_inverse = true, or remove deadband_width)"),
    "bad-option-k_sm": (SMC + "[options]\nk_sm = -5.0\n", "{path}: options.k_sm: must be > 0, got -5.0"),
    "unknown-controller": (SMC.replace('"smc"', '"pid"'),
                           "{path}: controller: unknown controller 'pid'; expected one of smc, cascade, backstepping, "
                           "dabsmc"),
    "no-controller": (SMC.replace('controller = "smc"\n', ""), "{path}: missing 'controller = \"...\"'"),
    "alpha-above": (SMC + "[observer]\nalpha = 1.5\n",
                    "{path}: observer.alpha: must lie in [1, 1.4] (isothermal to adiabatic), got 1.5"),
    "alpha-below": (SMC + "[observer]\nalpha = 0.9\n",
                    "{path}: observer.alpha: must lie in [1, 1.4] (isothermal to adiabatic), got 0.9"),
    "unknown-observer-setting": (SMC + "[observer]\nbeta = 1.0\n",
                                 "{path}: observer.beta: unknown observer setting (expected alpha, P1_hat0, P2_hat0)"),
    "initial-for-smc": (SMC + "[initial]\nsigma0_hat = 1.0\n",
                        "{path}: initial.sigma0_hat: unknown initial estimate for smc"),
    "unknown-section": (SMC + "[tuning]\nx = 1\n", "{path}: unknown key(s) tuning"),
    "section-not-table": (SMC.replace("[gains]", "options = 3\n[gains]"), "{path}: [options] must be a table"),
    "syntax-error": (SMC.replace("[gains]", "[gains"), r"re:{path}: invalid TOML \(.*\(at line 2, column \d+\)\)"),
    "not-utf8": (SMC.encode() + b"# \xff\n", "re:{path}: cannot read gain file \\(not UTF-8 text: byte \\d+\\)"),
    "missing-file": (None, "{path}: cannot read gain file (No such file or directory)"),
}
# through the CLI the controller is given, so a file naming another one is reported as a mismatch
CLI_EXPECTED = {"unknown-controller": "{path}: gains are for 'pid', not for 'smc'"}
CLI_CASES = ["unknown-gain", "bad-option-choice", "syntax-error", "missing-file", "huge-int"]


def make(tmp_path: Path, content) -> Path:
    path = tmp_path / "bad_gains.toml"
    if isinstance(content, str):
        path.write_text(content, encoding="utf-8")
    elif isinstance(content, bytes):
        path.write_bytes(content)
    return path


def check(message: str, expected: str, path: Path) -> None:
    assert "\n" not in message, f"not one line: {message!r}"
    if expected.startswith("re:"):
        pattern = expected[3:].replace("{path}", re.escape(str(path)))
        assert re.fullmatch(pattern, message), f"{message!r} !~ {pattern!r}"
    else:
        assert message == expected.replace("{path}", str(path))


@pytest.mark.parametrize("case", list(BAD))
def test_bad_gain_file_gives_one_line_naming_the_field(case, tmp_path):
    content, expected = BAD[case]
    path = make(tmp_path, content)
    controller = "dabsmc" if content is not None and "dabsmc" in str(content) else None
    with pytest.raises(GainError) as info:
        load_gains(path, controller)
    check(str(info.value), expected, path)


def test_gains_for_another_controller(tmp_path):
    path = make(tmp_path, SMC)
    assert load_gains(path, "smc").values == {"lam": 150.0, "eta": 3.6e7, "phi": 200.0}
    with pytest.raises(GainError) as info:
        load_gains(path, "cascade")
    assert str(info.value) == f"{path}: gains are for 'smc', not for 'cascade'"


def test_gain_errors_in_the_api():
    with pytest.raises(GainError, match=r"^gains\.k9: unknown gain for backstepping"):
        Gains("backstepping", {"k1": 1, "k2": 1, "k3": 1, "k9": 1})
    with pytest.raises(GainError, match=r"^gains\.k3: must be >= 0, got -1$"):
        shipped("backstepping", "hand").replace(k3=-1)
    with pytest.raises(GainError, match=r"^options\.variant: must be one of derived, printed, got 'x'$"):
        shipped("dabsmc", "hand").with_options(variant="x")
    with pytest.raises(GainError, match=r"^no shipped gain set 'tuned' for 'smcx'$"):
        shipped("smcx", "tuned")
    assert issubclass(GainError, ValueError)


# -- through the command line --------------------------------------------------------------------


def _one_error_line(err: str) -> str:
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, f"stderr is not one line: {err!r}"
    assert err.startswith(PREFIX), err
    return err[len(PREFIX):-1]


def _simulate(gains, out, content=None):
    controller = "dabsmc" if content is not None and "dabsmc" in str(content) else "smc"
    return ["simulate", "--controller", controller, "--trajectory", "ramp", "--gains", gains, "--duration", "0.01",
            "--out", out]


@pytest.mark.parametrize("case", list(BAD))
def test_bad_gain_file_cli_in_process(case, tmp_path, run_main):
    content, expected = BAD[case]
    path = make(tmp_path, content)
    out = tmp_path / "o.csv"
    rc, stdout, err = run_main(_simulate(path, out, content))
    assert rc == 2 and stdout == ""
    check(_one_error_line(err), CLI_EXPECTED.get(case, expected), path)
    assert sorted(p.name for p in tmp_path.iterdir()) == (["bad_gains.toml"] if content is not None else [])


@pytest.mark.parametrize("case", CLI_CASES)
def test_bad_gain_file_cli_subprocess(case, tmp_path, run_cli):
    content, expected = BAD[case]
    path = make(tmp_path, content)
    rc, stdout, err = run_cli(_simulate(path.name, "o.csv", content), cwd=tmp_path)
    assert rc == 2, err
    assert stdout == "" and "Traceback" not in err
    check(_one_error_line(err), expected, Path(path.name))
    assert not (tmp_path / "o.csv").exists()


def test_gains_of_another_controller_cli(tmp_path, run_main):
    path = make(tmp_path, SMC)
    rc, _, err = run_main(["simulate", "--controller", "cascade", "--trajectory", "ramp", "--gains", path,
                           "--duration", "0.01", "--out", tmp_path / "o.csv"])
    assert rc == 2
    assert _one_error_line(err) == f"{path}: gains are for 'smc', not for 'cascade'"
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("args,word", [
    (["--controller", "pid", "--trajectory", "ramp"], "pid"),
    (["--controller", "smc", "--trajectory", "step"], "step"),
    (["--controller", "dabsmc", "--trajectory", "ramp", "--compensation", "model"], "model"),
    (["--controller", "smc", "--trajectory", "ramp", "--compensation", "adaptive"], "adaptive"),
])
def test_unknown_names_exit_2(args, word, tmp_path, run_main):
    rc, stdout, err = run_main(["simulate", *args, "--duration", "0.01", "--out", tmp_path / "o.csv"])
    assert rc == 2 and stdout == ""
    assert word in _one_error_line(err)
    assert not (tmp_path / "o.csv").exists()


def test_unknown_controller_exit_2_subprocess(tmp_path, run_cli):
    rc, stdout, err = run_cli(["simulate", "--controller", "pid", "--trajectory", "ramp", "--duration", "0.01",
                               "--out", "o.csv"], cwd=tmp_path)
    assert rc == 2 and stdout == "" and "pid" in _one_error_line(err)
    assert not (tmp_path / "o.csv").exists()


# -- the shipped sets ----------------------------------------------------------------------------

SHIPPED = [(c, "thesis") for c in DESIGNS] + [(c, "hand") for c in DESIGNS] + [
    ("dabsmc", "thesis_stage1"), ("dabsmc", "thesis_stage2"), ("dabsmc", "hand_stage1"), ("dabsmc", "hand_stage2")]


def test_every_shipped_file_loads():
    names = {p.stem for p in SHIPPED_DIR.glob("*.toml")}
    assert {f"{c}_{w}" for c, w in SHIPPED} <= names
    for name in names:  # any other shipped set loads too, for the controller its name starts with
        c, w = name.split("_", 1)
        assert shipped(c, w).controller == c
    for c, w in SHIPPED:
        g = shipped(c, w)
        assert g.controller == c
        assert (g.label == HAND_LABEL) == w.startswith("hand"), (c, w, g.label)
        assert w.startswith("hand") or g.label.startswith("thesis Table 6.3")


def test_thesis_sets_are_table_6_3():
    assert shipped("smc").values == {"lam": 150.0, "eta": 5e-5, "phi": 20.0}
    assert shipped("cascade").values == {"k_p": 150.0, "K_D": 40.0, "lam": 50.0}
    assert shipped("backstepping").values == {"k1": 80.0, "k2": 20.0, "k3": 200.0}
    assert shipped("dabsmc").values == {"k1": 80.0, "k2": 20.0, "k3": 200.0, "Gamma1": 0.001, "Gamma2": 0.02,
                                        "Gamma3": 0.001, "eta": 0.001, "gamma0": 0.08, "gamma1": 0.08,
                                        "gamma12": 0.08}
    for c in DESIGNS:
        assert shipped(c).options["deadband_inverse"] is False  # the thesis has no deadband compensation


@pytest.mark.parametrize("which", ["thesis", "hand"])
def test_dabsmc_stages(which):
    """§6.3: stage 1 = k1..k3 only (measured acceleration), stage 2 = the same gains (the adaptive laws
    run with compensation "adaptive"), stage 3 = + Gamma1..3, eta and the acceleration observer."""
    s1, s2, s3 = shipped("dabsmc", f"{which}_stage1"), shipped("dabsmc", f"{which}_stage2"), shipped("dabsmc", which)
    off = ("Gamma1", "Gamma2", "Gamma3", "eta")
    for s in (s1, s2):
        assert all(s.values[n] == 0.0 for n in off)
        assert s.options["acceleration"] == "measured"
        assert s.values == s2.values and s.options == s2.options
    assert all(s3.values[n] > 0.0 for n in off)
    assert s3.options["acceleration"] == "observer"
    for n in ("k1", "k2", "k3", "gamma0", "gamma1", "gamma12"):
        assert s1.values[n] == s3.values[n]
    assert s1.options["deadband_inverse"] == s3.options["deadband_inverse"]
