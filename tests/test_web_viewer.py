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
from processes import MAGTWIN, free_ports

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
