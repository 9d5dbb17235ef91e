"""Scene files made to hurt (issue 35, items 10-12 and 17): text that would become MJCF, hand-edited scenes that
switch collision checking off, parts that would stall or crash the build, edits that put a part on the sample or
into the robot, forged registrations, output folders with the user's files and links in them. Each is refused in
one line within seconds, and nothing of the user's changes."""
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import trimesh

from twin import Setup, Twin
from twin.core.assets import asset
from twin.core.errors import AssetError, ConfigError, MagtwinError
from twin.model.scene_build import build_scene
from twin.model.scene_file import SceneFileError, read_scene_file
from twin.model.scenes import SceneError, load_mesh
from twin.studies.scan import grid, run_scan

STAGE = asset("parts", "xy_stage_70.stl")


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGTWIN_HOME", str(tmp_path / "home"))
    return tmp_path


def _scene(folder, description="an XY stage", part=STAGE, extra="", sample="[330, 0, 50]", pose="[330, 0, 0, 0, 0, 0]"):
    path = folder / "lab.toml"
    path.write_text(f'[scene]\ndescription = {description!r}\n\n[sample]\nposition_mm = {sample}\n\n'
                    f'[[part]]\nname = "stage"\nfile = "{part}"\nunits = "mm"\npose_mm_deg = {pose}\n{extra}')
    return path


def _octant_collisions(scene_xml) -> int:
    twin = Twin(Setup(scene=str(scene_xml)))
    scan = run_scan(twin, field_T=5e-3, alpha_y=grid(0, 90, 30, "alpha_y"), alpha_z=grid(0, 90, 30, "alpha_z"))
    return sum(1 for p in scan.points if not p.reachable)


def test_a_description_cannot_become_mjcf_and_the_build_holds_its_files_geoms(home):
    """The attack of item 10: '-->' in the description ended the XML comment and the rest was parsed as MJCF
    (contact detection switched off, so the octant's colliding poses read free). Escaped now: the built scene
    collides exactly like the honest one, and carries no element the file did not ask for."""
    honest = build_scene(_scene(home), home / "honest", views=False)
    attack = 'x --> <option><flag contact="disable"/></option> <!-- y'
    (home / "evil").mkdir()
    evil = build_scene(_scene(home / "evil", description=attack.replace('"', "'")), home / "evil" / "out", views=False)
    import xml.etree.ElementTree as ET

    root = ET.parse(evil.path).getroot()
    assert [e.tag for e in root] == [e.tag for e in ET.parse(honest.path).getroot()]  # nothing added
    assert _octant_collisions(evil.path) == _octant_collisions(honest.path) > 0


@pytest.mark.parametrize("edit, says", [
    (("<include", '<option><flag contact="disable"/></option><include'), "disables contacts"),
    (('<exclude body1="world" body2="base_link" />', '<exclude body1="world" body2="wrist_link" />'),
     "excludes contacts between world and wrist_link"),
    (("<include", '<option><flag override="enable"/></option><include'), "overrides contact margins"),
    (('<geom name="stage_0"', '<geom name="stage_0" margin="-0.004"'), "negative margin or gap"),
])
def test_a_hand_edited_scene_that_hides_collisions_is_refused_at_load(home, edit, says):
    built = build_scene(_scene(home), home / "out", views=False)
    text = built.path.read_text()
    assert edit[0] in text
    (home / "out" / "edited.xml").write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(AssetError, match=says):
        Twin(Setup(scene=str(home / "out" / "edited.xml")))


def _write_mesh(path, vertices, faces):
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


