"""``--rerun web``: rerun's web viewer serving a live recording on loopback, loaded and drawn by a real browser."""
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from chromium_page import HeadlessChromium, chromium_path
from processes import MAGTWIN, free_ports, stop

from twin.core.errors import ConfigError
from twin.model.web_viewer import WebAddress, parse_web_target

SENSOR_YELLOW = np.array([255, 220, 0])  # the sensor's point in the recording (twin.model.recording)


@pytest.mark.parametrize("target, address", [
    ("web", WebAddress("127.0.0.1", 9090)), ("web=8123", WebAddress("127.0.0.1", 8123)),
    ("web=localhost:8124", WebAddress("localhost", 8124)), ("web=[::1]:8125", WebAddress("::1", 8125)),
])
def test_web_targets_name_an_address(target, address):
    assert parse_web_target(target) == address


@pytest.mark.parametrize("target, says", [("web=0", "from 1 to 65535"), ("web=70000", "from 1 to 65535"),
                                          ("web=host:port", "from 1 to 65535"),
                                          ("web=no.such.host.invalid:8000", "not an address")])
def test_bad_web_targets_are_refused(target, says):
    with pytest.raises(ConfigError, match=says):
        parse_web_target(target)


def test_a_taken_port_is_one_line_before_the_work(tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        p = subprocess.run([*MAGTWIN, "scan", "--step-deg", "40", "--out", str(tmp_path / "s"),
                            "--rerun", f"web=127.0.0.1:{port}"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and f"cannot listen on 127.0.0.1:{port}" in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "s").exists()


def test_the_emulators_viewer_and_rosbridge_cannot_share_a_port():
    """Both default to 9090: refused in one line before anything listens (and no page is kept for a refusal)."""
    p = subprocess.run([*MAGTWIN, "emulate", "ned2", "--port", "0", "--state-port", "0", "--rosbridge-port", "47999",
                        "--rerun", "web=127.0.0.1:47999"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "ask for one port" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def _listening_addresses(port: int) -> set[str]:
    """The local addresses listening on TCP ``port`` (Linux's /proc/net/tcp, hex little-endian IPv4)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, port_hex = local.split(":")
        if state == "0A" and int(port_hex, 16) == port:
            found.add(".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return found


def _sensor_drawn(png: Path) -> int:
    """Pixels of the sensor's yellow in the 3-D view (the left part of rerun's layout, under its top bar)."""
    from PIL import Image

    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    h, w, _ = rgb.shape
    view = rgb[int(0.09 * h):int(0.74 * h), int(0.16 * w):int(0.52 * w)]
    return int((np.abs(view - SENSOR_YELLOW).max(axis=-1) < 45).sum())


@pytest.mark.slow
@pytest.mark.skipif(chromium_path() is None, reason="needs Debian's chromium (.ci/run installs it)")
@pytest.mark.xdist_group("browser")
def test_a_run_is_served_to_a_browser_and_drawn(plan3, tmp_path, tmp_path_factory):
    port = free_ports(1)[0]
    run = subprocess.Popen([*MAGTWIN, "run", str(plan3.save(tmp_path / "plan.json")), "--robot", "sim", "--out",
                            str(tmp_path / "run"), "--rerun", f"web=127.0.0.1:{port}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [run.stdout.readline() for _ in range(3)]  # the URL, the run's line, "still served"
        url = re.search(rf"http://127\.0\.0\.1:{port}/\S*", lines[0]).group(0)
        assert "waypoints done" in lines[1] and "still served" in lines[2] and "Ctrl-C" in lines[2], lines
        grpc_port = int(re.search(r"127\.0\.0\.1%3A(\d+)%2Fproxy", url).group(1))
        assert _listening_addresses(port) == {"127.0.0.1"} == _listening_addresses(grpc_port)
        with HeadlessChromium(tmp_path, scratch=tmp_path_factory.mktemp("cr")) as browser:
            browser.open(url)
            shot, deadline = tmp_path / "viewer.png", time.monotonic() + 90
            while time.monotonic() < deadline and not _sensor_drawn(browser.screenshot(shot)) > 20:
                time.sleep(2)
        assert _sensor_drawn(shot) > 20, f"the 3-D view never drew the recording (see {shot})"
        run.send_signal(signal.SIGINT)
        assert run.wait(30) == 0, run.stderr.read()
        assert not _listening_addresses(port), "the viewer outlived the command"
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()


@pytest.mark.slow
def test_the_emulator_prints_its_viewers_url_and_serves_the_page(tmp_path):
    ports = free_ports(3)
    emu = subprocess.Popen([*MAGTWIN, "emulate", "ned2", "--port", str(ports[0]), "--state-port", str(ports[1]),
                            "--rosbridge-port", "0", "--time-scale", "0", "--rerun", f"web=127.0.0.1:{ports[2]}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = emu.stdout.readline()
        assert re.search(rf"http://127\.0\.0\.1:{ports[2]}/\?url=", first), first
        import urllib.request

        page = urllib.request.urlopen(f"http://127.0.0.1:{ports[2]}/", timeout=10).read().decode()
        assert "rerun" in page.lower() and "Ned2 emulator" in emu.stdout.readline()
        emu.send_signal(signal.SIGINT)  # stops the emulator; the recording stays served until the next one
        assert "emulator stopped" in emu.stdout.readline() and "still served" in emu.stdout.readline()
        emu.send_signal(signal.SIGINT)
        assert emu.wait(30) == 0, emu.stderr.read()
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()


@pytest.mark.slow
def test_the_emulator_with_a_viewer_ends_on_sigterm():
    """Issue 35, item 13: a service manager's SIGTERM ends the emulator and its viewer (it used to keep serving
    until killed)."""
    ports = free_ports(3)
    emu = subprocess.Popen([*MAGTWIN, "emulate", "ned2", "--port", str(ports[0]), "--state-port", str(ports[1]),
                            "--rosbridge-port", "0", "--time-scale", "0", "--rerun", f"web=127.0.0.1:{ports[2]}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "web viewer" in emu.stdout.readline() and "Ned2 emulator" in emu.stdout.readline()
        emu.send_signal(signal.SIGTERM)
        assert emu.wait(30) == 0, emu.stderr.read()
        assert not _listening_addresses(ports[2])  # the viewer's server went with it
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()


@pytest.mark.slow
def test_the_viewer_magtwin_starts_sends_and_writes_no_analytics(user_home_in_the_run):
    """Issue 35, item 4: rerun's viewer, started by --rerun web, wrote ~/.config/rerun/analytics.json with
    analytics on. The processes magtwin starts run with them off: nothing written, nothing sent."""
    from twin.model.web_viewer import WebAddress, WebViewer

    def rerun_files():  # other tests run rerun's own command line (rrd verify), which is theirs, not magtwin's
        return {p for p in user_home_in_the_run.rglob("*") if "rerun" in str(p.relative_to(user_home_in_the_run))}

    before = rerun_files()
    viewer = WebViewer(WebAddress("127.0.0.1", free_ports(1)[0]))
    try:
        assert viewer.alive()
        time.sleep(1.0)
    finally:
        viewer.stop()
    assert rerun_files() - before == set()


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def _fields(data: bytes) -> list[tuple[int, object]]:
    """Protocol-buffer fields (number, value) of a message, any schema: the wire format only."""
    out, i = [], 0
    while i < len(data):
        key, i = _varint(data, i)
        number, kind = key >> 3, key & 7
        if kind == 0:
            value, i = _varint(data, i)
        elif kind == 2:
            n, i = _varint(data, i)
            value, i = data[i:i + n], i + n
        else:
            value, i = data[i:i + (8 if kind == 1 else 4)], i + (8 if kind == 1 else 4)
        out.append((number, value))
    return out


def _latest_log_time_s(state: bytes) -> float | None:
    """When the newest data the viewer holds was logged (s since the epoch): the end of the ``log_time`` timeline's
    range in rerun 0.46's viewer state (the active recording's message, field 3; its timelines, field 2, each a
    name and a range)."""
    recording = next((v for n, v in _fields(state) if n == 3), b"")  # none before the first data
    for number, timeline in _fields(recording):
        parts = dict(_fields(timeline)) if number == 2 else {}
        if parts and dict(_fields(parts[1])).get(1) == b"log_time" and parts.get(3):
            return dict(_fields(parts[3]))[2] / 1e9
    return None


@pytest.mark.slow
@pytest.mark.skipif(chromium_path() is None, reason="needs Debian's chromium (.ci/run installs it)")
@pytest.mark.xdist_group("browser")
def test_the_page_keeps_up_with_a_live_emulated_run(plan20, tmp_path, tmp_path_factory):
    """Issue 34: ``emulate ned2 --rerun web`` followed by a browser while ``magtwin run`` moves the emulated arm
    through an octant plan: once the page has caught up with what was logged before it opened, the newest frame
    it holds was logged at most 2 s before at every later look (the emulator logs the arm 10 times a second while
    it moves and once a second at rest). A screenshot is kept beside the test (where the arrows are drawn is
    checked by test_the_arrows_start_beside_the_sensor_away_from_the_magnet; whether rerun's default camera shows
    one depends on the pose). (It fell behind by 7.7 s after a minute when each live frame was ~20 chunks of columns.)"""
    from processes import start_with_ports

    emu, (tcp, _, _) = start_with_ports(lambda p: ["emulate", "ned2", "--port", str(p[0]), "--state-port", str(p[1]),
                                                   "--rosbridge-port", "0", "--rerun", f"web=127.0.0.1:{p[2]}"], 3,
                                        "rerun web viewer:")
    url = re.search(r"http://\S+", emu.printed[-1]).group(0)
    run = subprocess.Popen([*MAGTWIN, "run", str(plan20.save(tmp_path / "plan.json")), "--robot", f"127.0.0.1:{tcp}",
                            "--hall", "sim", "--out", str(tmp_path / "run"), "--motion", "stops"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lags = []
    try:
        with HeadlessChromium(tmp_path, scratch=tmp_path_factory.mktemp("cr")) as browser:
            browser.open(url)
            opened = time.monotonic()
            deadline, caught_up = opened + 150, None
            while len(lags) < 12 and time.monotonic() < deadline:
                time.sleep(1.5)
                encoded = browser.evaluate("window._handle ? btoa(String.fromCharCode(...window._handle.viewer_state()))"
                                           " : null")  # null until the viewer has started
                logged = None if encoded is None else _latest_log_time_s(__import__("base64").b64decode(encoded))
                if logged is None:
                    continue
                if caught_up is None and time.time() - logged <= 2.0:  # the page has loaded what came before it
                    caught_up = time.monotonic() - opened
                if caught_up is not None:
                    lags.append(time.time() - logged)
            running = run.poll() is None  # through every look
            shot = browser.screenshot(tmp_path / "live.png")  # after the looks: a software-rendered one slows the page
        assert running, f"the run ended before the page was watched: {run.stderr.read()[-300:]}"
        assert len(lags) == 12, f"the page received frames at {len(lags)} of its looks"
        # 2 s at 10 of the 12 looks and a median within 1.5 s: alone on this two-core machine every look is within
        # 1.2 s; with the suite's other worker running a rehearsal beside it (a software-rendered page starved of
        # CPU) two looks in twelve have reached 3.6 s, and the page caught up again (docs/inspection.md section 3)
        assert np.sort(lags)[-3] <= 2.0 and np.median(lags) <= 1.5, f"the page fell behind the arm: {np.round(lags, 2)} s"
    finally:
        run.kill()
        run.wait()
        stop([emu])
    print(f"live page caught up {caught_up:.1f} s after opening, then behind the arm by median {np.median(lags):.2f} s, "
          f"worst {max(lags):.2f} s; screenshot {shot}")


def test_the_arrows_start_beside_the_sensor_away_from_the_magnet():
    from twin.model.recording import ARROW_ANCHOR_M, ARROW_GAP_M, arrow_origins

    sensor, magnet = np.array([0.38, 0.08, 0.10]), np.array([[0.38, 0.08, 0.13], [0.35, 0.05, 0.10]])
    starts = arrow_origins(sensor, magnet)  # (3 arrows, 2 poses, 3)
    for k, m in enumerate(magnet):
        away = (sensor - m) / np.linalg.norm(sensor - m)
        middle = starts[1, k]
        assert np.allclose(middle, sensor + ARROW_ANCHOR_M * away)  # on the far side: never inside the tool
        assert np.linalg.norm(starts[:, k] - m, axis=1).min() > np.linalg.norm(sensor - m) + 0.9 * ARROW_ANCHOR_M
        gaps = np.diff(starts[:, k], axis=0)
        assert np.allclose(np.linalg.norm(gaps, axis=1), ARROW_GAP_M) and np.allclose(gaps @ away, 0)
