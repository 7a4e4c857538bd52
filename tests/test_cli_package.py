"""The command line is one package; library modules never import it nor argparse (issue 20 item 7)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pneucas

LIBRARY = ("pneucas.linearize", "pneucas.montecarlo", "pneucas.interop", "pneucas.verify", "pneucas.tuning.engine",
           "pneucas.identify.fit", "pneucas.identify.experiments", "pneucas.identify.report", "pneucas.simulate",
           "pneucas.reproduce", "pneucas.codegen")


def test_library_modules_do_not_import_the_cli():
    code = ("import sys\n" + "".join(f"import {m}\n" for m in LIBRARY) +
            "print(sorted(m for m in sys.modules if m.startswith('pneucas.cli')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_only_the_cli_package_uses_argparse():
    """Statically (SciPy itself imports argparse through unittest, so sys.modules cannot tell)."""
    root = Path(pneucas.__file__).parent
    offenders = []
    for path in root.rglob("*.py"):
        if path.parent.name == "cli" or path.name == "__main__.py":  # the console script runs the CLI
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(n == "argparse" or n.endswith("cli") for n in names):
                offenders.append(f"{path.relative_to(root)}:{node.lineno}")
    assert offenders == []


def test_every_verb_has_its_module():
    from pneucas.cli import VERBS, _parser

    commands = set(_parser()._subparsers._group_actions[0].choices)
    assert commands == {"simulate", "reproduce", "verify", "tune", "carry", "export", "linearize", "montecarlo",
                        "identify", "experiment"}
    assert all(callable(v.add) for v in VERBS)


def test_version(run_cli):
    from importlib.metadata import version

    rc, out, err = run_cli(["--version"])
    assert (rc, out.strip(), err) == (0, f"pneucas {version('pneucas')}", "")
