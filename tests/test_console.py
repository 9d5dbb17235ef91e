"""``magtwin console``: who may use it, what it draws, and the page driven in headless Chromium against the emulated
Ned2 and the simulated arm (Go reaches the designed pose, Stop brings the arm to rest in time)."""
import http.client
import json
import re
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from chromium_page import HeadlessChromium, chromium_path
from processes import start_magtwin, start_with_ports, stop

from bridge.emulators.ned2 import read_state
from magtwin.console.direction_map import DirectionMap, sphere_direction
from magtwin.console.scene_json import BodyPoses, scene_description
from magtwin.console.security import Guard, is_loopback
from magtwin.jobs.console import parse_bind
from twin.bench.setup import Setup
from twin.core.errors import ConfigError
from twin.design import FieldDesigner
from twin.model.twin import Twin

TOKEN = "t0ken-for-tests"
REST_RAD, REST_WINDOW_S = 3e-3, 0.2  # at rest: every joint within 3 mrad of itself over 0.2 s (bridge.links.robot)


# --- who may use it -------------------------------------------------------------------------------------------------
def _headers(**given):
    return {k.lower().replace("_", "-"): v for k, v in given.items()}


@pytest.mark.parametrize("method, headers, query, allowed", [
    ("POST", _headers(host="127.0.0.1:8500", x_magtwin_token=TOKEN), {}, True),  # a script: no Origin
    ("POST", _headers(host="localhost:8500", origin="http://localhost:8500", x_magtwin_token=TOKEN), {}, True),
    ("POST", _headers(host="127.0.0.1:8500"), {}, False),  # no token
    ("POST", _headers(host="127.0.0.1:8500", x_magtwin_token="wrong"), {}, False),
    ("POST", _headers(host="127.0.0.1:8500", origin="http://evil.example", x_magtwin_token=TOKEN), {}, False),
    ("POST", _headers(host="127.0.0.1:8500", origin="null", x_magtwin_token=TOKEN), {}, False),
    ("POST", _headers(host="rebound.example:8500", x_magtwin_token=TOKEN), {}, False),  # DNS rebinding
    ("POST", _headers(host="127.0.0.1:8501", x_magtwin_token=TOKEN), {}, False),
    ("GET", _headers(host="127.0.0.1:8500"), {}, True),  # loopback: reading needs no token
    ("GET", _headers(host="127.0.0.1:8500", origin="http://evil.example"), {}, False),
])
def test_the_guard_on_loopback(method, headers, query, allowed):
    refusal = Guard("127.0.0.1", 8500, TOKEN).refusal(method, headers, query)
    assert (refusal is None) == allowed, refusal
    assert refusal is None or len(refusal.splitlines()) == 1


def test_beyond_loopback_every_request_needs_the_token():
    guard = Guard("192.168.1.20", 8500, TOKEN)
    host = {"host": "192.168.1.20:8500"}
    assert "token" in guard.refusal("GET", host, {})
    assert guard.refusal("GET", host, {"token": TOKEN}) is None
    assert guard.refusal("GET", host, {}, asset=True) is None  # the page's code, not data
    assert guard.refusal("GET", {"host": "127.0.0.1:8500"}, {"token": TOKEN}) is not None  # only its own name
    assert guard.url().startswith("http://192.168.1.20:8500/?token=")
    assert is_loopback("::1") and is_loopback("localhost") and not is_loopback("0.0.0.0")


@pytest.mark.parametrize("text, says", [("8500", "HOST:PORT"), ("127.0.0.1:99999", "HOST:PORT"),
                                        (":8500", "HOST:PORT"), ("127.0.0.1:http", "HOST:PORT")])
def test_bad_binds_are_one_line(text, says):
    with pytest.raises(ConfigError, match=says):
        parse_bind(text)
    assert parse_bind("[::1]:0") == ("::1", 0)


# --- what it draws --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def free_twin():
    return Twin(Setup(scene="free"))


def test_the_drawn_magnet_is_where_the_twin_puts_it(free_twin):
    """The page's poses against the twin's own kinematics (magnet_poses, another code path): the magnet's centre
    and the tool's body at a few configurations."""
    poses = BodyPoses(free_twin)
    description = scene_description(free_twin)
    assert len(description["moving"]) == len(poses.bodies) >= 7 and description["shapes"]
    rng = np.random.default_rng(3)
    lo, hi = free_twin.planning_range.T
    for q in lo + rng.uniform(0, 1, (4, 6)) * (hi - lo):
        bodies, magnet = poses(q)
        _, _, pos, _ = free_twin.magnet_poses(q[None])
        assert np.allclose(magnet, pos[0], atol=2e-6)
        assert len(bodies) == len(description["moving"]) and np.allclose(np.linalg.norm(np.array(bodies)[:, 3:], axis=1), 1)


