"""Setup search (magtwin place): scores agree with magtwin design, bases never overlap the scene, the search is
reproducible from its seed on local processes and on a Dask cluster that loses a worker mid-run."""
import json
import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from magtwin.jobs import twin as twin_jobs
from magtwin.jobs.place import place
from twin.bench.setup import BasePose, Setup
from twin.core.errors import ConfigError
from twin.model.twin import Twin
from twin.placement.catalogue import default_catalogue, read_catalogue
from twin.placement.score import SetupTask, _miss_kind, base_overlap, evaluate_setup, scene_top_z
from twin.placement.search import MIN_BASE_DISTANCE_M, PlaceSpec, lattice, refine_tasks

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

SMALL = dict(fields_T=(5e-3,), sphere="octant", step_deg=45.0, region_mm=(-100, 300, -200, 200), grid_mm=200.0)


def _grid(sphere, step):
    ay, az = twin_jobs.angle_grids(*twin_jobs.sphere_ranges(sphere, step), step)
    return tuple(map(float, ay)), tuple(map(float, az))


def test_the_built_in_catalogue_has_four_magnets_within_the_payload():
    magnets = default_catalogue()
    assert len(magnets) >= 4 and len({m.name for m in magnets}) == len(magnets)
    assert all(0 < m.tool.mass_kg <= 0.3 for m in magnets)
    assert len({round(m.tool.moment_Am2, 3) for m in magnets}) == len(magnets)  # really different magnets


@pytest.mark.parametrize("text, says", [
    ('[[magnet]]\nname = "huge"\ndiameter_mm = 50\nlength_mm = 50\ngrade = "N52"\n', "payload"),
    ('[[magnet]]\ndiameter_mm = 20\nlength_mm = 20\n', "needs a name"),
    ('[[magnet]]\nname = "x"\ndiameter_mm = 20\ncolour = "red"\n', "unknown key"),
    ('[shelf]\n', "unknown table"),
    ('title = "none"\n', "unknown table"),
])
def test_a_bad_catalogue_is_refused_in_one_line(tmp_path, text, says):
    path = tmp_path / "catalogue.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=says) as err:
        read_catalogue(path)
    assert "\n" not in str(err.value)


def test_the_lattice_keeps_to_the_region_and_within_reach():
    points = lattice((-0.3, 0.6, -0.4, 0.4), (0.36, 0.0), 0.1, 0.55)
    assert len(points) > 20
    for x, y in points:
        assert -0.3 <= x <= 0.6 and -0.4 <= y <= 0.4
        assert MIN_BASE_DISTANCE_M <= math.hypot(x - 0.36, y) <= 0.55


def test_a_base_on_the_breadboard_is_refused_by_name_and_the_table_carries_it():
    import mujoco

    twin = Twin(Setup(scene="confocal"))
    table = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_GEOM, "table")
    assert scene_top_z(twin.model, twin.data, table) == pytest.approx(0.0, abs=1e-9)
    assert base_overlap(twin) is None
    inside = Setup(scene="confocal", base=BasePose((0.45, 0.0), math.pi))  # in the microscope's stage
    with pytest.raises(ConfigError, match="base_link_c0\\) is .* mm inside stage_0"):  # no twin stands there
        Twin(inside)
    score = evaluate_setup(SetupTask(inside, "default", (5e-3,), *_grid("octant", 45)))
    assert score.refused and "inside stage_0" in score.refused and score.coverage == 0


def test_miss_reasons_are_read_from_the_survey_method():
    both = ("axis: axis pose: joint_limits; field-ik: no free solution: 663 placements make this field within "
            "reach, 652 arm solutions of them are inside the joint ranges and all collide; replace: none")
    assert _miss_kind(both) == "collision"
    assert _miss_kind("axis: x; field-ik: no placement making this field is within the arm's reach; replace: y") \
        == "reach"
    assert _miss_kind("field-ik: 40 placements make this field within reach; none has an arm solution inside the "
                      "joint ranges") == "joint_limits"


def test_a_setup_scores_what_magtwin_design_covers():
    setup = Setup(scene="confocal", base=BasePose((0.05, -0.05), 0.1))
    score = evaluate_setup(SetupTask(setup, "default", (20e-3,), *_grid("octant", 45)))
    design = twin_jobs.design(setup, field_T=20e-3, step_deg=45.0, workers=1).summary
    assert score.coverage == pytest.approx(design["coverage"]["auto"])
    assert 0 < score.coverage < 1  # a real mix, so agreement means something
    assert sum(score.misses.values()) == round((1 - design["coverage_rows"]["auto"]) * design["n_targets"])
    assert score.clearance_mm > 0 and score.travel_rad > 0


