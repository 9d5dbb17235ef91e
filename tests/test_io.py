"""Output files and folders: written as a unit, readable by others, never replacing what magtwin did not write."""
import json
import os
import stat

import pytest

from twin.core.errors import ConfigError
from twin.core.io import MARKER, OutputFolder, atomic_write_text, check_replaceable, dumps_json, write_json


def test_output_folder_appears_whole_or_not_at_all(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with OutputFolder(out, "test") as tmp:
            (tmp / "a.txt").write_text("a")
            raise RuntimeError("the second file failed")
    assert not out.exists() and list(tmp_path.iterdir()) == []  # no partial folder, no temporary left
    with OutputFolder(out, "test") as tmp:
        (tmp / "a.txt").write_text("a")
        (tmp / "sub").mkdir()
        (tmp / "sub" / "b.txt").write_text("b")
    assert (out / "a.txt").read_text() == "a" and (out / "sub" / "b.txt").read_text() == "b"
    assert json.loads((out / MARKER).read_text())["files"] == ["a.txt", "sub/b.txt"]


def test_a_folder_magtwin_wrote_is_replaced_as_a_unit(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out, "test") as tmp:
        (tmp / "old.txt").write_text("old")
    with pytest.raises(RuntimeError):
        with OutputFolder(out, "test") as tmp:
            (tmp / "new.txt").write_text("new")
            raise RuntimeError
    assert (out / "old.txt").read_text() == "old" and not (out / "new.txt").exists()  # a failure changes nothing
    with OutputFolder(out, "test") as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "new.txt"]


def test_a_folder_with_files_magtwin_did_not_write_is_refused_before_any_work(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"mine": true}')  # a user's file, with a name magtwin would write
    with pytest.raises(ConfigError, match="holds files magtwin did not write"):
        OutputFolder(out, "test")
    with OutputFolder(tmp_path / "second", "test") as tmp:
        (tmp / "a.txt").write_text("a")
    (tmp_path / "second" / "notes.txt").write_text("mine")  # added later by a person
    with pytest.raises(ConfigError, match="notes.txt"):
        OutputFolder(tmp_path / "second", "test")
    assert json.loads((out / "summary.json").read_text()) == {"mine": True}
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        OutputFolder(tmp_path / "file", "test")


def test_nothing_of_the_users_is_removed_not_even_an_empty_folder_a_fifo_or_a_replaced_file(tmp_path):
    """A second write into DIR replaces only what magtwin wrote there, with the content it wrote: a user's empty
    subfolder, a fifo, a listed file the user has since replaced, or a forged manifest stop it first."""
    def written(name):
        with OutputFolder(tmp_path / name, "test") as tmp:
            (tmp / "thesis.tex").write_text("magtwin's")
            (tmp / "plots").mkdir()
            (tmp / "plots" / "a.png").write_bytes(b"png")
        return tmp_path / name

    with OutputFolder(written("again"), "test") as tmp:  # untouched: may be replaced
        (tmp / "b.txt").write_text("b")
    assert sorted(p.name for p in (tmp_path / "again").iterdir()) == [MARKER, "b.txt"]
    (written("empty") / "mine").mkdir()
    os.mkfifo(written("fifo") / "pipe")
    (written("replaced") / "thesis.tex").write_text("the user's chapter 3")
    forged = tmp_path / "forged"
    forged.mkdir()
    (forged / "thesis.tex").write_text("the user's")
    (forged / MARKER).write_text(json.dumps({"command": "scan", "files": ["thesis.tex"]}))
    for name, says in (("empty", "mine"), ("fifo", "pipe"), ("replaced", "thesis.tex"), ("forged", "thesis.tex")):
        with pytest.raises(ConfigError, match=f"holds files magtwin did not write.*{says}"):
            OutputFolder(tmp_path / name, "test")
    assert (tmp_path / "replaced" / "thesis.tex").read_text() == "the user's chapter 3"
    assert (forged / "thesis.tex").read_text() == "the user's"


def test_files_are_readable_by_others(tmp_path):
    old = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) & 0o044 == 0o044