def test_the_map_marks_what_go_can_make(free_twin):
    """Every direction the map marks reached has a design within tolerance, every other none (the designer asked
    again, independently); the map's angles are the sphere's."""
    assert np.allclose(sphere_direction(90, 90), [0, 1, 0]) and np.allclose(sphere_direction(180, 0), [0, 0, -1])
    setup = Setup(scene="confocal")
    field_map = DirectionMap(setup, setup.margin_m, step_deg=45.0).at(10e-3, Twin(setup).robot.home_rad)
    reached = np.array(field_map["reachable"])
    assert reached.shape == (5, 8) and 0 < reached.mean() < 1  # the confocal scene blocks some directions
    designer = FieldDesigner(Twin(setup))
    for i, t in enumerate(field_map["polar_deg"]):
        for j, p in enumerate(field_map["azimuth_deg"][::3]):
            design = designer.design("auto", 10e-3 * sphere_direction(t, p), designer.twin.robot.home_rad,
                                     min_clearance_m=setup.margin_m + 2e-3)
            assert design.within_tolerance == reached[i, 3 * j]
    with pytest.raises(ConfigError, match="beyond this magnet"):
        DirectionMap(setup, setup.margin_m).at(5.0, Twin(setup).robot.home_rad)


# --- the console as a process ---------------------------------------------------------------------------------------
def _url(proc) -> str:
    return re.search(r"http://\S+", proc.printed[-1]).group(0)


