"""Shared fixtures: the table of bad parameter files, and runners for the command line.

``bad_file`` (every case of :data:`BAD_FILES`) and ``bad_file_subprocess`` (the representative
subset marked ``subprocess=True``) are parametrized here, so that ``tests/test_params.py``
(library) and ``tests/test_cli.py`` (command line) check the same files and the same messages.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

try:  # hypothesis (dev extra) writes nothing into the checkout: no example database (the tests fix
    # their examples), its caches in the temporary folder
    import tempfile

    from hypothesis import settings as _hypothesis_settings
    from hypothesis.configuration import set_hypothesis_home_dir

    set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "pneucas-hypothesis")
    _hypothesis_settings.register_profile("pneucas", database=None)
    _hypothesis_settings.load_profile("pneucas")
except ImportError:  # pragma: no cover - the dev extra installs it
    pass

FIELD_SECTIONS = "cylinder, end_stop, friction, gas, initial, supply, valve"


@dataclass(frozen=True)
class BadFile:
    """One invalid parameter file and the one-line message it must produce.

    ``content`` is the file text (str), raw bytes, ``None`` for a file that does not exist, or
    ``...`` for a directory in its place.  ``message`` is the exact message, with ``{path}``
    standing for the file name as given; if ``regex`` it is a pattern (``{path}`` escaped).
    """

    id: str
    content: str | bytes | None | type(...)
    message: str
    regex: bool = False
    subprocess: bool = False  # also run through a real `pneucas` process in test_cli.py

    def make(self, folder: Path) -> Path:
        path = folder / "bad.toml"
        if isinstance(self.content, str):
            path.write_text(self.content, encoding="utf-8")
        elif isinstance(self.content, bytes):
            path.write_bytes(self.content)
        elif self.content is ...:
            path.mkdir()
        return path

    def check(self, message: str, path: Path) -> None:
        assert "\n" not in message and "\r" not in message, f"message is not one line: {message!r}"
        if self.regex:
            pattern = self.message.replace("{path}", re.escape(str(path)))
            assert re.fullmatch(pattern, message), f"{message!r} does not match {pattern!r}"
        else:
            assert message == self.message.replace("{path}", str(path))


BAD_FILES = [
    # not finite (TOML has nan and inf)
    BadFile("nan", "[cylinder]\nM = nan\n", "{path}: cylinder.M: must be finite, got nan", subprocess=True),
    BadFile("inf", "[supply]\nP_s = inf\n", "{path}: supply.P_s: must be finite, got inf"),
    BadFile("minus-inf", "[friction]\nsigma0 = -inf\n", "{path}: friction.sigma0: must be finite, got -inf"),
    BadFile("huge-int", "[cylinder]\nM = 1" + "0" * 400 + "\n",
            "{path}: cylinder.M: must be finite, got an integer too large for a float"),
    BadFile("huge-int-digits", "[cylinder]\nM = 1" + "0" * 5000 + "\n",
            r"{path}: invalid TOML \(Exceeds the limit .*digits.*\)", regex=True),
    # non-positive where physics requires
    BadFile("M-negative", "[cylinder]\nM = -1.91\n", "{path}: cylinder.M: must be > 0, got -1.91"),
    BadFile("A-zero-int", "[cylinder]\nA = 0\n", "{path}: cylinder.A: must be > 0, got 0"),
    BadFile("tau-negative", "[valve]\ntau = -2e-3\n", "{path}: valve.tau: must be > 0, got -0.002"),
    BadFile("P_atm-zero", "[supply]\nP_atm = 0.0\n", "{path}: supply.P_atm: must be > 0, got 0.0"),
    BadFile("V01-zero", "[cylinder]\nV01 = 0.0\n", "{path}: cylinder.V01: must be > 0, got 0.0"),
    BadFile("P1_0-negative", "[initial]\nP1_0 = -1.0\n", "{path}: initial.P1_0: must be > 0, got -1.0"),
    BadFile("sigma1-negative", "[friction]\nsigma1 = -1.0\n", "{path}: friction.sigma1: must be >= 0, got -1.0"),
    BadFile("u_db-negative", "[valve]\nu_db = -0.1\n", "{path}: valve.u_db: must be >= 0, got -0.1"),
    # ranges and cross-field rules
    BadFile("F_S-below-F_C", "[friction]\nF_S = 30.0\n", "{path}: friction.F_S: must be >= F_C = 32.9, got 30.0",
            subprocess=True),
    BadFile("alpha-above-r", "[gas]\nr = 1.3\n",
            "{path}: gas.alpha: must be <= r = 1.3 (between isothermal and adiabatic), got 1.4"),
    BadFile("alpha-below-1", "[gas]\nalpha = 0.9\n", "{path}: gas.alpha: must be >= 1, got 0.9"),
    BadFile("r-equal-1", "[gas]\nr = 1.0\nalpha = 1.0\n", "{path}: gas.r: must be > 1, got 1.0"),
    BadFile("r-below-1", "[gas]\nr = 0.5\n", "{path}: gas.r: must be > 1, got 0.5"),
    BadFile("C_d-above-1", "[valve]\nC_d = 1.2\n", "{path}: valve.C_d: must lie in (0, 1], got 1.2"),
    BadFile("C_d-zero", "[valve]\nC_d = 0\n", "{path}: valve.C_d: must lie in (0, 1], got 0"),
    BadFile("P_s-equal-P_atm", "[supply]\nP_s = 101971.6\n", "{path}: supply.P_s: must be > P_atm = 101971.6, got 101971.6"),
    BadFile("P_s-below-P_atm", "[supply]\nP_s = 5e4\n", "{path}: supply.P_s: must be > P_atm = 101971.6, got 50000.0"),
    BadFile("x_p0-at-end", "[initial]\nx_p0 = -0.25\n",
            "{path}: initial.x_p0: must lie inside the stroke, |x_p0| < L/2 = 0.25, got -0.25"),
    BadFile("x_p0-outside-short-stroke", "[cylinder]\nL = 0.1\n[initial]\nx_p0 = 0.06\n",
            "{path}: initial.x_p0: must lie inside the stroke, |x_p0| < L/2 = 0.05, got 0.06"),
    BadFile("x_v0-beyond-limit", "[initial]\nx_v0 = 2e-3\n",
            "{path}: initial.x_v0: must satisfy |x_v0| <= x_v_max = 0.00125, got 0.002"),
    BadFile("u_db-at-u_max", "[valve]\nu_db = 5.0\n", "{path}: valve.u_db: must be < u_max = 5.0, got 5.0"),
    BadFile("u_db-above-u_max", "[valve]\nu_max = 0.5\n", "{path}: valve.u_db: must be < u_max = 0.5, got 0.55"),
    # unknown names, wrong place
    BadFile("unknown-key", "[cylinder]\nmass = 2.0\n", "{path}: cylinder.mass: unknown parameter"),
    BadFile("unknown-section", "[pump]\nQ = 1.0\n",
            f"{{path}}: unknown section [pump] (expected one of {FIELD_SECTIONS})"),
    BadFile("wrong-section", "[supply]\nM = 2.0\n", "{path}: supply.M: unknown parameter (it belongs in [cylinder])",
            subprocess=True),
    BadFile("top-level-key", "M = 2.0\n", f"{{path}}: unknown section [M] (expected one of {FIELD_SECTIONS})"),
    BadFile("section-not-table", "cylinder = 2.0\n", "{path}: [cylinder] must be a table of name = number"),
    # wrong types
    BadFile("string", '[cylinder]\nM = "1.91"\n', "{path}: cylinder.M: must be a real number, got str '1.91'"),
    BadFile("string-newline", '[cylinder]\nM = "1.91\\nkg"\n',
            "{path}: cylinder.M: must be a real number, got str '1.91\\nkg'", subprocess=True),
    BadFile("boolean", "[valve]\nC_d = true\n", "{path}: valve.C_d: must be a real number, got bool True"),
    BadFile("array", "[cylinder]\nL = [0.5]\n", "{path}: cylinder.L: must be a real number, got list [0.5]"),
    BadFile("inline-table", "[cylinder]\nA = { value = 1e-3 }\n",
            "{path}: cylinder.A: must be a real number, got dict {'value': 0.001}"),
    BadFile("date", "[gas]\nT = 1979-05-27\n", "{path}: gas.T: must be a real number, got date datetime.date(1979, 5, 27)"),
    # not TOML, not readable
    BadFile("syntax-error", "[cylinder\nM = 1.91\n", r"{path}: invalid TOML \(.*\(at line 1, column \d+\)\)",
            regex=True, subprocess=True),
    BadFile("duplicate-key", "[cylinder]\nM = 1.0\nM = 2.0\n", r"{path}: invalid TOML \(.*line 3.*\)", regex=True),
    BadFile("missing-file", None, "{path}: cannot read parameter file (No such file or directory)", subprocess=True),
    BadFile("directory", ..., "{path}: cannot read parameter file (Is a directory)"),
    BadFile("not-utf8", b"[cylinder]\nM = 2.0 # \xff\n", "{path}: cannot read parameter file (not UTF-8 text: byte 21)",
            subprocess=True),
]


def pytest_generate_tests(metafunc):
    if "bad_file" in metafunc.fixturenames:
        metafunc.parametrize("bad_file", BAD_FILES, ids=[c.id for c in BAD_FILES])
    if "bad_file_subprocess" in metafunc.fixturenames:
        cases = [c for c in BAD_FILES if c.subprocess]
        metafunc.parametrize("bad_file_subprocess", cases, ids=[c.id for c in cases])


def _default_sigint() -> None:
    """``preexec_fn`` for a child that is sent Ctrl-C: SIGINT handled as in a terminal's
    foreground job.  A test run started as a background job (``cmd &``) ignores SIGINT, its
    children inherit that, and pneucas rightly keeps an inherited SIG_IGN (``pneucas/__main__.py``)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _pneucas_command() -> list[str]:
    script = Path(sys.executable).with_name("pneucas")  # the installed console script
    return [str(script)] if script.is_file() else [sys.executable, "-m", "pneucas.cli"]