def test_json_output_has_no_nan(tmp_path):
    text = dumps_json({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf")}})
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": {"d": None}}
    write_json(tmp_path / "s.json", {"x": float("nan")})
    assert "NaN" not in (tmp_path / "s.json").read_text()


def test_single_files_replace_only_their_own_kind(tmp_path):
    mine = tmp_path / "cal.toml"
    mine.write_text("my notes")
    with pytest.raises(ConfigError, match="not a calibration file magtwin wrote"):
        check_replaceable(mine, lambda p: False, "calibration file")
    assert check_replaceable(tmp_path / "new.toml", lambda p: False, "calibration file") == tmp_path / "new.toml"


def test_a_byte_order_mark_is_text_and_a_repeated_column_is_refused(tmp_path):
    """What spreadsheet programs write (a UTF-8 byte-order mark first) reads as the same file without it; a CSV
    with one column twice is ambiguous, refused in one line naming it."""
    from twin.core.textfiles import read_csv_columns, read_toml

    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    plain.write_text("x_mm,y_mm\n1,2\n3,4\n")
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    for a, b in zip(read_csv_columns(plain, ["x_mm"]).values(), read_csv_columns(marked, ["x_mm"]).values()):
        assert (a == b).all()
    toml = tmp_path / "tool.toml"
    toml.write_bytes(b"\xef\xbb\xbf" + b'[magnet]\ngrade = "N52"\n')
    assert read_toml(toml) == {"magnet": {"grade": "N52"}}
    twice = tmp_path / "twice.csv"
    twice.write_text("x_mm,y_mm,x_mm\n1,2,3\n")
    with pytest.raises(ConfigError, match="x_mm appear more than once"):
        read_csv_columns(twice, ["x_mm"])


@pytest.mark.parametrize("row, fields", [("1,2,3", 3), ("1", 1), ("1,5,2", 3)])
def test_a_csv_row_with_more_or_fewer_fields_than_the_header_is_refused(tmp_path, row, fields):
    """An extra field used to be dropped without a word (csv's restkey), a missing one reported as 'None'."""
    from twin.core.textfiles import read_csv_columns

    path = tmp_path / "odmr.csv"
    path.write_text(f"freq_MHz,signal\n2600,1.0\n{row}\n2601,0.9\n")
    with pytest.raises(ConfigError, match=f"line 3 has {fields} fields, the header names 2"):
        read_csv_columns(path, ["freq_MHz", "signal"])


def test_a_killed_runs_hidden_leftovers_are_cleared_by_the_next_run(tmp_path):
    """What a kill leaves in a folder (hidden .partial and .old folders of any output there) goes with the next
    run that writes an output there, but only when the process that made them is gone (a running one may still be
    writing its own) and only folders that carry magtwin's mark: a user's folder named alike stays."""
    import signal
    import subprocess
    import sys

    from twin.core.io import MARKER, PARTIAL_MARK

    writer = ("import sys, time; from twin.core.io import OutputFolder\n"
              "with OutputFolder(sys.argv[1], 'scan') as tmp:\n"
              "    (tmp / 'a.txt').write_text('a'); print('writing', flush=True); time.sleep(60)\n")
    killed = subprocess.Popen([sys.executable, "-c", writer, str(tmp_path / "scan")], stdout=subprocess.PIPE, text=True)
    assert killed.stdout.readline().strip() == "writing"
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    assert len(list(tmp_path.glob(".scan.*.partial"))) == 1  # what SIGKILL leaves
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    old = tmp_path / f".out.{dead.pid}.old"
    alive = tmp_path / f".out.{os.getpid()}.abc.partial"
    users = [tmp_path / ".out.notes", tmp_path / f".out.{dead.pid}.mine.partial"]  # named alike, not marked
    for folder, mark in ((old, MARKER), (alive, PARTIAL_MARK), *((u, "x") for u in users)):
        folder.mkdir()
        (folder / mark).write_text("x")
    with OutputFolder(tmp_path / "out", "test") as tmp:
        (tmp / "a.txt").write_text("a")
    assert not list(tmp_path.glob(".scan.*")) and not old.exists()
    assert alive.is_dir() and all(u.is_dir() for u in users)
    assert not (tmp_path / "out" / PARTIAL_MARK).exists()


def test_a_file_where_the_output_folder_should_be_is_one_line(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ConfigError, match="a file stands where its folder should be"):
        atomic_write_text(tmp_path / "afile" / "x.csv", "a")
    with pytest.raises(ConfigError, match="afile is a file, so the folder cannot be made there"):
        OutputFolder(tmp_path / "afile" / "deeper" / "out", "scan")
