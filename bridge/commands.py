"""The bridge commands of the ``magtwin`` CLI: emulate ned2|hall, run, teach, runlog csv|summary."""
from __future__ import annotations

import json
import signal
import sys
import threading
from pathlib import Path

import numpy as np

from twin.errors import ConfigError


def add_commands(sub, common, parser_class) -> None:
    emulate = sub.add_parser("emulate", help="emulated hardware on loopback").add_subparsers(
        dest="emulate_command", required=True, parser_class=parser_class)
    p = emulate.add_parser("ned2", parents=[common], help="a virtual Ned2 serving the pyniryo TCP protocol")
    p.add_argument("--port", type=int, default=40001)
    p.add_argument("--state-port", type=int, default=40011, help="read-only joint state for the Hall emulator")
    p.add_argument("--rosbridge-port", type=int, default=9090, help="rosbridge for pyniryo2 (0: none)")
    p.add_argument("--time-scale", type=float, default=1.0, help="1 = real time, 0 = as fast as possible")
    p.set_defaults(func=cmd_emulate_ned2)
    p = emulate.add_parser("hall", parents=[common], help="a virtual 2GO kit on a pseudo-terminal")
    p.add_argument("--robot-state", default="127.0.0.1:40011", metavar="HOST:PORT",
                   help="the Ned2 emulator's state port, for the arm's pose")
    p.add_argument("--link", metavar="PATH", help="also make PATH a symlink to the device")
    p.set_defaults(func=cmd_emulate_hall)

    p = sub.add_parser("run", parents=[common], help="run a plan on the sim, an emulated or the real arm")
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("--robot", default="sim", help="sim, or HOST[:PORT] of a Ned2 (or its emulator)")
    p.add_argument("--client", choices=["pyniryo", "pyniryo2"], default="pyniryo")
    p.add_argument("--hall", default="sim", help="sim, or the serial device of the Hall sensor")
    p.add_argument("--out", required=True, metavar="RUN_DIR")
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR")
    p.add_argument("--speed", type=float, default=0.3, help="fraction of the maximum joint velocity (<= 0.5)")
    p.add_argument("--rerun", metavar="TARGET", help="live recording: out.rrd, spawn or connect[=ADDR]")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("teach", parents=[common], help="hand-guided teaching in learning mode")
    p.add_argument("--robot", default="127.0.0.1:40001", help="HOST[:PORT]")
    p.add_argument("--client", choices=["pyniryo", "pyniryo2"], default="pyniryo")
    p.add_argument("--hall", default="sim")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--rerun", metavar="TARGET", help="live recording: out.rrd, spawn or connect[=ADDR]")
    p.set_defaults(func=cmd_teach)

    runlog = sub.add_parser("runlog", help="run-log tools").add_subparsers(dest="runlog_command", required=True,
                                                                         parser_class=parser_class)
    p = runlog.add_parser("csv", help="a run log as the calibration fit's CSV")
    p.add_argument("run_dir")
    p.add_argument("--out", required=True, metavar="DATA.csv")
    p.set_defaults(func=cmd_runlog_csv)
    p = runlog.add_parser("summary", help="measured vs predicted field of a run")
    p.add_argument("run_dir")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_runlog_summary)


def _host_port(spec: str, default_port: int) -> tuple[str, int]:
    host, _, port = spec.partition(":")
    try:
        return host, int(port) if port else default_port
    except ValueError:
        raise ConfigError(f"{spec!r} is not HOST[:PORT]") from None


def open_robot(spec: str, client: str, setup):
    if spec == "sim":
        from bridge.sim_robot import SimRobot

        return SimRobot(setup)
    if client == "pyniryo2":
        from bridge.pyniryo2_link import PyNiryo2Link

        host, port = _host_port(spec, 9090)
        return PyNiryo2Link(host, port)
    from bridge.pyniryo_link import PyNiryoLink

    host, port = _host_port(spec, 40001)
    return PyNiryoLink(host, port)


def open_hall(spec: str, twin, robot):
    if spec == "sim":
        from bridge.hall import SimHall

        return SimHall(twin, robot)
    from bridge.hall import SerialHall

    if not Path(spec).exists():
        raise ConfigError(f"Hall device {spec} does not exist (give sim or a serial device, e.g. /dev/ttyACM0)")
    return SerialHall(spec)