@pytest.fixture(scope="session")
def run_cli():
    """Run ``pneucas ARGS...`` in a real process; returns ``(returncode, stdout, stderr)``."""

    def run(args, cwd=None, timeout=120):
        proc = subprocess.run(_pneucas_command() + [str(a) for a in args], cwd=cwd, capture_output=True,
                              text=True, timeout=timeout)
        return proc.returncode, proc.stdout, proc.stderr

    return run


@pytest.fixture
def run_main(capsys):
    """Run ``pneucas.cli.main(ARGS)`` in this process; returns ``(returncode, stdout, stderr)``."""
    from pneucas.cli import main

    def run(args):
        capsys.readouterr()
        rc = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return rc, out, err

    return run


@pytest.fixture(scope="module")
def private_cache(tmp_path_factory):
    """A compile cache of the test module's own (``PNEUCAS_CACHE_DIR``), so cache tests start cold."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PNEUCAS_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        yield


SMC_TUNING_SPEC = """controller = "smc"
base_gains = "thesis"
references = ["ramp"]
horizon = {horizon}
dt = 1e-3
[tune]
lam = [1.0, 1000.0]
[weights]
e = 1.0
u = 1e-3
du = 1e-6
[solver]
max_iter = {max_iter}
"""


@pytest.fixture(scope="session")
def smc_tuning_spec():
    """``(horizon, max_iter) -> text`` of a small SMC tuning spec (one gain, with a du/dt weight)."""
    return lambda horizon, max_iter: SMC_TUNING_SPEC.format(horizon=horizon, max_iter=max_iter)
