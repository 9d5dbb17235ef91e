"""Nonsense that was taken (issue 35, item 17), each now one line naming what is wrong and what is allowed."""
import numpy as np
import pytest

from twin.core.errors import ConfigError, MagnetSpecError, MagtwinError


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("tool, says", [
    ('[magnet]\nshape = "cuboid"\nsize_mm = [1e-6, 10, 10]\n', "smaller than any magnet or holder part"),
    ("[magnet]\ncount = true\n", "count: input should be a valid integer"),
    ('[magnet]\ngrade = "N42"\npolarization_T = 1.3\n', "both grade = 'N42' and polarization_T = 1.3"),
    ("[holder]\nshaft_length_mm = 0.0001\n", "smaller than any magnet or holder part"),
])
def test_tool_files_that_no_lab_has(tmp_path, tool, says):
    from twin.bench.config import load_tool

    with pytest.raises((ConfigError, MagnetSpecError), match=says):
        load_tool(_write(tmp_path / "tool.toml", tool))


def test_a_setup_file_with_a_tool_file_and_magnet_tables(tmp_path):
    from twin.bench.setup_file import SetupOptions, build_setup
    from twin.core.assets import asset

    setup = _write(tmp_path / "s.toml", f'[tool]\nfile = "{asset("tools", "default.toml")}"\n[magnet]\ngrade = "N42"\n')
    with pytest.raises(ConfigError, match="both \\[tool\\] file and a \\[magnet\\]"):
        build_setup(SetupOptions(setup_file=str(setup)))


def test_a_catalogue_with_two_magnets_of_one_name(tmp_path):
    from twin.placement.catalogue import read_catalogue

    entry = '[[magnet]]\nname = "a"\ndiameter_mm = 20\nlength_mm = 10\ngrade = "N52"\nhole = "none"\n'
    with pytest.raises(ConfigError, match="magnet #2 is named 'a' like an earlier one"):
        read_catalogue(_write(tmp_path / "c.toml", entry + entry.replace("20", "25")))


def test_an_error_source_set_twice():
    from magtwin.cli.calibration import _source_values

    with pytest.raises(ConfigError, match="gives hall_noise twice"):
        _source_values(["hall_noise=0.1", "hall_noise=0.2"])


def test_ik_targets_in_metres_where_millimetres_belong(tmp_path):
    from twin.bench.targets_file import read_magnet_targets

    metres = _write(tmp_path / "t.csv", "x_mm,y_mm,z_mm,ax,ay,az\n0.3,0.05,0.2,0,0,-1\n0.32,0.0,0.2,0,0,-1\n")
    with pytest.raises(ConfigError, match="millimetres .metres written"):
        read_magnet_targets(metres)
    centres, _ = read_magnet_targets(_write(tmp_path / "mm.csv", "x_mm,y_mm,z_mm,ax,ay,az\n300,50,200,0,0,-1\n"))
    np.testing.assert_allclose(centres, [[0.3, 0.05, 0.2]])


def test_an_experiment_with_another_kinds_table(tmp_path):
    from magtwin.workflows.experiment import load_experiment

    mixed = _write(tmp_path / "e.toml", '[experiment]\nkind = "session"\n[track]\nduration_s = 60\n')
    with pytest.raises(ConfigError, match="kind = 'session', but the file has a \\[track\\] table"):
        load_experiment(mixed)


def test_a_recording_to_a_place_nothing_can_be_written_is_refused_before_the_work():
    from twin.model.recording import check_recording_target

    with pytest.raises(ConfigError, match="nothing can be written in /proc"):
        check_recording_target("/proc/run.rrd")


def test_teach_takes_only_enter_and_q_and_binary_input_ends_it():
    from magtwin.jobs.bridge import teach_commands

    assert list(teach_commands([b"\n", b"  \n", b"Q\n"])) == ["", "", "q"]
    note, *rest = list(teach_commands([b"record please\n"]))
    assert "is not a command" in note and rest == []
    assert list(teach_commands([b"\n", b"\x00\xff\xfe garbage\n", b"\n"]))[1:] == [
        "standard input is not typed text (binary data?): finishing with the poses recorded so far", "q"]
    assert list(teach_commands([b"x" * 5000 + b"\n"]))[-1] == "q"  # a line of kilobytes is no keypress


def test_a_scene_import_100_m_long_is_refused(tmp_path):
    import trimesh

    from twin.model.scenes import import_scene

    box = tmp_path / "box.stl"
    trimesh.creation.box((100_000, 100, 100)).export(box)
    with pytest.raises(MagtwinError, match="100.0 m across"):
        import_scene(box, "longbox", "mm", [300, 0, 50, 0, 0, 0], [300, 200, 50], out_dir=tmp_path / "scenes")