def _wait_for_ctrl_c(message: str) -> None:
    print(message, flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass


def cmd_emulate_ned2(args) -> int:
    from magtwin.cli import setup_from_args

    from bridge.emulator_ned2 import Ned2Emulator

    emu = Ned2Emulator(setup_from_args(args), port=args.port, state_port=args.state_port, time_scale=args.time_scale)
    try:
        emu.start()
    except OSError as err:
        raise ConfigError(f"cannot listen on 127.0.0.1:{args.port} or :{args.state_port} ({err.strerror}): "
                          f"choose free ports with --port and --state-port") from None
    rosbridge = None
    if args.rosbridge_port:
        from bridge.emulator_rosbridge import RosbridgeEmulator

        try:
            rosbridge = RosbridgeEmulator(emu.sim, port=args.rosbridge_port).start()
        except (OSError, RuntimeError) as err:
            emu.stop()
            raise ConfigError(f"cannot serve rosbridge on 127.0.0.1:{args.rosbridge_port} ({err}): choose a free "
                              f"--rosbridge-port (0 for none)") from None
    try:
        _wait_for_ctrl_c(f"Ned2 emulator: pyniryo TCP on 127.0.0.1:{emu.port}, "
                         + (f"rosbridge (pyniryo2) on 127.0.0.1:{rosbridge.port}, " if rosbridge else "")
                         + f"joint state on 127.0.0.1:{emu.state_port} (Ctrl-C to stop)")
    finally:
        if rosbridge:
            rosbridge.stop()
        emu.stop()
    print("Ned2 emulator stopped", flush=True)
    return 0


def cmd_emulate_hall(args) -> int:
    from magtwin.cli import setup_from_args

    from bridge.emulator_hall import HallEmulator
    from bridge.emulator_ned2 import read_state
    from twin.twin import Twin

    host, port = _host_port(args.robot_state, 40011)
    emu = HallEmulator(Twin(setup_from_args(args)), lambda: read_state(host, port)["joints"], link=args.link).start()
    try:
        _wait_for_ctrl_c(f"Hall emulator: 2GO kit on {emu.device}" + (f" ({args.link})" if args.link else "")
                         + f", field for the arm at {host}:{port} (Ctrl-C to stop)")
    finally:
        emu.stop()
    return 0


def cmd_run(args) -> int:
    from magtwin.cli import setup_from_args

    from bridge.run import execute_plan
    from twin.plans import load_plan
    from twin.twin import Twin

    plan = load_plan(args.plan)
    twin = Twin(setup_from_args(args))
    from twin.plans import check_setup, setup_fingerprint

    check_setup(plan, setup_fingerprint(twin))
    robot = open_robot(args.robot, args.client, twin.setup)
    robot.connect()
    recorder = _recorder(args, twin)
    on_state = (lambda q: recorder.log_frame(twin, q, B_pred_T=twin.state(q).B_sensor)) if recorder else None
    try:
        hall = open_hall(args.hall, twin, robot)
        result = execute_plan(plan, twin, robot, hall, args.out, resume=args.resume, speed=args.speed,
                              on_state=on_state)
    finally:
        robot.close()
        if recorder:
            recorder.close()
    if result.stopped:
        print(f"magtwin run: stopped safely after {result.completed} of {result.total} waypoints: {result.stopped}; "
              f"log {result.log} (continue with --resume)", file=sys.stderr)
        return 3
    print(f"{result.completed} of {result.total} waypoints done; log {result.log}")
    return 0


def _recorder(args, twin):
    if not getattr(args, "rerun", None):
        return None
    from twin.recording import Recorder

    rec = Recorder(args.rerun)
    rec.log_model(twin)
    return rec


def cmd_teach(args) -> int:
    from magtwin.cli import setup_from_args

    from bridge.teach import TeachSession
    from twin.twin import Twin

    twin = Twin(setup_from_args(args))
    robot = open_robot(args.robot, args.client, twin.setup)
    robot.connect()
    session = TeachSession(twin, robot, open_hall(args.hall, twin, robot))
    recorder = _recorder(args, twin)
    session.start()
    print("learning mode on: guide the arm by hand. Enter = record this pose, q + Enter = finish.", flush=True)
    try:
        for line in sys.stdin:
            if line.strip().lower() == "q":
                break
            rec = session.record()
            state = session.poll()
            if recorder:
                recorder.log_frame(twin, rec["q"], B_pred_T=rec["B_pred_T"], B_meas_T=rec["B_meas_T"])
            print(f"recorded {rec['label']}: B meas {np.round(rec['B_meas_T'] * 1e3, 3).tolist()} mT, pred "
                  f"{np.round(rec['B_pred_T'] * 1e3, 3).tolist()} mT" + (f"; warning: {state['warning']}"
                                                                          if state["warning"] else ""), flush=True)
        plan, data = session.finish(args.out)
    finally:
        robot.close()
        if recorder:
            recorder.close()
    print(f"{len(session.records)} poses: plan {plan}, data {data}")
    return 0


def _waypoint_records(run_dir):
    from bridge.run import LOG_NAME
    from bridge.runlog import read_records

    path = Path(run_dir) / LOG_NAME
    if not path.exists():
        raise ConfigError(f"{path} does not exist")
    return [r for r in read_records(path) if r.get("type") == "waypoint"]


def cmd_runlog_csv(args) -> int:
    from twin.io import write_csv

    recs = _waypoint_records(args.run_dir)
    rows = [[*r["q_meas"], *r["B_meas_mT"]] for r in recs]
    write_csv(args.out, [*(f"q{i}" for i in range(1, 7)), "bx_mT", "by_mT", "bz_mT"], rows)
    print(f"{len(rows)} waypoints written to {args.out}")
    return 0


def run_summary(recs) -> dict:
    if not recs:
        return {"n_waypoints": 0}
    meas = np.array([r["B_meas_mT"] for r in recs])
    pred = np.array([r["B_pred_mT"] for r in recs])
    diff = np.linalg.norm(meas - pred, axis=1)
    from twin.rotations import angle_between

    ang = np.degrees(angle_between(meas, pred))
    return {"n_waypoints": len(recs), "field_error_mT": {"mean": float(diff.mean()), "max": float(diff.max())},
            "angle_error_deg": {"mean": float(ang.mean()), "max": float(ang.max())},
            "tracking_error_rad_max": float(max(r["tracking_error_rad"] for r in recs))}


def cmd_runlog_summary(args) -> int:
    s = run_summary(_waypoint_records(args.run_dir))
    if args.json:
        print(json.dumps(s, indent=2))
    elif s["n_waypoints"]:
        print(f"{s['n_waypoints']} waypoints: |B_meas - B_pred| mean {s['field_error_mT']['mean']:.3f} / max "
              f"{s['field_error_mT']['max']:.3f} mT, angle mean {s['angle_error_deg']['mean']:.2f} deg")
    else:
        print("no waypoint in the log")
    return 0
