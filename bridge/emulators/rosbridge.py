"""The rosbridge subset pyniryo2 needs, on loopback (WebSocket, rosbridge v2 JSON), backed by a sim robot.

What it serves (docs/bridge.md section 3): ``/rosapi/get_param`` (hardware version), the topics
``/joint_states``, ``/niryo_robot/robot_state``, ``/niryo_robot_hardware_interface/hardware_status``,
``/niryo_robot/learning_mode/state``, ``/niryo_robot/max_velocity_scaling_factor`` (published to subscribers at
``rate_hz``), the services calibrate_motors, learning_mode/activate, set_max_velocity_scaling_factor and
stop_command, and the RobotMove action over topics: a goal on ``<ns>/goal`` is executed on the sim robot, then
``<ns>/result`` is published and the goal listed as SUCCEEDED (3) in ``<ns>/status``, which is published
periodically for every action namespace subscribed (roslibpy's ActionClient waits for it). Topic names are
echoed exactly as subscribed (pyniryo2's trailing slash makes ``robot_action//goal``).
Runs its own asyncio loop in a thread (roslibpy's twisted reactor lives in the client process or thread).
"""
from __future__ import annotations

import asyncio
import json
import threading
import time

import numpy as np

ACTION_NS = "/niryo_robot_arm_commander/robot_action/"


