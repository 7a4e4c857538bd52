"""Names and free text in generated files: which export names are accepted, and how text is escaped.

An export's ``name`` becomes file names (``<name>.c``, ``<name>_casadi.h``, ...), the prefix of
every C symbol (``<name>_step``, ``<name>_work``, CasADi's ``<name>_step_casadi``) and of every
macro (``<NAME>_N_X``), and the FMU's model identifier.  :func:`check_name` accepts a name only
if all of these are valid and distinct; the rules and their reasons are in ``docs/codegen.md``
("Names and text").

Free text (gain-set and sensor labels, which may come from a file name; option values) reaches
C comments, the README, ``manifest.json`` and ``modelDescription.xml``: :func:`c_comment` writes
it into a C comment as printable ASCII that cannot end the comment, form a trigraph or splice
lines; the README fences it (:func:`md_fence`); JSON and XML escape it themselves
(``json.dumps``, ``xml.etree``: the labels reach the XML through ``repr``, which escapes every
character XML 1.0 forbids).
"""

from __future__ import annotations

import re

from .._outputs import MARKER

__all__ = ["MAX_NAME", "C_KEYWORDS", "c_stems", "export_files", "check_name", "c_comment", "md_fence"]

MAX_NAME = 64
"""Longest accepted name, characters.  The longest C identifier an export defines is then
64 + 42 = 106 (``<name>_example_plant_outputs_casadi_sparsity_out``), the longest file name
64 + 20 = 84 (an FMU's library in the compile cache, ``<name>-<16 hex digits>.so``), far inside
the limits of the compilers (gcc, clang: none; MSVC: 2047) and of file systems (255 bytes)."""

C_KEYWORDS = frozenset("""
auto break case char const continue default do double else enum extern float for goto if inline int long register
restrict return short signed sizeof static struct switch typedef union unsigned void volatile while
_Alignas _Alignof _Atomic _Bool _Complex _Generic _Imaginary _Noreturn _Static_assert _Thread_local
alignas alignof bool constexpr false nullptr static_assert thread_local true typeof typeof_unqual
_BitInt _Decimal32 _Decimal64 _Decimal128
""".split())
"""Keywords of C99 (6.4.1), C11 and C23: not identifiers, so not a valid FMI model identifier."""

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_RESERVED_PREFIX = "casadi"  # CasADi's generated code defines casadi_real, casadi_int, casadi_fmax, CASADI_PREFIX, ...
_FIXED_FILES = ("main.c", "Makefile", "README.md", "manifest.json", MARKER)


def c_stems(name: str, example: bool) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(casadi, own)``: stems of the C files of the export ``name`` (each a ``.c``, an ``.h``
    except ``main``, and an ``.o`` built by the Makefile): CasADi's generated code, and pneucas's
    wrapper, example support (``example``: the controller export) and ``main``."""
    casadi = (f"{name}_casadi",) + ((f"{name}_example_casadi",) if example else ())
    own = (name,) + ((f"{name}_example",) if example else ()) + ("main",)
    return casadi, own


def export_files(name: str, kind: str, fmt: str = "c") -> tuple[str, ...]:
    """Every file the export ``name`` of ``kind`` writes (format ``"c"``, with what ``make`` builds
    in the folder; or ``"fmu"``: the archive ``<name>.fmu``), in the order of :func:`_roles`."""
    return tuple(f for _, f in _roles(name, kind, fmt))


def _roles(name: str, kind: str, fmt: str) -> list[tuple[str, str]]:
    """``(role, file)`` of every file of the export: the role is the file name with ``<name>`` for
    the export's name (``"<name>_casadi.c"``), or the fixed name (``"main.c"``)."""
    if fmt == "fmu":
        return [("<name>.fmu", f"{name}.fmu")]
    casadi, own = c_stems("<name>", kind == "controller")
    stems = casadi + own
    roles = [f"{s}.{ext}" for s in stems for ext in ("c", "h") if (s, ext) != ("main", "h")]
    roles += [f for f in _FIXED_FILES if f != "main.c"] + [f"{s}.o" for s in stems] + ["main"]
    return [(r, r.replace("<name>", name)) for r in roles]


