"""Names and free text in exports (issue 21 item 2, item 9(h) export part).

* Every accepted name of a table of edge cases is exported, built with ``make`` under
  ``-std=c99 -pedantic -Wall -Wextra -Werror`` and run; the folder holds exactly the files
  :func:`~pneucas.codegen.names.export_files` derives.
* Every refused name is refused by a real ``pneucas export`` process: exit 2, one stderr line
  naming the rule, nothing written.
* Hostile labels (``*/ #error x /*``, trigraphs, a final backslash, line breaks, non-ASCII and
  bidirectional characters) in the gain and sensors files build, and the comments carry the
  escaped text; the FMU's modelDescription.xml stays well-formed and carries it exactly.
* ``export`` into another pneucas command's folder names that command, not pneucas's marker.
"""

from __future__ import annotations

import json
import re
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from pneucas._outputs import MARKER, Outputs
from pneucas.codegen import build, generate, make_export, toolchain
from pneucas.codegen.names import MAX_NAME, c_comment, check_name, export_files, md_fence
from pneucas.gains import load_gains
from pneucas.sensors import load_sensors
from compiler import needs_cc

ROOT = Path(__file__).resolve().parents[1]
FAST = "-O0 -Werror"  # the Makefile adds -std=c99 -pedantic -Wall -Wextra


pytestmark = pytest.mark.usefixtures("private_cache")

HOSTILE = "x */ #error x /* y ??/\n??= \\ \u00e9 \u202e\u03c3 `` ``` \x01 <&\"> \\"
"""A label that would end a C comment, splice lines through a trigraph, reorder text on screen
(U+202E) and close a Markdown fence, ending in a backslash."""


# -- c_comment, by hand and as a property ---------------------------------------------------------

@pytest.mark.parametrize("text, expected", [
    ("x */ #error x /*", "x * / #error x / *"),
    ("*/*", "* / *"),
    ("/*/", "/ * /"),
    ("??/", "? ?/"),
    ("???=", "? ? ?="),
    ("a\\", "a\\ "),
    ("a\nb\r\tc\x7f", "a\\x0ab\\x0d\\x09c\\x7f"),
    ("\u00a7 \u03c3 \u202e \U0001f600", "\\xa7 \\u03c3 \\u202e \\U0001f600"),
    ("plain (5.18) +-u_max m/s^2", "plain (5.18) +-u_max m/s^2"),
])
def test_c_comment_by_hand(text, expected):
    assert c_comment(text) == expected


def _undo(out: str) -> str:
    """The inverse of c_comment for texts without spaces (every space in ``out`` was inserted) in
    which a backslash is never followed by x, u or U (every such sequence is an escape)."""
    escape = re.compile(r"\\x([0-9a-f]{2})|\\u([0-9a-f]{4})|\\U([0-9a-f]{8})")
    return escape.sub(lambda m: chr(int(next(g for g in m.groups() if g), 16)), out.replace(" ", ""))


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.sampled_from("*/?\\\n\r\t\x00\x7fa\u00e9\u202e\U0001f600'\"=(")))
def test_c_comment_is_inert_printable_ascii_and_loses_nothing(text):
    out = c_comment(text)
    assert all(" " <= c <= "~" for c in out)
    assert "*/" not in out and "/*" not in out and "??" not in out and not out.endswith("\\")
    assert _undo(out) == text