def _request(url: str, path: str, method: str = "GET", body=None, headers=None, timeout: float = 120.0):
    """(status, JSON answer) of a request to the console at ``url`` (its printed address)."""
    base = url.split("/?")[0]
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(base + path, data=data, method=method, headers={
        **({"Content-Type": "application/json"} if data is not None else {}), **(headers or {})})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as answer:
            return answer.status, json.loads(answer.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def _token(url: str) -> str:
    return url.split("token=")[1]


def _rest_time(read_joints, since: float, timeout_s: float = 10.0) -> float:
    """Seconds from ``since`` (monotonic) to the first reading of the first REST_WINDOW_S over which every joint
    stays within REST_RAD, reading every 20 ms."""
    readings, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        readings.append((time.monotonic(), np.asarray(read_joints(), float)))
        now = readings[-1][0]
        window = [q for t, q in readings if t >= now - REST_WINDOW_S]
        if now - readings[0][0] >= REST_WINDOW_S and np.all(np.ptp(window, axis=0) <= REST_RAD):
            start = next(t for t, _ in readings if t >= now - REST_WINDOW_S)
            return start - since
        time.sleep(0.02)
    raise AssertionError(f"the arm did not come to rest within {timeout_s} s")


def _wait_moving(read_joints, timeout_s: float = 60.0) -> None:
    q0, deadline = np.asarray(read_joints()), time.monotonic() + timeout_s
    while np.max(np.abs(np.asarray(read_joints()) - q0)) < 0.02:
        assert time.monotonic() < deadline, "the arm never started moving"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def emulated_console():
    """``magtwin emulate ned2`` (real time) and ``magtwin console`` on it, as a lab runs them (one pair for the
    module's tests: the refusals test checks that nothing moved, the page's test moves it after)."""
    ned2, (tcp, state) = start_with_ports(lambda p: ["emulate", "ned2", "--port", str(p[0]), "--state-port",
                                                     str(p[1]), "--rosbridge-port", "0"], 2, "pyniryo TCP on")
    console = start_magtwin(["console", "--robot", f"127.0.0.1:{tcp}", "--hall", "sim", "--bind", "127.0.0.1:0"],
                            "magtwin console: http://")
    try:
        yield _url(console), lambda: read_state("127.0.0.1", state)["joints"]
    finally:
        stop([console, ned2])


@pytest.mark.slow
def test_one_page_controls_the_others_watch_and_anyone_stops(emulated_console):
    from websockets.sync.client import connect

    url, joints = emulated_console
    port, token = int(re.search(r":(\d+)/", url).group(1)), _token(url)
    origin = f"http://127.0.0.1:{port}"
    with connect(f"ws://127.0.0.1:{port}/ws?page=first&token={token}", origin=origin) as first:
        assert json.loads(first.recv(timeout=10))["you_control"]
        with connect(f"ws://127.0.0.1:{port}/ws?page=second&token={token}", origin=origin) as second:
            assert not json.loads(second.recv(timeout=10))["you_control"]
            page = {"X-Magtwin-Token": token, "Origin": origin, "X-Magtwin-Page": "second"}
            status, answer = _request(url, "/api/field", "POST", {"B_mT": [0.0, 3.0, -4.0]}, page)
            assert status == 409 and "another page controls the arm" in answer["error"]
            assert _request(url, "/api/stop", "POST", {}, page)[0] == 200  # a watcher may always stop
        with pytest.raises(Exception):  # a WebSocket from another site's page is refused at its handshake
            connect(f"ws://127.0.0.1:{port}/ws?page=evil&token={token}", origin="http://evil.example")
    deadline = time.monotonic() + 5  # the first page gone: the next one with the token takes over
    with connect(f"ws://127.0.0.1:{port}/ws?page=third&token={token}", origin=origin) as third:
        while not json.loads(third.recv(timeout=10))["you_control"]:
            assert time.monotonic() < deadline


@pytest.mark.slow
def test_refused_requests_move_nothing(emulated_console):
    url, joints = emulated_console
    port = int(re.search(r":(\d+)/", url).group(1))
    before = np.array(joints())
    refused_before = len(_request(url, "/api/state")[1]["refusals"])  # the module's other tests may have added some
    field = {"B_mT": [0.0, 3.0, -4.0], "frame": "sensor"}
    token = {"X-Magtwin-Token": _token(url)}
    for headers, says in (({}, "needs the console's token"), ({**token, "Origin": "http://evil.example"}, "Origin"),
                          ({"X-Magtwin-Token": "guessed"}, "needs the console's token")):
        status, answer = _request(url, "/api/field", "POST", field, headers)
        assert status == 403 and says in answer["error"], answer
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)  # a foreign Host (DNS rebinding)
    connection.request("POST", "/api/field", json.dumps(field), {**token, "Host": "rebound.example",
                                                                   "Content-Type": "application/json"})
    answer = connection.getresponse()
    assert answer.status == 403 and "Host" in json.loads(answer.read())["error"]
    status, _ = _request(url, "/api/park", "POST", {}, {})
    assert status == 403
    assert _request(url, "/static/../server.py")[0] == 404 and _request(url, "/static/index.html")[0] == 404
    time.sleep(1.0)
    assert np.allclose(joints(), before, atol=1e-9)  # nothing moved
    status, answer = _request(url, "/api/field", "POST", {"B_mT": [0.0, 900.0, 0.0]}, token)
    assert status == 400 and "beyond this magnet" in answer["error"]
    status, answer = _request(url, "/api/field", "POST", {"B_mT": "5"}, token)
    assert status == 400 and "three finite numbers" in answer["error"]
    time.sleep(0.3)  # the state is the watcher's, at most one period old
    state = _request(url, "/api/state")[1]
    assert {"joints_rad", "B_predicted_mT", "B_measured_mT", "moving"} <= set(state)
    assert len(state["refusals"]) == min(refused_before + 2, 12) and np.allclose(joints(), before, atol=1e-9)


def _enter_field(browser, B_mT) -> None:
    browser.evaluate("document.querySelector('input[name=mode][value=xyz]').click()")
    for axis, value in zip("xyz", B_mT):
        browser.evaluate(f"document.getElementById('b{axis}').value = '{value}'")


def _wait_for(browser, expression: str, timeout_s: float = 150.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = browser.evaluate(expression)
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"the page never had {expression}")


def _pixels(png: Path, rgb) -> int:
    from PIL import Image

    image = np.asarray(Image.open(png).convert("RGB")).astype(int)
    view = image[:, : int(0.58 * image.shape[1])]  # the 3-D view, left of the panel
    return int((np.abs(view - np.array(rgb)).max(axis=-1) < 40).sum())