def test_the_refinement_moves_come_from_the_seed_and_stay_in_the_region():
    spec = PlaceSpec(Setup(scene="free"), tuple(default_catalogue()[:1]), (5e-3,), _grid("octant", 45),
                     _grid("octant", 45), spacing_m=0.2)
    from twin.placement.score import SetupScore

    screened = [SetupScore((100.0, 0.0), 0.0, spec.magnets[0].name, "screen", coverage=0.5)]
    region = (0.0, 0.2, -0.1, 0.1)
    tasks = [refine_tasks(spec, screened, (0.38, 0.08), np.random.default_rng(s).uniform(-0.5, 0.5, (2, 4, 3)),
                          region) for s in (0, 0, 1)]
    xy = [[t.setup.base.xy_m for t in ts] for ts in tasks]
    assert xy[0] == xy[1] != xy[2]
    for x, y in xy[0]:
        assert 0.0 <= x <= 0.2 and -0.1 <= y <= 0.1


def test_the_screen_designs_with_axis_and_field_ik_and_the_final_with_the_whole_auto():
    from magtwin.jobs.place import place_spec
    from twin.design.methods import ORDER, QUICK_ORDER
    from twin.placement.search import _task

    spec = place_spec(Setup(scene="confocal"), default_catalogue()[:1], **{k: v for k, v in SMALL.items()
                                                                         if k != "region_mm"})
    magnet = spec.magnets[0]
    assert _task(spec, (0.1, 0.0), 0.0, magnet, "screen", spec.screen_grid).design_order == QUICK_ORDER
    assert _task(spec, (0.1, 0.0), 0.0, magnet, "final", spec.final_grid).design_order == ORDER
    assert place_spec(Setup(scene="confocal"), [magnet], screen="full").screen_order == ORDER
    # fewer methods never cover more: what the quick screen covers, the whole auto covers by the same method
    setup = Setup(scene="confocal", base=BasePose((0.05, -0.05), 0.1))
    quick, whole = (evaluate_setup(SetupTask(setup, "default", (20e-3,), *_grid("octant", 45), keep_grids=True,
                                             design_order=order)) for order in (QUICK_ORDER, ORDER))
    assert 0 < quick.coverage <= whole.coverage
    for a, b in zip(quick.grids[0].points, whole.grids[0].points):
        if a.covered(a.chosen):
            assert b.covered(b.chosen) and a.chosen.method == b.chosen.method != "auto:replace"


def test_a_tie_with_the_setup_as_given_keeps_it_and_says_so():
    """Moving the robot and buying a magnet for +0.0 points is no recommendation."""
    from magtwin.jobs.place import _why
    from twin.placement.score import SetupScore
    from twin.placement.search import PlaceResult

    given = SetupScore((0.0, 0.0), 0.0, "the given tool", "given", coverage=0.5, misses={"collision": 3})
    moved = SetupScore((150.0, 80.0), 0.3, "D40x20 N52", "final", coverage=0.5, clearance_mm=9.0)
    better = SetupScore((150.0, 80.0), 0.3, "D40x20 N52", "final", coverage=0.6)
    assert PlaceResult([moved, given], given).best is given
    assert "keep it" in _why(given, given) and "collision 3" in _why(given, given)
    assert PlaceResult([better, given], given).best is better


def _ranking(summary):
    return [(tuple(r["base_xy_mm"]), r["base_yaw_deg"], r["magnet"], r["coverage"], r["clearance_mm"])
            for r in summary["ranking"]]


@pytest.fixture(scope="module")
def catalogue(tmp_path_factory):
    path = tmp_path_factory.mktemp("cat") / "two.toml"
    path.write_text('[[magnet]]\nname = "D30x30 N52"\ndiameter_mm = 30\nlength_mm = 30\ngrade = "N52"\nhole = '
                    '"none"\n\n[[magnet]]\nname = "D20x20 N52"\ndiameter_mm = 20\nlength_mm = 20\ngrade = "N52"\n'
                    'hole = "none"\n')
    return str(path)


@pytest.fixture(scope="module")
def local_run(catalogue, tmp_path_factory):
    out = tmp_path_factory.mktemp("place") / "local"
    return place(Setup(scene="confocal"), magnets_file=catalogue, out=out, workers=2, **SMALL), out


