"""A path or a timed curve that the safety gate refuses never ends a session (issue 35, item 15): it is planned
again with other seeds and planners, a refused curve goes via point by via point, and a field with no path the
gate passes is passed over for the next candidate, said in the log. Reproduced on the pose where ``magtwin track
--scene confocal --diffusion-deg2-per-s 0.1 --duration-s 600`` died."""
import numpy as np
import pytest

from bridge.links.sim import SimRobot
from bridge.motion import PathRefused, _attempts, gated_path, send_smooth
from bridge.safety import SafetyGate
from twin import Setup, Twin

# The refit baseline's move "to field 102" of the 600 s track: from the arm's pose after field 101 to the designed
# pose; the roadmap's path grazed base_link / wrist_link between its samples, and the gate refused it with every seed
# (the run ended, exit 2, at about 110 s).
TRACK_FROM = np.array([-0.478239, -0.836812, -0.040169, 1.463115, -1.863308, -0.0])
TRACK_TO = np.array([0.086364, -0.763645, -0.709993, 0.443647, 1.863715, 0.0])
HOME, FAR = np.array([0, 0.5, -1.25, 0, 0, 0]), np.array([-0.4, -0.4, 0.78, 1.9, -0.82, 0.75])  # both free


class RefusingGate(SafetyGate):
    """A gate that refuses the first ``n`` paths it is asked about (as a grazing contact between samples
    does), and every trajectory when ``curves`` is False."""

    def __init__(self, twin, n, curves=True):
        super().__init__(twin)
        self.n, self.asked, self.curves = n, 0, curves

    def allows(self, q_from, via, speed=0.3):
        self.asked += 1
        return self.asked > self.n and super().allows(q_from, via, speed)

    def allows_trajectory(self, trajectory, speed=0.3):
        return self.curves and super().allows_trajectory(trajectory, speed)


@pytest.fixture(scope="module")
def confocal():
    return Twin(Setup(scene="confocal"))


def test_a_refused_path_is_planned_again_by_other_seeds_and_planners(confocal):
    gate = RefusingGate(confocal, n=4)  # the roadmap with every seed, and RRTConnect's first seed, refused
    via = gated_path(confocal, gate, HOME, FAR, 0.3)
    assert gate.asked == 5 and np.allclose(via[-1], FAR)
    assert [name for name, _ in _attempts("roadmap")][:4] == ["roadmap"] * 3 + ["RRTConnect"]


def test_no_path_the_gate_passes_is_path_refused_and_nothing_is_sent(confocal):
    gate = RefusingGate(confocal, n=10**6)
    with pytest.raises(PathRefused, match="no path to field 7 passes the safety gate .9 attempts"):
        gated_path(confocal, gate, HOME, FAR, 0.3, where="to field 7")


def test_a_curve_the_gate_refuses_goes_via_point_by_via_point(confocal):
    robot = SimRobot(confocal.setup)
    gate = RefusingGate(confocal, n=0, curves=False)
    path = np.vstack([robot.joints(), gated_path(confocal, gate, robot.joints(), FAR, 0.3)])
    assert send_smooth(robot, gate, path, 0.3, where="to a field") == "stops"
    np.testing.assert_allclose(robot.joints(), path[-1], atol=0.02)


def test_the_move_that_ended_the_600_s_track_is_planned_again_and_passes(confocal):
    from twin.planning.paths import densify, plan_path

    gate = SafetyGate(confocal)
    roadmap = plan_path(gate.checker, confocal.planning_range, TRACK_FROM, TRACK_TO, "roadmap", seed=0)
    assert roadmap.ok and not gate.allows(TRACK_FROM, densify(roadmap.path, 0.25)[1:])  # what ended the run
    via = gated_path(confocal, gate, TRACK_FROM, TRACK_TO, 0.3, where="to field 102")
    np.testing.assert_allclose(via[-1], TRACK_TO)
    gate.check(TRACK_FROM, via)  # and it is the gate's own verdict


class RefusedFirst:
    """A vector magnet whose first request has no path the gate passes."""

    def __init__(self):
        self.requests = []

    def set_field(self, B):
        self.requests.append(np.asarray(B))
        if len(self.requests) == 1:
            raise PathRefused("no path to field 1 passes the safety gate (9 attempts; ...); nothing was sent")
        return type("R", (), {"B_predicted_T": np.asarray(B)})()


def test_a_candidate_without_a_gated_path_is_passed_over_and_said():
    from magtwin.workflows.tracking import set_first_reachable

    magnet, skipped = RefusedFirst(), []
    B = set_first_reachable(magnet, [np.array([0, 0, 1.0])], [20e-3, 10e-3], skipped)
    np.testing.assert_allclose(B, [0, 0, 10e-3])  # the next magnitude of the same direction
    assert len(skipped) == 1 and "nothing was sent" in skipped[0]
