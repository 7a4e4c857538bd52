"""Unsound one-line changes to the verifier's machinery, each caught by its own tests
(issue 21 item 7: ten, and one for the identity on boxes added with (5.18)-b).

Each :data:`UNSOUND` entry is a one-line source change to ``pneucas/lyapunov/`` or
``pneucas/verify.py`` that would certify a false claim: seven that the earlier tests
(``tests/test_verify.py``) did not notice at all, three noticed only in a special
configuration (tiny pieces, a zero minor, a failing part of a composite).  The change is
applied in a fresh interpreter by an import hook (the file on disk is never touched), then the
machinery tests named in ``caught_by`` (``tests/test_verify_machinery.py``) are run there and
must *fail*.  The default run applies :data:`DEFAULT` (two) and a control run without
a change, which must pass; ``-m slow`` applies all of them.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RUNNER = r'''
import importlib.machinery, importlib.util, sys
import pytest
module, old, new, select = sys.argv[1:5]
applied = []

class Loader(importlib.machinery.SourceFileLoader):
    def get_code(self, fullname):
        with open(self.path, encoding="utf-8") as f:
            source = f.read()
        if source.count(old) != 1:
            print(f"UNSOUND: the line to change occurs {source.count(old)} times in {self.path}")
            sys.exit(17)
        applied.append(self.path)
        return compile(source.replace(old, new), self.path, "exec", dont_inherit=True)

class Finder:
    def find_spec(self, name, path=None, target=None):
        if name != module:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        return importlib.util.spec_from_file_location(name, spec.origin, loader=Loader(name, spec.origin))

sys.meta_path.insert(0, Finder())
rc = pytest.main(["-q", "-x", "-p", "no:cacheprovider", "-W", "ignore::DeprecationWarning",
                  "tests/test_verify_machinery.py", "-k", select])
if not applied:
    print("UNSOUND: the module was never imported")
    sys.exit(18)
sys.exit(int(rc))
'''


@dataclass(frozen=True)
class Unsound:
    name: str
    module: str
    old: str
    new: str
    caught_by: str  # pytest -k expression: the machinery tests that must fail


UNSOUND = [
    Unsound("1/x not rounded outward", "pneucas.lyapunov.interval",
            "lo, hi = np.nextafter(1.0 / b[1], -_INF), np.nextafter(1.0 / b[0], _INF)",
            "lo, hi = 1.0 / b[1], 1.0 / b[0]", "unary_interval or points_that_matter"),
    Unsound("|x| across 0 given a positive lower bound", "pneucas.lyapunov.interval",
            "lo = np.where(straddle, 0.0, np.minimum(np.abs(x[0]), np.abs(x[1])))",
            "lo = np.minimum(np.abs(x[0]), np.abs(x[1]))", "unary_interval or points_that_matter"),
    Unsound("x <= y declared false at x.lo = y.hi", "pneucas.lyapunov.interval",
            "return _bool(x[1] <= a[1][0], x[0] > a[1][1])",
            "return _bool(x[1] <= a[1][0], x[0] >= a[1][1])", "binary_interval or points_that_matter"),
    Unsound("branch-and-bound piece accepted up to c + 1e-6", "pneucas.lyapunov.bnb",
            "ok = bhi <= c", "ok = bhi <= c + 1e-6", "branch_and_bound"),
    Unsound("identity points from a tiny integer set", "pneucas.lyapunov.exact",
            "Fraction(rng.randrange(-(1 << S_BITS), 1 << S_BITS))", "Fraction(rng.randrange(-3, 4))",
            "non_identities"),
    Unsound("comparison atoms not complementary", "pneucas.lyapunov.exact",
            'return 1 - self._oracle("gt", -d)', 'return self._oracle("gt", -d)', "non_identities"),
    Unsound("atoms that ignore their arguments", "pneucas.lyapunov.exact",
            "key = repr((self.salt, name, *((a.numerator, a.denominator) for a in args))).encode()",
            "key = repr((self.salt, name)).encode()", "non_identities"),
    Unsound("tiny pieces counted as proven", "pneucas.lyapunov.bnb",
            "stuck += [(rlo[:, j].tolist(), rhi[:, j].tolist()) for j in np.flatnonzero(tiny)]",
            "proven += [(rlo[:, j].tolist(), rhi[:, j].tolist(), float(bhi[rest][j])) for j in np.flatnonzero(tiny)]",
            "sliver"),
    Unsound("positive definite with a zero minor", "pneucas.verify",
            "pd = all(m > 0 for m in lead)", "pd = all(m >= 0 for m in lead)",
            "positive_definiteness or a_zero_minor"),
    Unsound("a composite that ignores whether its parts are proven", "pneucas.verify",
            'proven = identity.holds and all(v.holds and v.method in ("certificate", "identity") for v in forms)',
            "proven = identity.holds", "composite"),
    # and one for what this round added: an identity on boxes deciding an fmax that only some boxes decide
    Unsound("a box identity deciding what some boxes decide", "pneucas.lyapunov.exact",
            'x_wins = np.all(x[0] >= y[1]) if name == "fmax" else np.all(x[1] <= y[0])',
            'x_wins = np.any(x[0] >= y[1]) if name == "fmax" else np.any(x[1] <= y[0])', "boxes_use_what"),
]

DEFAULT = {"1/x not rounded outward", "a composite that ignores whether its parts are proven"}


def _run(module, old, new, select):
    return subprocess.run([sys.executable, "-c", RUNNER, module, old, new, select], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def test_the_table():
    assert len(UNSOUND) == 11 and len({u.name for u in UNSOUND}) == 11 and DEFAULT <= {u.name for u in UNSOUND}
    for u in UNSOUND:  # each is a one-line change of a line that is in the source once
        path = ROOT / (u.module.replace(".", "/") + ".py")
        assert path.read_text(encoding="utf-8").count(u.old) == 1, u.name
        assert "\n" not in u.old and "\n" not in u.new


def test_the_hook_alone_changes_nothing():
    """Control: the hook with a change that is no change; the selected tests pass."""
    u = next(u for u in UNSOUND if u.name == "tiny pieces counted as proven")
    r = _run(u.module, u.old, u.old, "sliver or composite")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]


def _check(u: Unsound):
    r = _run(u.module, u.old, u.new, u.caught_by)
    failed = "FAILED tests/test_verify_machinery.py::" in r.stdout and "ERROR tests/" not in r.stdout
    assert r.returncode == 1 and failed, (u.name, r.returncode, r.stdout[-3000:], r.stderr[-2000:])


@pytest.mark.parametrize("u", [u for u in UNSOUND if u.name in DEFAULT], ids=lambda u: u.name)
def test_an_unsound_change_is_caught(u):
    _check(u)


@pytest.mark.slow
@pytest.mark.parametrize("u", [u for u in UNSOUND if u.name not in DEFAULT], ids=lambda u: u.name)
def test_every_unsound_change_is_caught(u):
    _check(u)
