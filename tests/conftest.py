import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before any mujoco import; no display here

import tempfile

import numpy as np
import pytest


@pytest.fixture(scope="session", autouse=True)
def mujoco_warnings_to_python():
    """The tests' own model loads route MuJoCo's warnings as the twin's do: no MUJOCO_LOG.TXT anywhere."""
    from twin.model.assembly import route_mujoco_warnings

    route_mujoco_warnings()


@pytest.fixture(scope="session", autouse=True)
def magtwin_home(tmp_path_factory):
    """Every test's $MAGTWIN_HOME (scenes, caches, session logs) in the run's own temporary folder, never the
    user's: set before anything reads it, for this process and the subprocesses the tests start."""
    home = tmp_path_factory.mktemp("magtwin_home")
    previous = os.environ.get("MAGTWIN_HOME")
    os.environ["MAGTWIN_HOME"] = str(home)
    yield home
    if previous is None:
        os.environ.pop("MAGTWIN_HOME", None)
    else:
        os.environ["MAGTWIN_HOME"] = previous


@pytest.fixture(scope="session", autouse=True)
def user_home_in_the_run(tmp_path_factory):
    """What a library keeps in the user's home (rerun's analytics, Chromium's profile, matplotlib's font cache)
    goes to the run's own folder: $HOME and the XDG folders, for this process and its subprocesses."""
    home = tmp_path_factory.mktemp("home")
    names = {"HOME": home, "XDG_CONFIG_HOME": home / ".config", "XDG_DATA_HOME": home / ".local" / "share",
             "XDG_CACHE_HOME": home / ".cache", "XDG_STATE_HOME": home / ".local" / "state"}
    previous = {name: os.environ.get(name) for name in names}
    os.environ.update({name: str(path) for name, path in names.items()})
    yield home
    for name, value in previous.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


@pytest.fixture(scope="session", autouse=True)
def system_temp_in_the_run(tmp_path_factory):
    """What the code or a library puts in "the system temp" (an example's default output, Dask's scratch space)
    goes to the run's own temporary folder, for this process and the subprocesses the tests start."""
    temp = tmp_path_factory.mktemp("system_temp")
    previous = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"], tempfile.tempdir = str(temp), str(temp)
    yield temp
    if previous[0] is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = previous[0]
    tempfile.tempdir = previous[1]


@pytest.fixture(scope="session")
def twin():
    from twin import Twin

    return Twin()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def plan20(twin, tmp_path_factory):
    """A plan of at least 20 waypoints in the free scene, saved and read back (a typed Plan)."""
    from twin.planning.plans import Plan
    from twin.planning.sequence import plan_sequence
    from twin.studies.scan import grid, run_scan

    scan = run_scan(twin, field_T=5e-3, alpha_y=grid(10, 80, 17.5, "alpha_y"), alpha_z=grid(10, 80, 17.5, "alpha_z"))
    path = plan_sequence(twin, scan).save(tmp_path_factory.mktemp("plan") / "plan.json")
    plan = Plan.load(path)
    assert plan.n_targets >= 20
    return plan


@pytest.fixture(scope="session")
def plan3(twin, tmp_path_factory):
    """A short plan (3 targets): quick to run many times."""
    from twin.planning.plans import Plan
    from twin.planning.sequence import plan_sequence
    from twin.studies.scan import grid, run_scan

    scan = run_scan(twin, field_T=5e-3, alpha_y=grid(20, 40, 20, "alpha_y"), alpha_z=grid(20, 30, 10, "alpha_z"))
    path = plan_sequence(twin, scan.points[:3] and scan).save(tmp_path_factory.mktemp("plan3") / "plan.json")
    plan = Plan.load(path)
    assert plan.n_targets >= 3
    return plan


class CommandLog:
    """Wraps a robot link and keeps every joint command sent to it."""

    def __init__(self, robot):
        self.robot, self.sent = robot, []
        original = robot.move_joints

        def move(q, speed=1.0):
            self.sent.append(np.array(q, float))
            return original(q, speed)

        robot.move_joints = move


@pytest.fixture
def command_log():
    return CommandLog


_ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
_LEFTOVERS = ("MUJOCO_LOG.TXT",)


def pytest_sessionstart(session):
    session.config._magtwin_leftovers = {name for name in _LEFTOVERS if (_ROOT / name).exists()}


def pytest_sessionfinish(session, exitstatus):
    """A test run writes nothing into the checkout: a MUJOCO_LOG.TXT that appeared fails the run."""
    new = [n for n in _LEFTOVERS if (_ROOT / n).exists() and n not in session.config._magtwin_leftovers]
    if new:
        print(f"\nthe test run wrote {', '.join(new)} into the checkout (MuJoCo's warnings must be routed to Python)")
        session.exitstatus = 1
