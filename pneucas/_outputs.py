"""A command's output files and folders: checked before any work, written all together at the end.

Every CLI command declares what it reads and what it will write in an :class:`Outputs`, before it
starts the work, so a bad output path is reported at once (exit 2) and never after a long run::

    outs = Outputs(inputs=[args.params, args.gains])     # files the command reads (None skipped)
    csv = outs.file("--out", args.out)                    # checked now: OutputError if unusable
    png = outs.file("--plot", args.plot)                  # None (flag not given) passes through
    ... the work ...
    outs.stage(csv, res.to_csv)                           # writer(path) writes a temporary file
    outs.stage(png, lambda path: save_figure(fig, path))
    outs.commit()                                         # renames every staged file into place

Checks (:meth:`Outputs.file`, :meth:`Outputs.folder`, :meth:`Outputs.into`): the path is not
empty, its folder exists, is a folder and is writable; a file output is not a folder; no output
names the same file as another output or as an input (paths resolved, links followed), nor lies
inside a folder output.

Writing: :meth:`Outputs.stage` calls ``writer(tmp)`` with a temporary path beside the destination
(a file for :meth:`file` outputs; a new empty folder for :meth:`folder` outputs), so the final
names are untouched until :meth:`commit`, which renames every staged output into place.  A failed
writer, or an exception before :meth:`commit`, leaves no output: use the object as a context
manager (``with Outputs(...) as outs:``) or call :meth:`discard` to remove the temporary files.
Files get the mode ``open()`` would give (0666 minus the umask), not mkstemp's 0600.

A folder output is replaced as a whole.  An existing folder is replaced only if it is empty or
was written by pneucas under the same ``owner`` (a marker file :data:`MARKER` lists what it
wrote) and holds nothing else; otherwise :meth:`folder` refuses it, naming a file it would lose.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Iterable

__all__ = ["Outputs", "OutputError", "MARKER", "umask_mode", "temporary_path"]

MARKER = ".pneucas-output.json"
"""Name of the marker file in a folder output: ``{"owner": ..., "files": [...], "products": [...]}``."""


class OutputError(ValueError):
    """An output path that cannot be used; one line naming the flag and the path."""


def umask_mode(base: int = 0o666) -> int:
    """``base`` minus the process umask: the mode ``open()`` (0o666) or ``mkdir`` (0o777) gives."""
    return base & ~_umask()


def _umask() -> int:
    try:  # Linux: read it, without changing it under other threads
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)  # elsewhere: set and restore; meanwhile the strictest mask, never a looser one
    os.umask(mask)
    return mask


def temporary_path(dest: Path, folder: bool = False) -> Path:
    """A new hidden temporary file (or empty folder) beside ``dest``, with the umask-derived mode."""
    if folder:
        tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp"))
        os.chmod(tmp, umask_mode(0o777))
    else:
        fd, name = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp")
        os.close(fd)
        tmp = Path(name)
        os.chmod(tmp, umask_mode())
    return tmp


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


class Outputs:
    """The outputs of one command (see the module docstring for the protocol).

    Parameters
    ----------
    inputs : paths the command reads (``None`` entries are ignored); no output may equal one.
    """

    def __init__(self, inputs: Iterable[str | Path | None] = ()):
        self._inputs = {Path(p).resolve(): str(p) for p in inputs if p is not None and str(p) != ""}
        self._declared: dict[Path, tuple[str, bool]] = {}  # resolved -> (flag, is folder)
        self._owners: dict[Path, str] = {}
        self._staged: dict[Path, Path] = {}  # destination -> temporary
        self._made: list[Path] = []  # folders created by stage(), outermost first

    # -- declaring ------------------------------------------------------------------------------

    def file(self, flag: str, value: str | Path | None, *, make_folder: bool = False) -> Path | None:
        """Declare an output file given by ``flag`` (e.g. ``"--out"``); returns its path (``None`` passes).

        With ``make_folder`` its folder may be missing: it is created (with its parents) when the
        file is staged, and removed again by :meth:`discard` (for ``--report DIR``-style flags).
        """
        if value is None:
            return None
        path = self._check(flag, value, folder=False, make_folder=make_folder)
        if path.is_dir():
            raise OutputError(f"{flag}: {str(value)!r} is a folder, expected a file name")
        return path

    def folder(self, flag: str, value: str | Path | None, owner: str) -> Path | None:
        """Declare an output folder written as a whole; ``owner`` (e.g. ``"export"``)
        identifies what may replace it later.  Returns its path (``None`` passes)."""
        if value is None:
            return None
        path = self._check(flag, value, folder=True)
        if path.exists():
            if not path.is_dir():
                raise OutputError(f"{flag}: {str(value)!r} is a file, expected a folder")
            foreign = self._foreign_entries(path, owner)
            other = (self._marker(path) or {}).get("owner", owner)
            if foreign and other != owner:
                raise OutputError(f"{flag}: folder {str(value)!r} holds the output of pneucas {other}, not of pneucas "
                                  f"{owner}; choose a new or empty folder")
            if foreign:
                raise OutputError(f"{flag}: folder {str(value)!r} is not empty and was not written by pneucas "
                                  f"{owner} (it holds {foreign[0]!r}); choose a new or empty folder")
        self._owners[path.resolve()] = owner
        return path

    def into(self, flag: str, value: str | Path | None) -> Path | None:
        """Declare a folder the command writes files into by itself, as it goes (``reproduce
        --out``): checked like the others and created (with its parents) now; nothing is staged."""
        if value is None:
            return None
        path = self._check(flag, value, folder=True, make_folder=True)
        if path.exists() and not path.is_dir():
            raise OutputError(f"{flag}: {str(value)!r} is a file, expected a folder")
        path.mkdir(parents=True, exist_ok=True)
        return path

    def _check(self, flag: str, value: str | Path, folder: bool, make_folder: bool = False) -> Path:
        if str(value).strip() == "":
            raise OutputError(f"{flag}: empty path, expected a {'folder' if folder else 'file'} name")
        path = Path(value)
        parent = path.parent
        while make_folder and not parent.exists() and parent != parent.parent:
            parent = parent.parent  # the folder that will hold the created ones
        if not parent.exists():
            raise OutputError(f"{flag}: folder {str(parent)!r} of {str(value)!r} does not exist")
        if not parent.is_dir():
            raise OutputError(f"{flag}: {str(parent)!r} of {str(value)!r} is not a folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise OutputError(f"{flag}: folder {str(parent)!r} of {str(value)!r} is not writable")
        if path.exists() and not os.access(path, os.W_OK):
            raise OutputError(f"{flag}: {str(value)!r} is not writable")
        resolved = path.resolve()
        for other, (other_flag, other_folder) in self._declared.items():
            if other == resolved:
                raise OutputError(f"{flag}: {str(value)!r} is also the output of {other_flag}")
            if other_folder and other in resolved.parents:
                raise OutputError(f"{flag}: {str(value)!r} lies inside the output folder of {other_flag}")
            if folder and resolved in other.parents:
                raise OutputError(f"{flag}: the output of {other_flag} lies inside {str(value)!r}")
        for inp, given in self._inputs.items():
            if inp == resolved or (folder and resolved in inp.parents):
                raise OutputError(f"{flag}: {str(value)!r} would overwrite the input {given!r}")
        self._declared[resolved] = (flag, folder)
        return path

    @staticmethod
    def _foreign_entries(path: Path, owner: str) -> list[str]:
        """Entries of ``path`` that a replacement by ``owner`` would destroy without having written them."""
        entries = sorted(p.name for p in path.iterdir())
        if not entries:
            return []
        marker = Outputs._marker(path)
        ours = set(marker["files"]) | set(marker["products"]) | {MARKER} if marker and marker["owner"] == owner else set()
        return [e for e in entries if e not in ours]

    @staticmethod
    def _marker(path: Path) -> dict | None:
        """The marker of the folder ``path`` (owner, files, products), or ``None`` if it has none or a damaged one."""
        try:
            marker = json.loads((path / MARKER).read_text(encoding="utf-8"))
            valid = (isinstance(marker, dict) and isinstance(marker.get("owner"), str)
                     and marker["owner"].isascii() and marker["owner"].isidentifier()
                     and all(isinstance(marker.get(k), list) and all(isinstance(e, str) for e in marker[k])
                             for k in ("files", "products")))
        except (OSError, ValueError):
            return None
        return marker if valid else None

    # -- writing --------------------------------------------------------------------------------

    def stage(self, path: Path | None, writer: Callable[[Path], object], products: Iterable[str] = ()) -> None:
        """Call ``writer(tmp)`` to write the declared output ``path`` under a temporary name
        (``None`` is ignored); an ``OSError`` is reported under ``path``, not the temporary name.

        For a folder output, ``products`` names files the user may later make from it (e.g. the
        object files and program of a Makefile): a replacement may remove them too.
        """
        if path is None:
            return
        resolved = path.resolve()
        if resolved not in self._declared:
            raise ValueError(f"output {str(path)!r} was not declared")
        folder = self._declared[resolved][1]
        missing = [p for p in reversed(path.parents) if not p.exists()]
        path.parent.mkdir(parents=True, exist_ok=True)
        self._made += missing
        tmp = temporary_path(path, folder=folder)
        self._staged[path] = tmp
        try:
            writer(tmp)
            if folder:
                names = sorted(str(p.relative_to(tmp)) for p in tmp.iterdir())
                marker = {"owner": self._owners[resolved], "files": names, "products": sorted(products)}
                (tmp / MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")
        except OSError as exc:
            self.discard()
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        except BaseException:
            self.discard()
            raise

    def commit(self) -> None:
        """Rename every staged output into place (a replaced folder output is removed)."""
        self._made.clear()
        for dest, tmp in list(self._staged.items()):
            if tmp.is_dir() and dest.is_dir():
                old = temporary_path(dest, folder=True)
                os.replace(dest, old)  # an empty folder: replaced by the rename
                os.replace(tmp, dest)
                _remove(old)
            else:
                os.replace(tmp, dest)
            del self._staged[dest]

    def discard(self) -> None:
        """Remove every staged temporary file; the destinations are left as they were."""
        for tmp in self._staged.values():
            _remove(tmp)
        self._staged.clear()
        for made in reversed(self._made):
            try:
                made.rmdir()
            except OSError:  # not empty: something else was put there meanwhile
                pass
        self._made.clear()

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()