class RosbridgeEmulator:
    def __init__(self, sim, host: str = "127.0.0.1", port: int = 9090, rate_hz: float = 20.0):
        self.sim, self.host, self.port, self.rate_hz = sim, host, port, rate_hz
        self.velocity_percent = 100
        self.refused_messages = 0
        self.moves: list[list[float]] = []
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="rosbridge-emulator")
        self._goals: dict[str, int] = {}  # goal id -> status

    def start(self) -> "RosbridgeEmulator":
        self._thread.start()
        if not self._ready.wait(10):
            raise RuntimeError("rosbridge emulator did not start")
        return self

    def stop(self) -> None:
        self._loop.call_soon_threadsafe(self._stop_event.set)
        self._thread.join(timeout=5)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._main())

    async def _main(self) -> None:
        import websockets

        self._stop_event = asyncio.Event()
        async with websockets.serve(self._client, self.host, self.port) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stop_event.wait()

    # --- per client ------------------------------------------------------------------------------------------
    async def _client(self, ws) -> None:
        subscribed: dict[str, str] = {}
        sender = asyncio.create_task(self._publisher(ws, subscribed))
        try:
            async for raw in ws:
                try:
                    await self._message(ws, raw, subscribed)
                except (ValueError, TypeError, KeyError, AttributeError):
                    self.refused_messages += 1  # a malformed message is dropped; the session goes on
        except Exception:  # noqa: BLE001 - a client that goes away ends its session only
            pass
        finally:
            sender.cancel()

    async def _message(self, ws, raw, subscribed) -> None:
        msg = json.loads(raw)
        if not isinstance(msg, dict):
            raise ValueError("not an object")
        op = msg.get("op")
        if op == "subscribe":
            subscribed[str(msg["topic"])] = str(msg.get("type", ""))
        elif op == "unsubscribe":
            subscribed.pop(msg["topic"], None)
        elif op == "call_service":
            args = msg.get("args", {})
            values, ok = await asyncio.get_running_loop().run_in_executor(
                None, self._service, str(msg["service"]), args if isinstance(args, dict) else {})
            await ws.send(json.dumps({"op": "service_response", "id": msg.get("id"), "service": msg["service"],
                                      "values": values, "result": ok}))
        elif op == "publish" and str(msg["topic"]).endswith("/goal"):
            goal = msg["msg"]
            if not (isinstance(goal, dict) and isinstance(goal.get("goal_id"), dict) and "id" in goal["goal_id"]
                    and isinstance(goal.get("goal"), dict) and isinstance(goal["goal"].get("cmd"), dict)):
                raise ValueError("a RobotMove goal needs goal_id.id and goal.cmd")
            asyncio.create_task(self._goal(ws, msg["topic"][: -len("/goal")], goal, subscribed))

    async def _publisher(self, ws, subscribed) -> None:
        period = 1 / self.rate_hz
        while True:
            for topic in list(subscribed):
                msg = self._topic(topic)
                if msg is not None:
                    await ws.send(json.dumps({"op": "publish", "topic": topic, "msg": msg}))
            await asyncio.sleep(period)

    def _topic(self, topic: str):
        q = self.sim.joints().tolist()
        if topic == "/joint_states":
            return {"header": {}, "name": [f"joint_{i}" for i in range(1, 7)], "position": q,
                    "velocity": [0.0] * 6, "effort": [0.0] * 6}
        if topic == "/niryo_robot/learning_mode/state":
            return {"data": self.sim.learning_mode()}
        if topic == "/niryo_robot/max_velocity_scaling_factor":
            return {"data": int(self.velocity_percent)}
        if topic == "/niryo_robot_hardware_interface/hardware_status":
            return {"rpi_temperature": 45.0, "hardware_version": "ned2", "connection_up": True, "error_message": "",
                    "calibration_needed": not self.sim.calibrated, "calibration_in_progress": False,
                    "motor_names": [f"joint_{i}" for i in range(1, 7)], "motor_types": ["Stepper"] * 3 + ["DXL"] * 3,
                    "temperatures": [30] * 6, "voltages": [12.0] * 6, "hardware_errors": [0] * 6,
                    "hardware_errors_message": [""] * 6}
        if topic == "/niryo_robot/robot_state":
            zero3 = {"x": 0.0, "y": 0.0, "z": 0.0}
            return {"position": zero3, "rpy": {"roll": 0.0, "pitch": 0.0, "yaw": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    "twist": {"linear": zero3, "angular": zero3}, "tcp_speed": 0.0}
        if topic.endswith("/status"):
            return {"header": {"stamp": {"secs": int(time.time()), "nsecs": 0}},
                    "status_list": [{"goal_id": {"stamp": {"secs": 0, "nsecs": 0}, "id": gid}, "status": st, "text": ""}
                                    for gid, st in list(self._goals.items())[-20:]]}
        return None

    def _service(self, name: str, args: dict):
        if name == "/rosapi/get_param":
            return {"value": json.dumps("ned2") if args.get("name") == "/niryo_robot/hardware_version" else "null"}, True
        if name == "/niryo_robot/joints_interface/calibrate_motors":
            self.sim.calibrate()
            return {"status": 1, "message": "Calibration done"}, True
        if name == "/niryo_robot/learning_mode/activate":
            self.sim.set_learning_mode(args.get("value") is True)
            return {"status": 1, "message": "ok"}, True
        if name == "/niryo_robot_arm_commander/set_max_velocity_scaling_factor":
            value = args.get("value", 100)
            if not isinstance(value, int) or isinstance(value, bool):
                return {"status": -1, "message": f"velocity factor must be a whole number, got {value!r:.40}"}, True
            if not 0 < value <= 100:
                return {"status": -1, "message": f"velocity factor must be in 1..100, got {value}"}, True
            self.velocity_percent = value
            return {"status": 1, "message": "ok"}, True
        if name == "/niryo_robot_arm_commander/stop_command":
            self.sim.stop()
            return {"status": 1, "message": "stopped"}, True
        return {}, False

    async def _goal(self, ws, ns: str, goal: dict, subscribed) -> None:
        gid = goal["goal_id"]["id"]
        self._goals[gid] = 1  # ACTIVE
        cmd = goal["goal"]["cmd"]
        status, message = 1, "Command has been successfully processed"
        try:
            q = [float(v) for v in cmd["joints"]]
            if len(q) != 6 or not all(np.isfinite(q)):
                raise ValueError(f"joints must be 6 finite numbers, got {cmd['joints']!r:.80}")
            self.moves.append(q)
            await asyncio.get_running_loop().run_in_executor(
                None, self.sim.move_joints, np.array(q), self.velocity_percent / 100)
        except Exception as err:  # noqa: BLE001 - reported in the action result as the arm commander does
            status, message = -1, str(err)
        self._goals[gid] = 3 if status == 1 else 4  # SUCCEEDED / ABORTED
        result = {"header": {}, "status": {"goal_id": goal["goal_id"], "status": self._goals[gid], "text": message},
                  "result": {"status": status, "message": message}}
        topic = ns + "/result"
        if topic in subscribed:
            await ws.send(json.dumps({"op": "publish", "topic": topic, "msg": result}))
