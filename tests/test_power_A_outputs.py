"""Test power for :mod:`pneucas._outputs` (issue 21 item 8, group A; ``docs/mutation.md`` section A).

Written against mutants the suite let through: which folder a command owns (the two refusal
messages, for owners that sort before and after each other), outputs that are *not* in conflict
(a file beside a folder output, an output that sorts after an input, an empty input path), the
temporary files' kinds and modes, what a replaced or discarded folder leaves behind, the marker's
content and the context manager's commit/discard.  Real files in ``tmp_path``, no mocks.
"""

from __future__ import annotations

import json
import os

import pytest

from pneucas._outputs import MARKER, OutputError, Outputs, temporary_path, umask_mode


def _folder_by(path, owner, files=("a.c",)):
    with Outputs() as outs:
        folder = outs.folder("--out", path, owner)
        outs.stage(folder, lambda tmp: [(tmp / f).write_text("x") for f in files], products=["prog"])
    return path


def test_temporary_paths_are_a_file_or_a_folder_with_the_umask_modes(tmp_path):
    f = temporary_path(tmp_path / "run.csv")
    d = temporary_path(tmp_path / "fmu", folder=True)
    assert f.is_file() and f.stat().st_size == 0 and f.name.startswith(".run.csv.") and f.suffix == ".tmp"
    assert d.is_dir() and not any(d.iterdir()) and d.name.startswith(".fmu.")
    mask = os.umask(0o022)  # the process umask, read independently of _outputs' /proc parser
    os.umask(mask)
    assert f.stat().st_mode & 0o777 == 0o666 & ~mask == umask_mode(0o666)
    assert d.stat().st_mode & 0o777 == 0o777 & ~mask == umask_mode(0o777)
    os.umask(0o027)  # a mask with other digits: read again, not remembered
    try:
        assert umask_mode(0o666) == 0o640 and umask_mode(0o777) == 0o750
        assert temporary_path(tmp_path / "b.csv").stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(mask)


def test_the_marker_lists_what_was_written_and_a_replacement_leaves_no_trace(tmp_path):
    out = _folder_by(tmp_path / "export", "export", files=("b.h", "a.c"))
    text = (out / MARKER).read_text(encoding="utf-8")
    assert text.endswith("}\n")
    assert json.loads(text) == {"owner": "export", "files": ["a.c", "b.h"], "products": ["prog"]}
    (out / "prog").write_text("built by make")  # a product the user made: may be replaced
    _folder_by(out, "export", files=("c.c",))
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "c.c"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]  # the old folder and temporaries are gone


@pytest.mark.parametrize("other,owner", [("export", "montecarlo"), ("montecarlo", "export"), ("reproduce", "export")])
def test_a_folder_of_another_command_is_refused_naming_that_command(tmp_path, other, owner):
    out = _folder_by(tmp_path / "out", other)
    with pytest.raises(OutputError, match=f"^--out: folder '.*out' holds the output of pneucas {other}, not of "
                                          f"pneucas {owner}; choose a new or empty folder$"):
        Outputs().folder("--out", out, owner)


@pytest.mark.parametrize("owner", ["export", "montecarlo"])
def test_a_folder_of_the_same_command_with_a_users_file_is_refused_naming_the_file(tmp_path, owner):
    out = _folder_by(tmp_path / "out", owner)
    assert Outputs().folder("--out", out, owner) == out  # its own earlier output: replaced
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=f"^--out: folder '.*out' is not empty and was not written by pneucas "
                                          f"{owner} \\(it holds 'notes.txt'\\); choose a new or empty folder$"):
        Outputs().folder("--out", out, owner)


def test_outputs_that_do_not_conflict_are_accepted(tmp_path, monkeypatch):
    (tmp_path / "m.toml").write_text("")
    outs = Outputs(inputs=[tmp_path / "m.toml", "", None])
    assert outs.folder("--fmu", tmp_path / "fmu", "export") == tmp_path / "fmu"  # a folder beside an input
    assert outs.file("--out", tmp_path / "z.csv") == tmp_path / "z.csv"  # sorts after the input and the folder
    assert outs.file("--plot", tmp_path / "a.png") == tmp_path / "a.png"  # sorts before them
    assert outs.file("--report", tmp_path / "fmu2" / "r.txt", make_folder=True) == tmp_path / "fmu2" / "r.txt"
    with pytest.raises(OutputError, match="^--x: '.*fmu/y.csv' lies inside the output folder of --fmu$"):
        outs.file("--x", tmp_path / "fmu" / "y.csv", make_folder=True)
    with pytest.raises(OutputError, match="^--y: the output of --report lies inside '.*fmu2'$"):
        outs.folder("--y", tmp_path / "fmu2", "export")
    with pytest.raises(OutputError, match="^--z: '.*' would overwrite the input '.*m.toml'$"):
        Outputs(inputs=[tmp_path / "m.toml"]).folder("--z", tmp_path, "export")
    monkeypatch.chdir(tmp_path)
    assert Outputs(inputs=[""]).into("--out", ".") is not None  # an empty input path names no file


