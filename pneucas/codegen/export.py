"""``pneucas export``: write an export folder (generate) and build it with make (build).

Generate and build are separate steps, as in acados' template: :func:`generate` writes the C
sources, the documented header, ``main.c``, the ``Makefile`` and a ``manifest.json``
(configuration, versions, SHA-256 of every file, CasADi operation counts); :func:`build` runs
``make -C DIR`` and raises if it fails.  Nothing is written outside ``out_dir``.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .. import __version__
from .._outputs import Outputs
from ..gains import Gains, shipped
from ..params import Params
from . import csource
from .functions import Export, closed_loop_export, controller_export, op_counts, plant_export
from .names import check_name

__all__ = ["KINDS", "ExportResult", "make_export", "generate", "build", "EXPORT_OWNER"]

KINDS = ("controller", "plant", "closed-loop")

@dataclass(frozen=True)
class ExportResult:
    """What :func:`generate` wrote: ``out_dir``, the file names, and the :class:`Export`."""

    out_dir: Path
    files: tuple[str, ...]
    export: Export


def _sx(f: ca.Function) -> ca.Function:
    """``f`` as an SX Function (the plant step is an MX wrapper, ``functions._by_stage``): its instructions are the C's."""
    return f.expand() if f.is_a("MXFunction") else f


def make_export(kind: str, controller: str | None = None, gains: Gains | None = None, params: Params | None = None,
                *, name: str | None = None, **options) -> Export:
    """Build the :class:`~pneucas.codegen.functions.Export` of ``kind`` ("controller", "plant",
    "closed-loop"); ``options`` go to the builder (``trajectory, friction, compensation,
    observer, dt, params_input, reference_input, step_input, controller_params, sensors``).

    ``params`` is the plant (default canonical); ``controller_params`` the controller's model
    (default the same): for a controller export it is what the C step believes, ``params`` the
    plant of the example ``main.c``.

    Raises
    ------
    ValueError for an unknown kind, a missing or unknown controller, a bad name
    (:func:`~pneucas.codegen.names.check_name`); TypeError for
    an option the kind does not take.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: unknown export {kind!r}; expected one of {', '.join(KINDS)}")
    if name is not None:
        check_name(name, kind, None)  # the files' rules when the format is known: generate, write_fmu
    allowed = {"controller": {"trajectory", "friction", "compensation", "observer", "dt", "params_input",
                              "reference_input", "controller_params", "sensors", "substeps"},
               "closed-loop": {"trajectory", "friction", "compensation", "observer", "dt", "params_input",
                               "controller_params", "sensors", "substeps"},
               "plant": {"friction", "dt", "params_input", "step_input", "substeps"}}[kind]
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise TypeError(f"unrecognized keyword(s) for a {kind} export: {', '.join(unknown)}")
    if kind == "plant":
        if controller is not None or gains is not None:
            raise ValueError("controller: a plant export takes no controller (use closed-loop for plant + controller)")
        return plant_export(params, name=name or "plant", **options)
    if controller is None:
        raise ValueError(f"controller: a {kind} export needs a controller (smc, cascade, backstepping or dabsmc)")
    gains = shipped(controller) if gains is None else gains
    if kind == "controller":
        ctrl = options.pop("controller_params", None)
        return controller_export(controller, gains, params if ctrl is None else ctrl, name=name, plant_params=params,
                                 **options)
    return closed_loop_export(controller, gains, params, name=name, **options)


def generate(export: Export, out_dir: str | Path, duration: float = 20.0) -> ExportResult:
    """Write the export folder atomically: into a temporary folder beside it, then renamed into place.

    ``out_dir`` may be missing, empty, or an earlier export (which is replaced as a whole, so no
    file of an earlier ``name`` is left behind); any other folder raises
    :class:`~pneucas._outputs.OutputError` (a ``ValueError``) naming a file it would destroy.  A
    name whose files would collide raises ``ValueError`` (:func:`~pneucas.codegen.names.check_name`).
    """
    from ..simulate import step_count

    check_name(export.name, export.kind, "c")
    outs = Outputs()
    out = outs.folder("out_dir", out_dir, owner=EXPORT_OWNER)
    step_count(duration, export.info["dt"])  # main.c's default run: whole steps, within MAX_STEPS
    texts = _texts(export, duration)
    with outs:
        outs.stage(out, lambda tmp: _write_texts(tmp, texts), products=_build_products(texts))
    return ExportResult(out, tuple(texts), export)


EXPORT_OWNER = "export"
"""Owner tag of export folders (see :class:`~pneucas._outputs.Outputs`): any earlier export may be replaced."""


def _build_products(texts: dict[str, str]) -> list[str]:
    """What ``make`` writes in the folder: one object file per C source, and ``main``."""
    return [f"{fname[:-2]}.o" for fname in texts if fname.endswith(".c")] + ["main"]


def _write_texts(folder: Path, texts: dict[str, str]) -> None:
    for fname, text in texts.items():
        (folder / fname).write_text(text)


def _texts(export: Export, duration: float) -> dict[str, str]:
    """File name -> text of every file of the export folder."""
    n = export.name
    texts: dict[str, str] = {}
    c, h = csource.casadi_sources([e.function for e in export.entries.values()], f"{n}_casadi")
    texts[f"{n}_casadi.c"], texts[f"{n}_casadi.h"] = c, h
    texts[f"{n}.h"] = csource.wrapper_header(export, __version__)
    texts[f"{n}.c"] = csource.wrapper_source(export, __version__)
    if export.example:
        ex = f"{n}_example"
        c, h = csource.casadi_sources([e.function for e in export.example.values()], f"{ex}_casadi")
        texts[f"{ex}_casadi.c"], texts[f"{ex}_casadi.h"] = c, h
        keys = {k[len(ex) + 1:-len("_casadi")]: e for k, e in ((e.function.name(), e) for e in export.example.values())}
        texts[f"{ex}.h"] = csource.wrapper_header(export, __version__, keys, ex, defaults={}, example=True)
        texts[f"{ex}.c"] = csource.wrapper_source(export, __version__, keys, ex, example=True)
    texts["main.c"] = csource.main_source(export, __version__, duration)
    texts["Makefile"] = csource.makefile(export)
    texts["README.md"] = csource.readme(export, __version__)
    texts = {k: csource.FP_CONTRACT_OFF + v if k.endswith(".c") else v for k, v in texts.items()}
    manifest = {
        "pneucas": __version__, "casadi": ca.__version__, "kind": export.kind, "name": n,
        "configuration": export.info,
        "functions": {e.function.name(): {"n_instructions": _sx(e.function).n_instructions(),
                                          "operations": dict(sorted(op_counts(e.function).items()))}
                      for e in list(export.entries.values()) + list(export.example.values())},
        "files": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(texts.items())},
    }
    texts["manifest.json"] = json.dumps(manifest, indent=2, default=float) + "\n"
    return texts


def build(out_dir: str | Path, make: str = "make", cflags: str | None = None, target: str = "all",
          jobs: int = 2) -> Path:
    """Run ``make -C out_dir -j jobs`` (with ``CFLAGS=cflags`` if given); returns the path of ``main``.

    Raises
    ------
    RuntimeError with make's last lines if the build fails.
    """
    cmd = [make, "-C", str(out_dir), f"-j{int(jobs)}"] + ([f"CFLAGS={cflags}"] if cflags is not None else []) + [target]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = " | ".join((proc.stdout + proc.stderr).strip().splitlines()[-8:])
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {tail}")
    return Path(out_dir) / "main"
