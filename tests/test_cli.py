"""The command line, run as a user runs it: a subprocess of the installed ``magtwin`` entry point."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

MAGTWIN = [shutil.which("magtwin")] if shutil.which("magtwin") else [sys.executable, "-m", "magtwin"]


def run(*args):
    return subprocess.run([*MAGTWIN, *args], capture_output=True, text=True, timeout=120)


def test_info_json():
    p = run("info", "--json")
    assert p.returncode == 0, p.stderr
    info = json.loads(p.stdout)
    assert [j["name"] for j in info["joints"]] == [f"joint_{i}" for i in range(1, 7)]
    assert info["joints"][0]["upper_deg"] == pytest.approx(np.degrees(2.90), abs=1e-3)
    assert 0 < info["tool"]["mass_kg"] <= 0.3
    assert info["tool"]["magnet_moment_Am2"] > 0
    assert info["sensor"]["position_m"] == [0.38, 0.08, 0.1]


def test_field_json_matches_the_api(twin):
    q_deg = [10, 20, -30, 5, -50, 15]
    p = run("field", "--joints", *map(str, q_deg), "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert set(out) >= {"B_sensor_mT", "B_world_mT", "magnet_position_m"}
    s = twin.state(np.radians(q_deg))
    np.testing.assert_allclose(out["B_sensor_mT"], s.B_sensor * 1e3, atol=1e-6)
    np.testing.assert_allclose(out["B_world_mT"], s.B_world * 1e3, atol=1e-6)
    np.testing.assert_allclose(out["magnet_position_m"], s.magnet_pos, atol=1e-6)


def test_field_in_radians_and_with_a_turned_sensor():
    p = run("field", "--rad", "--joints", "0", "0.3", "-0.5", "0", "-1.0", "0", "--sensor-rpy-deg", "0", "0", "90",
            "--json")
    out = json.loads(p.stdout)
    bw, bs = np.array(out["B_world_mT"]), np.array(out["B_sensor_mT"])
    np.testing.assert_allclose(bs, [bw[1], -bw[0], bw[2]], atol=1e-6)  # sensor x = world y


def _every_action(parser, prefix=()):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _every_action(sub, (*prefix, name))
        elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            yield " ".join(prefix), action


def test_every_option_has_help_that_states_its_default():
    from magtwin.cli import build_parser

    parser = build_parser()
    actions = list(_every_action(parser))
    assert len(actions) > 200
    for command, action in actions:
        assert action.help, f"magtwin {command} {action.option_strings or action.dest} has no help"
    emulate = parser._subparsers._group_actions[0].choices["emulate"]._subparsers._group_actions[0].choices["ned2"]
    assert "(default 40001" in emulate.format_help().replace("\n", " ").replace("  ", " ")


def test_a_negative_number_in_scientific_notation_is_a_number():
    p = run("field", "--joints", "-1e-5", "0", "0", "0", "0", "-2.5E-3", "--rad", "--json")
    assert p.returncode == 0, p.stderr
    q = run("field", "--joints", "0", "0", "0", "0", "0", "-0.0025", "--rad", "--json")
    np.testing.assert_allclose(json.loads(p.stdout)["B_sensor_mT"], json.loads(q.stdout)["B_sensor_mT"], atol=1e-6)


@pytest.mark.parametrize("args, says", [
    (("info", "--magnet-diameter-mm", "-3"), "magnet diameter must be positive, got -3 mm"),
    (("info", "--grade", "N99"), "unknown magnet grade 'N99'"),
    (("info", "--hole-diameter-mm", "31"), "hole of 31.00 mm does not fit"),
    (("info", "--magnet-count", "2"), "exceeds the Ned2 payload"),
    (("field", "--joints", "0", "0", "0", "0", "0", "170"), "joint_6 = 170.00 deg is outside its range"),
    (("field", "--joints", "0", "0"), "expected 6 values per arm"),
    (("field", "--joints", "0", "0", "0", "0", "0", "0", "0"), "expected 6 values per arm (6 for one arm, 12 for two, ...), got 7"),
    (("field", "--joints", *["0"] * 12), "the setup has 1 arm(s) (arm): give 6 joint values"),
    (("field", "--joints", *["0"] * 6, "--sample-size-mm", "0"), "--sample-size-mm: 0 is outside (0, 20]"),
    (("field", "--joints", *["0"] * 6, "--nv-axis", "0", "0", "0"), "--nv-axis needs 3 finite components"),
    (("field", "--joints", "-1e-5", "0", "0", "0", "0", "-1e3"), "joint_6 = -1000.00 deg is outside its range"),
    (("info", "--scene", "nowhere"), "unknown scene 'nowhere'; built-in scenes: confocal, cryostat, free"),
    (("info", "--tool", "/nonexistent.toml"), "file not found"),
    (("info", "--hole", "none", "--hole-diameter-mm", "5"), "a hole diameter is given for a magnet without a hole"),
    (("info", "--tool", "EMPTY"), "holds no table: a tool file has [magnet]"),
    (("info", "--setup", "EMPTY"), "holds no table: a setup file has"),
])
def test_bad_input_gives_one_clear_line(args, says, tmp_path):
    (tmp_path / "empty.toml").write_text("")
    args = [str(tmp_path / "empty.toml") if a == "EMPTY" else a for a in args]
    p = run(*args)
    assert p.returncode == 2
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert says in lines[0] and "Traceback" not in p.stderr


def test_a_bad_recording_target_is_refused_before_any_work(tmp_path):
    """A long job must not lose its recording, or its results, at the end: the target is checked at parse time."""
    import contextlib
    import io

    from magtwin.cli import main

    (tmp_path / "afile").write_text("x")
    for target, says in ((tmp_path / "afile" / "x.rrd", "is a file, so the recording cannot go there"),
                         (tmp_path / "x.txt", "give a file ending in .rrd"), (tmp_path, "give a file ending in .rrd"),
                         ("connect=", "give a file ending in .rrd")):
        for command in (["scan", "--step-deg", "45"], ["rehearse", "--out", str(tmp_path / "r")],
                        ["track", "--out", str(tmp_path / "t")]):
            err = io.StringIO()
            with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit_:
                main([*command, "--rerun", str(target)])
            assert exit_.value.code == 2 and says in err.getvalue() and len(err.getvalue().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing was started


ZEROS = ["--joints", "0", "0", "0", "0", "0", "0"]


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["field", "--tool", "{fifo}", *ZEROS], ["field", "--setup", "{fifo}", *ZEROS],
                                  ["field", "--calibration", "{fifo}", *ZEROS], ["run", "{fifo}", "--out", "{out}"],
                                  ["ik", "--targets", "{fifo}"]])
def test_a_fifo_given_as_a_file_is_one_line_not_a_hang(tmp_path, argv):
    import os
    import subprocess
    import sys

    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    argv = [a.format(fifo=fifo, out=tmp_path / "out") for a in argv]
    p = subprocess.run([sys.executable, "-m", "magtwin", *argv], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "fifo" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
