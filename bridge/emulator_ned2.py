"""A virtual Ned2 on loopback: the pyniryo TCP protocol (port 40001 by default), backed by the sim robot.

Protocol (niryo-protocols.md section 2): each message is a 2-byte little-endian length and UTF-8 JSON;
requests ``{"command": NAME, "param_list": [...]}``; replies ``{"status": "OK", "command": NAME,
"list_ret_param": [...], "payload_size": 0}`` or KO with ``command`` and ``message``. Booleans go out as the
strings "True"/"False", as the real server sends them. One client at a time; moves block until done, taking
the time the real arm takes (``time_scale`` 1).

Emulator-only commands (not Niryo's), for tests and for hand-guiding from the emulator side:
``EMULATOR_SET_JOINTS [q1..q6]`` (learning mode only), ``EMULATOR_RAISE_COLLISION``, ``EMULATOR_STALL [s]``
(the next MOVE never finishes within s seconds). A second, read-only "state" port answers one JSON line of
joints per connection (the Hall emulator's view of the arm).
"""
from __future__ import annotations

import json
import socket
import struct
import threading
import time

import numpy as np

from bridge.sim_robot import SimRobot


def send_message(sock: socket.socket, obj: dict) -> None:
    data = json.dumps(obj).encode()
    sock.sendall(struct.pack("<H", len(data)) + data)


def recv_message(sock: socket.socket) -> dict | None:
    head = _recv_exact(sock, 2)
    if head is None:
        return None
    (n,) = struct.unpack("<H", head)
    body = _recv_exact(sock, n)
    return None if body is None else json.loads(body)


def _recv_exact(sock, n):
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def _truthy(param) -> bool:
    return str(param).strip().upper() == "TRUE"


class Ned2Emulator:
    def __init__(self, setup=None, host: str = "127.0.0.1", port: int = 40001, state_port: int | None = None,
                 time_scale: float = 1.0):
        self.sim = SimRobot(setup, time_scale=time_scale)
        self.host, self.port, self.state_port = host, port, state_port
        self.velocity_percent = 100
        self.moves: list[list[float]] = []  # every MOVE received, for the tests of the safety gate
        self.commands: list[str] = []
        self._stall_s = 0.0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # --- server ------------------------------------------------------------------------------------------
    def start(self) -> "Ned2Emulator":
        self._server = socket.create_server((self.host, self.port), reuse_port=False)
        self.port = self._server.getsockname()[1]
        self._server.settimeout(0.2)
        self._threads.append(threading.Thread(target=self._serve, daemon=True, name="ned2-emulator"))
        if self.state_port is not None:
            self._state_server = socket.create_server((self.host, self.state_port))
            self.state_port = self._state_server.getsockname()[1]
            self._state_server.settimeout(0.2)
            self._threads.append(threading.Thread(target=self._serve_state, daemon=True, name="ned2-state"))
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.sim.stop()
        for t in self._threads:
            t.join(timeout=2)
        self._server.close()
        if self.state_port is not None:
            self._state_server.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._server.accept()
            except (socket.timeout, OSError):
                continue
            with conn:  # one client at a time, like the real server
                conn.settimeout(0.5)
                while not self._stop.is_set():
                    try:
                        msg = recv_message(conn)
                    except socket.timeout:
                        continue
                    except (ConnectionError, OSError, json.JSONDecodeError):
                        break
                    if msg is None:
                        break
                    reply = self._handle(msg)
                    try:
                        send_message(conn, reply)
                    except OSError:
                        break

    def _serve_state(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._state_server.accept()
            except (socket.timeout, OSError):
                continue
            with conn:
                state = {"joints": self.sim.joints().tolist(), "learning_mode": self.sim.learning_mode()}
                conn.sendall((json.dumps(state) + "\n").encode())

    # --- commands ----------------------------------------------------------------------------------------
    def _handle(self, msg: dict) -> dict:
        name = msg.get("command", "")
        params = msg.get("param_list", [])
        self.commands.append(name)
        try:
            handler = getattr(self, f"_cmd_{name.lower()}", None)
            if handler is None:
                return {"command": "", "status": "KO", "message": f"Unknown command: {name}", "list_ret_param": [],
                        "payload_size": 0}
            ret = handler(*params)
            return {"status": "OK", "command": name, "list_ret_param": ret, "payload_size": 0}
        except Exception as err:  # noqa: BLE001 - reported to the client as the real server does
            return {"command": name, "status": "KO", "message": str(err), "list_ret_param": [], "payload_size": 0}

    def _cmd_handshake(self, *_):
        return [{}]

    def _cmd_calibrate(self, *_):
        self.sim.calibrate()
        return []

    def _cmd_get_learning_mode(self):
        return [str(self.sim.learning_mode())]

    def _cmd_set_learning_mode(self, enabled):
        self.sim.set_learning_mode(_truthy(enabled))
        return [[1, "Learning mode set"]]

    def _cmd_set_arm_max_velocity(self, percent):
        if not 0 < float(percent) <= 100:
            raise ValueError(f"velocity percentage must be in (0, 100], got {percent}")
        self.velocity_percent = float(percent)
        return []

    def _cmd_get_joints(self):
        return self.sim.joints().tolist()

    def _cmd_move(self, position, linear="FALSE"):
        if position.get("obj_type") != "JOINTS":
            raise ValueError("this emulator moves in joints only")
        return self._move([position[f"joint_{i}"] for i in range(6)])

    def _cmd_move_joints(self, *q):
        return self._move(list(q))

    def _move(self, q):
        q = [float(v) for v in q]
        self.moves.append(q)
        if self._stall_s:
            stall, self._stall_s = self._stall_s, 0.0
            time.sleep(stall)
        self.sim.move_joints(np.array(q), self.velocity_percent / 100)
        return []

    def _cmd_get_collision_detected(self):
        return [str(self.sim.collision_detected())]

    def _cmd_clear_collision_detected(self):
        self.sim.clear_collision()
        return []

    def _cmd_get_hardware_status(self):
        return [45.0, "ned2", True, "", not self.sim.calibrated, False, [f"joint_{i}" for i in range(1, 7)],
                ["Stepper"] * 3 + ["DXL"] * 3, [30.0] * 6, [12.0] * 6, [0] * 6]

    def _cmd_emulator_set_joints(self, *q):
        self.sim.set_joints_by_hand(np.array([float(v) for v in q]))
        return []

    def _cmd_emulator_raise_collision(self):
        self.sim.raise_collision()
        return []

    def _cmd_emulator_stall(self, seconds):
        self._stall_s = float(seconds)
        return []


def emulator_command(host: str, port: int, command: str, *params):
    """Send one command to an emulator (its own tiny client, for the emulator-only commands)."""
    with socket.create_connection((host, port), timeout=5) as s:
        send_message(s, {"command": command, "param_list": list(params)})
        reply = recv_message(s)
    if reply is None or reply.get("status") != "OK":
        raise RuntimeError(f"{command}: {reply}")
    return reply["list_ret_param"]


def read_state(host: str, port: int) -> dict:
    with socket.create_connection((host, port), timeout=2) as s:
        return json.loads(s.makefile().readline())