def check_name(name, kind: str, fmt: str | None = "c") -> str:
    """``name`` if it is an acceptable export name for ``kind`` and format ``fmt`` ("c", "fmu";
    ``None``: the rules of both, before the format is known).

    Accepted: ASCII letters, digits and single underscores, starting with a letter, not ending
    in ``_``, at most :data:`MAX_NAME` characters, not a C keyword, not ``casadi`` nor
    ``casadi_...`` (any case), and (format "c") no two files of the export the same file, even
    on a case-insensitive file system, and no C stem that ``make``'s built-in rule ``%: %.o``
    would link into another of its files (``Makefile``).

    Raises
    ------
    ValueError with one line naming ``name`` and the rule it breaks.
    """
    if not isinstance(name, str):
        raise ValueError(f"name: expected a string, got {type(name).__name__} {name!r}")
    if name.startswith("_"):
        raise ValueError(f"name: {name!r} starts with an underscore (C reserves such identifiers at file scope, "
                         f"C99 7.1.3); start with a letter")
    if not _NAME.match(name):
        raise ValueError(f"name: {name!r} is not a C identifier (ASCII letters, digits and underscores, starting "
                         f"with a letter)")
    if len(name) > MAX_NAME:
        raise ValueError(f"name: {len(name)} characters, at most {MAX_NAME}")
    if "__" in name:
        raise ValueError(f"name: {name!r} contains '__' (refused by CasADi, reserved in C++)")
    if name.endswith("_"):
        raise ValueError(f"name: {name!r} ends in '_': the generated names ({name}_step, ...) would contain '__' "
                         f"(refused by CasADi, reserved in C++)")
    if name in C_KEYWORDS:
        raise ValueError(f"name: {name!r} is a C keyword")
    folded = name.casefold()
    if folded == _RESERVED_PREFIX or folded.startswith(_RESERVED_PREFIX + "_"):
        raise ValueError(f"name: {name!r} lies in CasADi's namespace (casadi_..., CASADI_... in its generated code)")
    seen: dict[str, tuple[str, str]] = {}
    for role, f in _roles(name, kind, fmt) if fmt is not None else ():  # main, the program linked from main.o on purpose, comes last
        if f.casefold() in seen:
            other, g = seen[f.casefold()]
            where = "" if f == g else f" ({g!r} and {f!r} on a case-insensitive file system)"
            raise ValueError(f"name: {name!r} makes {other} the same file as {role}{where}")
        seen[f.casefold()] = (role, f)
        stem, _, ext = f.rpartition(".")
        if ext == "o" and stem.casefold() in seen:
            raise ValueError(f"name: {name!r} makes {seen[stem.casefold()][0]} rebuildable by make from {f} "
                             f"(its built-in rule '%: %.o')")
    return name


def c_comment(text: str) -> str:
    """``text`` as it may stand inside a C ``/* ... */`` comment: printable ASCII only.

    Every character outside printable ASCII (control characters, line breaks, DEL, every
    non-ASCII character, bidirectional overrides included) becomes a Python-style escape
    (``\\x0a``, ``\\u00e9``, ``\\U0001f600``); a space is put between ``*`` and ``/`` in either
    order (no ``*/`` ends the comment, no ``/*`` starts a nested one: gcc's -Wcomment) and
    between two ``?`` (no trigraph such as ``??/``, a backslash); a final backslash gets a space
    after it (no backslash-newline line splice).
    """
    out = "".join(c if " " <= c <= "~" else (f"\\x{ord(c):02x}" if ord(c) < 0x100 else
                                               f"\\u{ord(c):04x}" if ord(c) < 0x10000 else f"\\U{ord(c):08x}")
                  for c in str(text))
    out = re.sub(r"\*(?=/)|/(?=\*)|\?(?=\?)", r"\g<0> ", out)
    return out + " " if out.endswith("\\") else out


def md_fence(lines: list[str]) -> list[str]:
    """``lines`` as a Markdown code block whose fence of backticks is longer than any run of
    backticks in them (CommonMark 4.5), so no text inside can close it."""
    longest = max([len(run) for line in lines for run in re.findall(r"`+", line)] + [2])
    fence = "`" * (longest + 1)
    return [fence, *lines, fence]