def test_the_context_manager_commits_on_success_and_discards_on_error(tmp_path):
    with Outputs() as outs:
        outs.stage(outs.file("--out", tmp_path / "ok.csv"), lambda p: p.write_text("1\n"))
        assert not (tmp_path / "ok.csv").exists()  # nothing is in place before the commit
    assert (tmp_path / "ok.csv").read_text() == "1\n"
    with pytest.raises(KeyboardInterrupt):
        with Outputs() as outs:
            outs.stage(outs.file("--out", tmp_path / "no.csv"), lambda p: p.write_text("2\n"))
            outs.stage(outs.folder("--fmu", tmp_path / "fmu", "export"), lambda p: (p / "a.c").write_text(""))
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.csv"]


def test_a_failing_folder_writer_leaves_no_temporary_folder(tmp_path):
    def writer(tmp):
        (tmp / "sub").mkdir()
        (tmp / "sub" / "a.c").write_text("")
        raise OSError(28, "No space left on device")

    (tmp_path / "deep").mkdir()
    outs = Outputs()
    out = outs.folder("--out", tmp_path / "deep" / "fmu", "export")
    with pytest.raises(OSError, match="fmu"):
        outs.stage(out, writer)
    assert sorted(os.listdir(tmp_path / "deep")) == []


def test_into_creates_missing_parents_and_refuses_a_file(tmp_path):
    """``reproduce --out a/b``: the folder and its missing parents are created at once."""
    out = Outputs().into("--out", tmp_path / "a" / "b")
    assert out == tmp_path / "a" / "b" and out.is_dir()
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="^--out: '.*f' is a file, expected a folder$"):
        Outputs().into("--out", tmp_path / "f")


def test_a_writer_that_removed_its_temporary_file_still_reports_its_own_error(tmp_path):
    def writer(tmp):
        tmp.unlink()
        raise OSError(5, "Input/output error")

    outs = Outputs()
    with pytest.raises(OSError, match=r"Input/output error: '.*run\.csv'$"):
        outs.stage(outs.file("--out", tmp_path / "run.csv"), writer)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("owner", ["ex port", "\u00e9xport", "", 3])
def test_a_marker_with_an_owner_that_is_not_an_ascii_identifier_counts_as_foreign(tmp_path, owner):
    """A damaged marker (owner not an ASCII identifier) is no marker: the folder is refused as not
    written by pneucas, naming the marker file itself, and never as "the output of pneucas <owner>"."""
    out = _folder_by(tmp_path / "out", "export")
    marker = json.loads((out / MARKER).read_text(encoding="utf-8"))
    (out / MARKER).write_text(json.dumps(marker | {"owner": owner}), encoding="utf-8")
    with pytest.raises(OutputError, match=f"^--out: folder '.*out' is not empty and was not written by pneucas export "
                                          f"\\(it holds '{MARKER}'\\); choose a new or empty folder$"):
        Outputs().folder("--out", out, "export")


def test_make_folder_creates_every_missing_level_and_discard_removes_them_again(tmp_path):
    """``--report a/b/r.txt``: staging creates ``a`` and ``a/b``; a failure removes both (and only
    what was created: ``tmp_path`` stays); after a commit the file is in place."""
    outs = Outputs()
    report = outs.file("--report", tmp_path / "a" / "b" / "r.txt", make_folder=True)
    outs.stage(report, lambda p: p.write_text("ok"))
    assert (tmp_path / "a" / "b").is_dir() and not report.exists()
    outs.discard()
    assert list(tmp_path.iterdir()) == []
    outs = Outputs()
    report = outs.file("--report", tmp_path / "a" / "b" / "r.txt", make_folder=True)
    outs.stage(report, lambda p: p.write_text("ok"))
    outs.commit()
    assert report.read_text() == "ok"