@pytest.mark.slow
@pytest.mark.skipif(chromium_path() is None, reason="needs Debian's chromium (.ci/run installs it)")
@pytest.mark.xdist_group("browser")
def test_the_page_sets_and_stops_the_emulated_arm(emulated_console, tmp_path, tmp_path_factory):
    url, joints = emulated_console
    with HeadlessChromium(tmp_path, tmp_path_factory.mktemp("cr")) as browser:
        browser.call("Emulation.setDeviceMetricsOverride", width=1280, height=800, deviceScaleFactor=1, mobile=False)
        browser.open(url)
        _wait_for(browser, "magtwin.states > 30 && magtwin.youControl", 60)
        rate = browser.evaluate("magtwin.rateHz")
        assert rate >= 10, f"the page's state updates at {rate:.1f} Hz"
        width = browser.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
        assert width[0] <= width[1] == 1280  # usable at 1280x800: nothing beyond the screen's edge ...
        for button in ("#go", "#stop", "#park", "#bx", "#frame"):  # ... and the controls on it without scrolling
            box = browser.evaluate(f"JSON.stringify(document.querySelector('{button}').getBoundingClientRect())")
            assert 0 <= json.loads(box)["bottom"] <= 800 and json.loads(box)["right"] <= 1280, (button, box)

        _enter_field(browser, [0.0, 3.0, -4.0])
        browser.click("#go")
        result = _wait_for(browser, "magtwin.result || magtwin.error")
        assert isinstance(result, dict), result
        assert np.allclose(joints(), result["q_rad"], atol=2e-3)  # the arm (the emulator's own state) is there
        assert result["within_tolerance"] and result["angle_error_deg"] < 0.5
        assert "reached" in browser.evaluate("document.getElementById('result').textContent")
        time.sleep(1.0)  # a Hall reading at rest for the measured arrow
        shot = browser.screenshot(tmp_path / "console.png")
        for name, colour in (("target", (60, 220, 60)), ("predicted", (0, 160, 255)), ("measured", (255, 80, 40)),
                             ("arm", (200, 203, 207))):
            assert _pixels(shot, colour) > 150, f"the {name} is not visible in {shot}"

        _enter_field(browser, [0.0, -3.0, 4.0])  # the opposite field: a long move
        browser.click("#go")
        _wait_moving(joints)
        time.sleep(0.3)
        clicked = time.monotonic()
        browser.click("#stop")
        rest = _rest_time(joints, clicked)
        assert rest <= 1.0, f"the emulated arm came to rest {rest:.2f} s after Stop"
        said = _wait_for(browser, "magtwin.last.status === 'stopped' && document.getElementById('message').textContent", 30)
        assert "stopped" in said and "came to rest" in said
        assert "stopped" in browser.evaluate("document.getElementById('result').textContent").lower()
    print(f"console screenshot: {shot}; emulated arm at rest {rest:.3f} s after Stop; state at {rate:.1f} Hz")


@pytest.mark.slow
def test_stop_halts_the_simulated_arm_at_once():
    """The simulated arm (whose link cuts a move short) at rest within 0.2 s of POST /api/stop, answered while
    POST /api/field is still moving it; the request then ends with 409 and one line."""
    import threading

    console = start_magtwin(["console", "--robot", "sim", "--hall", "none", "--bind", "127.0.0.1:0"],
                            "magtwin console: http://")
    try:
        url = _url(console)
        token = {"X-Magtwin-Token": _token(url)}
        outcome = {}
        mover = threading.Thread(target=lambda: outcome.update(answer=_request(
            url, "/api/field", "POST", {"B_mT": [4.0, 0.0, -3.0], "frame": "sensor"}, token)))
        mover.start()

        def sim_joints():
            return _request(url, "/api/state")[1]["joints_rad"]

        _wait_moving(sim_joints)
        clicked = time.monotonic()
        status, answer = _request(url, "/api/stop", "POST", {}, token, timeout=5)
        answered = time.monotonic() - clicked
        rest = _rest_time(sim_joints, clicked)
        mover.join(60)
        assert status == 200 and answer["was_moving"] and answered < 0.5
        assert rest <= 0.2, f"the simulated arm came to rest {rest:.3f} s after Stop"
        assert outcome["answer"][0] == 409 and "stop" in outcome["answer"][1]["error"]
    finally:
        stop([console])


def test_a_link_read_one_call_at_a_time_is_never_waited_for():
    """pyniryo's kind of link (``reads_while_moving`` False): while a move holds it, ``joints_now`` answers at once
    with the last reported joints, marked stale; once the move ends, from the arm again."""
    import threading

    from bridge.links.shared import SharedLink
    from bridge.links.sim import SimRobot

    class OneCallAtATime(SimRobot):
        reads_while_moving = False

    link = SharedLink(OneCallAtATime(Setup(scene="free"), time_scale=1.0))
    start = link.joints()
    target = start + np.array([0.3, 0, 0, 0, 0, 0])
    mover = threading.Thread(target=link.move_joints, args=(target, 0.3))
    mover.start()
    time.sleep(0.2)
    asked = time.monotonic()
    q, fresh = link.joints_now()
    assert time.monotonic() - asked < 0.05 and not fresh and np.allclose(q, start)
    mover.join(30)
    q, fresh = link.joints_now()
    assert fresh and np.allclose(q, target, atol=5e-3)