def test_place_writes_a_best_setup_that_design_reproduces(local_run):
    result, out = local_run
    s = result.summary
    assert {"best", "default_coverage", "n_setups", "seed"} <= set(s)
    assert set(s["best"]) >= {"base_xy_mm", "base_yaw_deg", "magnet", "coverage"}
    assert s["best"]["coverage"] >= s["default_coverage"]
    assert s["n_setups"] == len(open(out / "ranking.csv").read().splitlines()) - 1
    for name in ("heatmap.png", "coverage_1_5mT.png", "best_setup.toml", "best_scene.xml", "summary.json"):
        assert (out / name).stat().st_size > 0
    info = subprocess.run([sys.executable, "-m", "magtwin", "info", "--setup", str(out / "best_setup.toml"),
                           "--json"], capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["base"]["xy_mm"] == pytest.approx(s["best"]["base_xy_mm"], abs=1e-3)
    from twin.bench.setup_file import SetupOptions, build_setup

    setup, _ = build_setup(SetupOptions(setup_file=str(out / "best_setup.toml")))
    design = twin_jobs.design(setup, field_T=5e-3, step_deg=45.0, workers=1).summary
    assert design["coverage"]["auto"] == pytest.approx(s["best"]["coverage"])


def test_a_dask_cluster_that_loses_a_worker_gives_the_local_result(local_run, catalogue, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=40) as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:  # magtwin must not need a default one
        pids = list(client.run(os.getpid).values())
        killed = []

        def kill_one_after_the_first_result(stage):
            def tick(done, total):
                if done == 1 and not killed:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(pids[0])
            return tick

        from magtwin.jobs.place import place_spec
        from twin.placement.search import search

        spec = place_spec(Setup(scene="confocal"), read_catalogue(catalogue), **SMALL)
        result = search(spec, dask=cluster.scheduler_address, progress=kill_one_after_the_first_result)
        assert killed and pids[0] not in client.run(os.getpid).values()
    local = local_run[0].summary
    assert [(s.base_xy_mm, s.base_yaw_deg, s.magnet, round(s.coverage, 6), round(s.clearance_mm, 3))
            for s in result.ranked] == _ranking(local)
    assert result.n_setups == local["n_setups"]


def test_place_refuses_bad_input_in_one_line(monkeypatch):
    import twin.placement.task_pool

    for kwargs, says in ((dict(region_mm=(0, -1, 0, 1)), "X0 < X1"), (dict(yaw_deg=(30, 10)), "A0 <= A1"),
                         (dict(dask="scheduler:8786"), "tcp://"), (dict(dask="inproc://x"), "tcp://"),
                         (dict(fields_T=()), "1 to 8"), (dict(screen="thorough"), "quick, full")):
        with pytest.raises(ConfigError, match=says):
            place(Setup(scene="free"), **{**SMALL, **kwargs})
    monkeypatch.setattr(twin.placement.task_pool, "DASK_CONNECT_TIMEOUT_S", 1)
    with pytest.raises(ConfigError, match="is not a Dask scheduler that answers"):
        place(Setup(scene="free"), dask="tcp://127.0.0.1:9", **SMALL)


def test_a_peer_that_is_no_dask_scheduler_is_one_line(monkeypatch):
    """Issue 35, item 16: something else listening at --dask (here bytes Dask reads as frame lengths) ended in a
    MemoryError and a traceback; it is named in one line before any Client exists."""
    import socket
    import threading

    import twin.placement.task_pool

    monkeypatch.setattr(twin.placement.task_pool, "DASK_CONNECT_TIMEOUT_S", 2)
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def babble():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                try:
                    conn.sendall(b"\xff" * 64 + b"HTTP/1.1 200 OK\r\n\r\n" * 50)
                except OSError:
                    pass

    threading.Thread(target=babble, daemon=True).start()
    try:
        with pytest.raises(ConfigError, match=f"tcp://127.0.0.1:{port} is not a Dask scheduler"):
            place(Setup(scene="free"), dask=f"tcp://127.0.0.1:{port}", **SMALL)
    finally:
        server.close()


def test_pool_workers_exit_when_their_parent_is_killed(tmp_path):
    """A kill of magtwin (not Ctrl-C) reaches only the parent: its workers must not run on for nobody. Each worker
    writes its pid in one write (print's two writes from two processes could interleave into one line)."""
    import time

    script = tmp_path / "parent.py"
    script.write_text("import os, sys, time\nfrom twin.placement.task_pool import map_tasks\n"
                      "def work(t):\n    os.write(1, f'{os.getpid()}\\n'.encode())\n    time.sleep(60)\n"
                      "if __name__ == '__main__':\n    map_tasks(work, [1, 2], workers=2)\n")
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=tmp_path,
                              env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    workers = [int(parent.stdout.readline()) for _ in range(2)]
    parent.kill()
    parent.wait(timeout=10)
    deadline = time.monotonic() + 10
    alive = workers
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [pid for pid in alive if _alive(pid)]
    assert not alive


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