@needs_cc
def test_hostile_comments_compile_with_trigraphs_on(tmp_path):
    """The compiler is the independent judge: every piece in a comment, strict C99 (trigraphs on)."""
    pieces = [HOSTILE, "*/", "/*", "??/", "a\\", "*\\\n/", "\u2028", "\ufeff"]
    src = "".join(f"/* {c_comment(p)} */\n" for p in pieces) + "int pneucas_x(void) { return 0; }\n"
    (tmp_path / "c.c").write_text(src, encoding="ascii")
    cc = toolchain.find_compiler().command
    proc = subprocess.run([*cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-trigraphs", "-c",
                           "-o", str(tmp_path / "c.o"), str(tmp_path / "c.c")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_md_fence_outlasts_every_run_of_backticks():
    assert md_fence(["a"]) == ["```", "a", "```"]
    assert md_fence(["x = '````'", "``"]) == ["`````", "x = '````'", "``", "`````"]


# -- accepted names: exported, built, run ---------------------------------------------------------

ACCEPTED = [
    ("a", "plant"),                 # shortest
    ("A", "plant"),                 # upper case: macros A_N_X beside symbols A_step
    ("z" * MAX_NAME, "plant"),      # longest
    ("plant_casadi", "plant"),      # ends like CasADi's stem: plant_casadi.c beside plant_casadi_casadi.c
    ("x_example", "controller"),    # ends like the example's stem: x_example.c beside x_example_example.c
    ("NX", "closed-loop"),          # main.c's own macro NX (= NX_N_X)
    ("field", "plant"),             # main.c's static function field()
    ("README", "plant"),            # README.c beside README.md
    ("clean", "plant"),             # a phony target of the Makefile
    ("main2", "controller"),        # main2.c beside main.c
    ("casadi2", "plant"),           # beside, not in, CasADi's namespace
    ("string", "closed-loop"),      # a C99 future-library prefix (7.26.11): only potentially reserved
]


@needs_cc
@pytest.mark.parametrize("name, kind", ACCEPTED, ids=[n[:12] for n, _ in ACCEPTED])
def test_every_accepted_name_builds_and_runs(name, kind, tmp_path):
    out = tmp_path / "exp"
    result = generate(make_export(kind, None if kind == "plant" else "smc", name=name), out)
    build(out, cflags=FAST)
    files = export_files(name, kind)
    assert sorted(p.name for p in out.iterdir()) == sorted(set(files))  # written + built, nothing else
    assert set(result.files) | {MARKER} == set(files) - {f for f in files if f.endswith(".o")} - {"main"}
    for f in result.files:
        text = (out / f).read_text(encoding="utf-8")
        if not f.endswith(".md"):
            assert text.isascii(), f  # C, headers, Makefile, manifest: plain ASCII
    proc = subprocess.run([str(out / "main"), "0.005"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    rows = proc.stdout.splitlines()
    assert rows[0].startswith("t,x_v,P1,P2,v_p,x_p,z,") and len(rows) == 1 + 6  # t = 0 .. 5 ms


@needs_cc
def test_a_name_refused_for_c_is_a_valid_fmu_identifier(tmp_path):
    """``main`` collides only with the C folder's main.c: the FMU of that name is written and loads."""
    from pneucas.codegen.fmu import write_fmu

    path = write_fmu(make_export("plant", name=check_name("main", "plant", "fmu"), params_input=True), tmp_path)
    with zipfile.ZipFile(path) as z:
        md = ET.fromstring(z.read("modelDescription.xml"))
    assert path.name == "main.fmu" and md.find("ModelExchange").get("modelIdentifier") == "main"


# -- refused names: one line, exit 2, nothing written ----------------------------------------------

REFUSED = [
    ("x_", "plant", "c", "'x_' ends in '_'"),
    ("_Bool", "plant", "c", "'_Bool' starts with an underscore"),
    ("_x", "closed-loop", "c", "starts with an underscore"),
    ("a__b", "plant", "c", "'a__b' contains '__'"),
    ("main", "plant", "c", "'main' makes <name>.c the same file as main.c"),
    ("MAIN", "controller", "c", "('MAIN.c' and 'main.c' on a case-insensitive file system)"),
    ("Makefile", "plant", "c", "makes Makefile rebuildable by make from Makefile.o"),
    ("makefile", "closed-loop", "c", "makes Makefile rebuildable by make from makefile.o"),
    ("int", "plant", "c", "'int' is a C keyword"),
    ("bool", "plant", "fmu", "'bool' is a C keyword"),
    ("casadi", "plant", "c", "CasADi's namespace"),
    ("CasADi_x", "plant", "c", "CasADi's namespace"),
    ("z" * (MAX_NAME + 1), "plant", "c", f"{MAX_NAME + 1} characters, at most {MAX_NAME}"),
    ("1x", "plant", "c", "'1x' is not a C identifier"),
    ("my-ctl", "controller", "fmu", "'my-ctl' is not a C identifier"),
    ("\u00e9t\u00e9", "plant", "c", "is not a C identifier"),
    ("a\nb", "plant", "c", r"'a\nb' is not a C identifier"),
    ("x_", "closed-loop", "fmu", "'x_' ends in '_'"),
]


@pytest.mark.parametrize("name, kind, fmt, message", REFUSED, ids=[f"{n[:10]!r}-{k}-{f}" for n, k, f, _ in REFUSED])
def test_every_refused_name_is_one_line_exit_2_and_writes_nothing(name, kind, fmt, message, run_cli, tmp_path):
    with pytest.raises(ValueError, match=re.escape(message)):
        check_name(name, kind, fmt)
    args = ["export", kind, "--name", name, "--format", fmt, "--out", tmp_path / "out"]
    if kind != "plant":
        args[2:2] = ["--controller", "smc"]
    rc, out, err = run_cli(args, cwd=tmp_path)
    assert rc == 2 and out == "", err
    assert err.count("\n") == 1 and err.startswith("pneucas: error: name: ") and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_default_names_are_accepted():
    for kind, controller, default in [("plant", None, "plant"), ("controller", "backstepping", "backstepping_controller"),
                                      ("closed-loop", "dabsmc", "dabsmc_closed_loop")]:
        assert make_export(kind, controller).name == default == check_name(default, kind)


# -- hostile labels ------------------------------------------------------------------------------

def _relabel(toml_text: str, label: str) -> str:
    """``toml_text`` with its ``label`` line replaced by ``label`` (a TOML basic string: JSON's escapes)."""
    return re.sub(r"(?m)^label = .*$", lambda m: "label = " + json.dumps(label, ensure_ascii=False), toml_text)


@pytest.fixture
def hostile_files(tmp_path):
    gains = tmp_path / "g.toml"
    text = (ROOT / "pneucas/data/gains/smc_thesis.toml").read_text()
    gains.write_text(_relabel(text, HOSTILE), encoding="utf-8")
    sensors = tmp_path / "s.toml"
    text = (ROOT / "pneucas/data/sensors/fast_rig.toml").read_text()
    text = _relabel(text, "rig " + HOSTILE)
    sensors.write_text(re.sub(r"(?m)^(position|pressure)_noise = .*$", r"\1_noise = 0.0", text), encoding="utf-8")
    return load_gains(gains, "smc"), load_sensors(sensors)


@needs_cc
def test_hostile_labels_build_and_the_comments_carry_them_escaped(hostile_files, tmp_path):
    gains, sensors = hostile_files
    assert gains.label == HOSTILE and sensors.label == "rig " + HOSTILE
    out = tmp_path / "exp"
    generate(make_export("controller", "smc", gains, name="ctl", sensors=sensors), out)
    build(out, cflags=FAST)
    header, main_c = (out / "ctl.h").read_text(), (out / "main.c").read_text()
    assert header.isascii() and main_c.isascii()
    assert f"gains {c_comment(repr(HOSTILE))};" in header.splitlines()[1]
    assert f"sensors {c_comment(repr('rig ' + HOSTILE))})" in header
    assert f" * {c_comment(repr('rig ' + HOSTILE))}: a" in main_c
    assert "#error" in header and "*/ #error" not in header + main_c
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["configuration"]["gains_label"] == HOSTILE  # JSON keeps the label exactly
    readme = (out / "README.md").read_text().splitlines()
    fence = next(line for line in readme if line.startswith("```"))
    assert fence == "````" and f"gains_label = {HOSTILE!r}" in readme  # ``` inside, a fence of four
    proc = subprocess.run([str(out / "main"), "0.002"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and len(proc.stdout.splitlines()) == 1 + 3, proc.stderr


@needs_cc
def test_hostile_labels_in_an_fmu_leave_model_description_well_formed(hostile_files, tmp_path):
    from pneucas.codegen.fmu import write_fmu

    gains, sensors = hostile_files
    path = write_fmu(make_export("controller", "smc", gains, name="ctl", sensors=sensors, params_input=True),
                     tmp_path)
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))  # a strict XML 1.0 parser
        source = z.read("sources/ctl.c").decode("ascii")
    assert repr("rig " + HOSTILE) in root.get("description")
    assert "#error" not in source


# -- item 9(h): another command's folder -------------------------------------------------------------

def test_export_into_a_montecarlo_folder_names_the_command_not_the_marker(run_cli, tmp_path):
    folder = tmp_path / "mc"
    with Outputs() as outs:  # the marker as `pneucas montecarlo` writes it
        outs.stage(outs.folder("--out", folder, owner="montecarlo"), lambda d: (d / "draws.csv").write_text("x\n"))
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    rc, out, err = run_cli(["export", "plant", "--out", folder])
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert err == (f"pneucas: error: --out: folder {str(folder)!r} holds the output of pneucas montecarlo, "
                   f"not of pneucas export; choose a new or empty folder\n")
    assert MARKER not in err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


# -- user references: the file's stem names Functions and comments ----------------------------------

@pytest.mark.parametrize("stem, name", [("x__y", "x_y"), ("__Bool", "Bool"), ("a b*", "a_b"), ("9 lives", "r9_lives"),
                                        ("_", "ref"), ("my ref", "my_ref")])
def test_a_reference_file_stem_becomes_a_name_casadi_takes(stem, name, tmp_path):
    import casadi as ca

    from pneucas.references import load_reference

    path = tmp_path / f"{stem}.toml"
    path.write_text('kind = "sine"\namplitude = 0.05\nfrequency = 0.25\n')
    ref = load_reference(path)
    assert ref.name == name and ca.Function.check_name(f"ref_{name}")


@needs_cc
def test_a_reference_from_an_awkward_file_name_is_generated_in_c(tmp_path):
    from pneucas.references import load_reference

    path = tmp_path / "__x__.toml"
    path.write_text('kind = "sine"\namplitude = 0.05\nfrequency = 0.25\n')
    out = tmp_path / "exp"
    generate(make_export("controller", "smc", trajectory=load_reference(path), reference_input=False), out)
    build(out, cflags=FAST)
    assert "the reference 'x' is evaluated in C" in (out / "smc_controller.h").read_text()
    proc = subprocess.run([str(out / "main"), "0.002"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and len(proc.stdout.splitlines()) == 1 + 3, proc.stderr