def test_parts_that_would_crash_stall_or_block_the_build_are_one_line_within_seconds(home, rng):
    box = trimesh.creation.box((10, 10, 10))
    far = box.vertices.copy()
    far[0] = [1e300, 0, 0]  # in a text format: an STL's float32 would make it infinite, refused as such
    soup = rng.uniform(0, 50, (3 * 20000, 3))
    cases = {
        "far.obj": (_write_mesh(home / "far.obj", far, box.faces), "beyond 1e\\+06"),
        "soup.stl": (_write_mesh(home / "soup.stl", soup, np.arange(len(soup)).reshape(-1, 3)), "separate pieces"),
    }
    for name, (path, says) in cases.items():
        t0 = time.monotonic()
        with pytest.raises(SceneError, match=says):
            load_mesh(path)
        assert time.monotonic() - t0 < 10, name
    long_box = _write_mesh(home / "long.stl", trimesh.creation.box((100_000, 20, 20)).vertices,
                           trimesh.creation.box((1, 1, 1)).faces)
    with pytest.raises(SceneError, match="reaches 50.0 m from the robot base"):
        build_scene(_scene(home, part=long_box, pose="[0, 0, 10, 0, 0, 0]"), home / "out", views=False)
    os.mkfifo(home / "blocks.mtl")
    obj = home / "tet.obj"
    obj.write_text("mtllib blocks.mtl\nv 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
    t0 = time.monotonic()
    assert len(load_mesh(obj).faces) == 4 and time.monotonic() - t0 < 10  # the material is optional, never read


def test_edits_that_put_a_part_on_the_sample_or_into_the_base_change_nothing(home):
    from magtwin.jobs.scene import scene_add, scene_move

    path = _scene(home)
    before = path.read_text()
    with pytest.raises(MagtwinError, match="inside part stage|inside stage"):
        scene_move(path, part="stage", pose_mm_deg=[330, 0, 30, 0, 0, 0])  # the stage's solid at the sample
    with pytest.raises(MagtwinError, match="the robot's base"):
        scene_move(path, part="stage", pose_mm_deg=[0, 0, 0, 0, 0, 0])
    with pytest.raises(MagtwinError, match="cannot be read|holds no triangles"):
        (home / "garbage.step").write_text("ISO-10303-21;\nnot a step file at all\n")
        scene_add(path, file="garbage.step", pose_mm_deg=[200, 100, 0, 0, 0, 0])
    assert path.read_text() == before and not list(home.glob(".*check*"))


def test_a_forged_or_outdated_registration_is_not_accepted(home):
    from magtwin.jobs.scene import scene_accept
    from twin.model.scene_file import geometry_digest

    path = _scene(home)
    for forged, says in (('"2026-12-01: 10 touches, residual rms 0.1 mm, 3 sigma 0.3 mm"', "no geometry digest"),
                         ('"ok; geometry 0123456789abcdef"', "changed since it was registered")):
        path.write_text(path.read_text().replace("[scene]\n", f"[scene]\nregistered = {forged}\n", 1))
        with pytest.raises(SceneFileError, match=says):
            scene_accept(path)
        path = _scene(home)
    digest = geometry_digest(read_scene_file(path))
    path.write_text(path.read_text().replace("[scene]\n", f'[scene]\nregistered = "x; geometry {digest}"\n', 1))
    assert scene_accept(path).summary["placement_uncertainty_mm"] == 0.0


def test_a_feature_in_the_air_is_refused_before_the_arm_moves(home):
    from bridge.runs.touch import TouchError
    from magtwin.jobs.scene import scene_register

    extra = "".join(f'\n  [[part.feature]]\n  name = "f{k}"\n  kind = "point"\n  point_mm = [{x}, 0, 38]\n'
                    for k, x in enumerate((0, 10, -10)))
    in_air = extra.replace("point_mm = [-10, 0, 38]", "point_mm = [-10, 0, 60]")
    with pytest.raises(TouchError, match="'f2' of part stage is 22.0 mm from the part's surface"):
        scene_register(_scene(home, extra=in_air), robot="sim")


def test_a_build_never_writes_through_a_link_over_a_users_file_or_into_a_users_folder(home):
    path = _scene(home)
    build_scene(path, home / "out")
    user = home / "my_pictures"
    user.mkdir()
    (user / "front.png").write_bytes(b"the user's picture")
    shutil.rmtree(home / "out" / "views")
    (home / "out" / "views").symlink_to(user)
    with pytest.raises(ConfigError, match="did not write"):
        build_scene(path, home / "out")
    assert (user / "front.png").read_bytes() == b"the user's picture"
    (home / "theirs").mkdir()
    (home / "theirs" / "notes.txt").write_text("mine")
    (home / "theirs" / ".scene.check.xml").write_text("mine too")
    with pytest.raises(ConfigError, match="did not write"):
        build_scene(path, home / "theirs")
    assert sorted(p.name for p in (home / "theirs").iterdir()) == [".scene.check.xml", "notes.txt"]
    rebuilt = build_scene(path, home / "fresh")
    build_scene(path, home / "fresh")  # its own folder: rebuilt in place
    assert rebuilt.path.is_file() and not list(home.glob(".fresh.*"))


def test_scene_build_cli_says_each_kind_in_one_line(home):
    (home / "a").mkdir(), (home / "b").mkdir()
    cases = [(_scene(home / "a", extra='\n[coacd]\npreprocess_resolution = 100000\n'), "allowed int 20..100"),
             (_scene(home / "b", sample="[0, 0, 50]"), "inside base_link_c0|the robot's base")]
    for path, says in cases:
        out = subprocess.run([sys.executable, "-m", "magtwin", "scene", "build", str(path), "--out",
                              str(home / "cli")], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
        assert __import__("re").search(says, out.stderr), out.stderr
