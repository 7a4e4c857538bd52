"""The command line is one package; library modules never import it nor argparse (issue 20 item 7)."""

from __future__ import annotations

import subprocess
import sys

LIBRARY = ("pneucas.linearize", "pneucas.montecarlo", "pneucas.interop", "pneucas.verify", "pneucas.tuning.engine",
           "pneucas.identify.fit", "pneucas.identify.experiments", "pneucas.identify.report", "pneucas.simulate",
           "pneucas.reproduce", "pneucas.codegen")


def test_library_modules_import_neither_the_cli_nor_argparse():
    code = ("import sys\n" + "".join(f"import {m}\n" for m in LIBRARY) +
            "print(sorted(m for m in sys.modules if m == 'argparse' or m.startswith('pneucas.cli')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_verb_has_its_module():
    from pneucas.cli import VERBS, _parser

    commands = set(_parser()._subparsers._group_actions[0].choices)
    assert commands == {"simulate", "reproduce", "verify", "tune", "export", "linearize", "montecarlo", "identify",
                        "experiment"}
    assert all(callable(v.add) for v in VERBS)


def test_version(run_cli):
    from importlib.metadata import version

    rc, out, err = run_cli(["--version"])
    assert (rc, out.strip(), err) == (0, f"pneucas {version('pneucas')}", "")
