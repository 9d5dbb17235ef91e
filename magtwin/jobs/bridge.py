"""The bridge's commands as functions: the emulators, run, teach, and the run-log tools."""
from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import numpy as np

from bridge.connect import connect_hall, connect_robot, host_port
from bridge.emulators.hall import HallEmulator, check_link_path
from bridge.emulators.ned2 import Ned2Emulator, read_state
from bridge.runs.log import HALL_CSV_HEADER, is_hall_csv, run_summary, waypoint_records
from bridge.runs.run import Tolerances, execute_plan, prepare_run
from bridge.runs.teach import TeachSession
from bridge.safety import SafetyGate
from magtwin.jobs import JobResult
from twin.core.errors import ConfigError, MagtwinError
from twin.core.io import OutputFolder, check_replaceable, write_csv
from twin.core.progress import Progress
from twin.model.arms import Arms
from twin.model.recording import Recorder
from twin.model.twin import Twin
from twin.model.web_viewer import is_web_target, parse_web_target
from twin.planning.arms_plans import ArmsPlan, is_arms_plan
from twin.planning.plans import Plan


def wait_for_stop(message: str) -> int:
    """Print ``message`` and block until Ctrl-C or SIGTERM (SIGINT is handled here, so an emulator started
    from a script in the background, where SIGINT arrives ignored, still stops on it); the signal that came."""
    stop, came = threading.Event(), {"signal": signal.SIGINT}
    previous = {sig: signal.signal(sig, lambda number, _frame: (came.update(signal=number), stop.set()))
                for sig in (signal.SIGTERM, signal.SIGINT)}  # before the message: a signal sent on reading it counts
    print(message, flush=True)
    try:
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        for sig, handler in previous.items():  # what comes next (a viewer kept serving) handles its own
            signal.signal(sig, handler)
    return came["signal"]


def emulate_ned2(setup, *, port=40001, state_port=40011, rosbridge_port=9090, time_scale=1.0,
                 rerun=None, fault_injection=False, arm=None) -> JobResult:
    """A virtual Ned2 on loopback (pyniryo TCP, rosbridge for pyniryo2, a joint-state port), until Ctrl-C;
    ``rerun``: the emulated arm recorded live (``--rerun web`` serves it to browsers); ``fault_injection``: the
    test commands that stall a move or raise a collision are answered (off: refused); ``arm``: which arm of a
    setup of several it is (by name; default the first)."""
    setup = arm_setup(setup, arm)
    if not (np.isfinite(time_scale) and 0 <= time_scale <= 100):
        raise ConfigError(f"--time-scale must be between 0 (as fast as possible) and 100, got {time_scale:g}")
    _check_ports_free({"--port": port, "--state-port": state_port, "--rosbridge-port": rosbridge_port})
    if rerun and is_web_target(rerun) and rosbridge_port and parse_web_target(rerun).port == rosbridge_port:
        raise ConfigError(f"--rerun {rerun} and --rosbridge-port {rosbridge_port} ask for one port (both default to "
                          f"9090): give the viewer another, e.g. --rerun web=127.0.0.1:9091")
    twin = Twin(setup)
    recorder = _recorder(rerun, twin)  # before anything listens: a bad target is refused first
    emu = Ned2Emulator(setup, port=port, state_port=state_port, time_scale=time_scale,
                       fault_injection=fault_injection)
    try:
        emu.start()
    except OSError as err:
        raise ConfigError(f"cannot listen on 127.0.0.1:{port} or :{state_port} ({err.strerror}): choose free ports "
                          f"with --port and --state-port") from None
    rosbridge = None
    if rosbridge_port:
        from bridge.emulators.rosbridge import RosbridgeEmulator

        try:
            rosbridge = RosbridgeEmulator(emu.sim, port=rosbridge_port).start()
        except (OSError, RuntimeError) as err:
            emu.stop()
            raise ConfigError(f"cannot serve rosbridge on 127.0.0.1:{rosbridge_port} ({err}): choose a free "
                              f"--rosbridge-port (0 for none)") from None
    watching = recorder.watch(twin, emu.sim.joints) if recorder else None
    came = signal.SIGTERM  # an error ends the viewer as well
    try:
        came = wait_for_stop(f"Ned2 emulator: pyniryo TCP on 127.0.0.1:{emu.port}, "
                             + (f"rosbridge (pyniryo2) on 127.0.0.1:{rosbridge.port}, " if rosbridge else "")
                             + f"joint state on 127.0.0.1:{emu.state_port} (Ctrl-C to stop)")
    finally:
        if watching:
            watching.set()
            recorder.close()
        if came == signal.SIGTERM:  # a service manager's stop ends everything; Ctrl-C leaves the page to look at
            from twin.model.web_viewer import stop_all

            stop_all()
        if rosbridge:
            rosbridge.stop()
        emu.stop()
    return JobResult({"stopped": True}, "Ned2 emulator stopped")


def _check_ports_free(ports: dict) -> None:
    """ConfigError in one line naming the first option whose loopback port is taken (0: none or any), before
    any server starts: a server thread that fails to bind prints its own traceback."""
    import socket

    for option, port in ports.items():
        if not port:
            continue
        with socket.socket() as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the servers themselves bind
            try:
                probe.bind(("127.0.0.1", port))
            except OSError as err:
                raise ConfigError(f"cannot listen on 127.0.0.1:{port} ({err.strerror}): choose a free {option}"
                                  + (" (0 for none)" if option == "--rosbridge-port" else "")) from None


def arm_setup(setup, arm: str | None):
    """The one-arm setup of arm ``arm`` (by name) of a setup of several; the setup itself for one arm."""
    if arm is None:
        return setup.arm_setups()[0]
    if arm not in setup.arm_names or not setup.arms:
        raise ConfigError(f"--arm {arm!r}: the setup's arms are {', '.join(setup.arm_names)}")
    return setup.arm_setups()[setup.arm_names.index(arm)]


def emulate_hall(setup, *, robot_state="127.0.0.1:40011", link=None) -> JobResult:
    """A virtual 2GO kit on a pseudo-terminal, streaming the twin's field for the emulated arm, until Ctrl-C;
    ``robot_state`` one state port (HOST:PORT) per arm of the setup, in its order (a list, or one string), the
    field then the sum of every arm's magnet."""
    states = [robot_state] if isinstance(robot_state, str) else list(robot_state)
    ports = [host_port(s, 40011) for s in states]
    if link:
        check_link_path(link)
    if len(ports) != len(setup.arm_names):
        raise ConfigError(f"--robot-state: one per arm of the setup ({', '.join(setup.arm_names)}), got {len(ports)}")
    if len(ports) == 1:
        twin, field_of = Twin(setup.arm_setups()[0]), None
    else:
        arms = Arms(setup)
        twin, field_of = arms.twins[0], arms.field_sensor
    source = (lambda: read_state(*ports[0])["joints"]) if len(ports) == 1 else \
        (lambda: [read_state(h, p)["joints"] for h, p in ports])
    emu = HallEmulator(twin, source, link=link, field_of=field_of).start()
    try:
        wait_for_stop(f"Hall emulator: 2GO kit on {emu.device}" + (f" ({link})" if link else "")
                      + f", field for the arm{'s' if len(ports) > 1 else ''} at "
                      + ", ".join(f"{h}:{p}" for h, p in ports) + " (Ctrl-C to stop)")
    finally:
        emu.stop()
    return JobResult({"stopped": True}, "Hall emulator stopped")


def run(setup, plan_file, *, robot="sim", client="pyniryo", hall="sim", out, resume=False, speed=0.3,
        rerun=None, refine=False, motion="stops") -> JobResult:
    """A plan on the sim, an emulated or the real arm; exit status 3 when it stopped safely before the end.
    ``refine``: each waypoint with a field target finished in closed loop from the Hall reading; ``motion``:
    "smooth" for one time-optimal motion per segment where the arm executes trajectories."""
    robots = [robot] if isinstance(robot, str) else list(robot or ["sim"])
    if is_arms_plan(plan_file):
        return _run_arms(setup, plan_file, robots, client=client, hall=hall, out=out, resume=resume, speed=speed)
    if len(robots) != 1:
        raise ConfigError(f"this plan moves one arm: give one --robot, got {len(robots)}")
    robot = robots[0]
    plan = Plan.load(plan_file)
    twin = Twin(plan_setup(setup, plan))
    gate = SafetyGate(twin)
    prepared = _prepared(plan, twin, Path(out), resume, speed, gate)  # refused before anything connects or moves
    recorder = _recorder(rerun, twin)  # a viewer that cannot start is refused before anything connects
    robot_link = connect_robot(robot, client, twin.setup)
    bar = Progress("run: waypoints", plan.n_targets)

    def on_waypoint(record, total):
        if recorder:
            recorder.log_waypoint(twin, record, total)
        bar(record["index"], total - 1)

    try:
        sensor = connect_hall(hall, twin, robot_link)
        if refine and sensor is None:
            raise ConfigError("--refine corrects each pose from the Hall reading: give a Hall sensor (--hall)")
        result = execute_plan(plan, twin, robot_link, sensor, out, resume=resume, speed=speed, gate=gate,
                              on_waypoint=on_waypoint, tolerances=Tolerances(refine=refine, motion=motion), prepared=prepared)
    finally:
        bar.bar.close()
        robot_link.close()
        if recorder:
            recorder.close()
    bar.done(f"{result.completed} of {result.total}")
    summary = {"completed": result.completed, "total": result.total, "log": str(result.log), "stopped": result.stopped}
    lenient = sensor is not None and hall != "sim" and twin.setup.calibration_rms_T is None  # a sim Hall is the twin
    notes = [LENIENT_CHECK] if lenient else []
    if result.stopped:
        print(f"magtwin run: stopped safely after {result.completed} of {result.total} waypoints: {result.stopped}; "
              f"log {result.log} (continue with --resume)", file=sys.stderr)
        return JobResult(summary, f"{result.completed} of {result.total} waypoints done", exit_code=3, notes=notes)
    return JobResult(summary, f"{result.completed} of {result.total} waypoints done; log {result.log}", notes=notes)


def _run_arms(setup, plan_file, robots, *, client, hall, out, resume, speed) -> JobResult:
    """``run`` of a plan for several arms (``bridge.runs.arms_run``): one --robot per arm in the setup's order
    ("sim" alone: every arm simulated), the Hall sensor reading the sum of the magnets."""
    from bridge.hall import ArmsSimHall
    from bridge.runs.arms_run import check_arms_plan, execute_arms_plan

    plan = ArmsPlan.load(plan_file)
    arms = Arms(plan_setup(setup, plan))
    if robots == ["sim"]:
        robots = ["sim"] * len(arms)
    if len(robots) != len(arms):
        raise ConfigError(f"the plan moves {len(arms)} arms ({', '.join(arms.names)}): give one --robot per arm, in "
                          f"that order, got {len(robots)}")
    check_arms_plan(plan, arms, speed)  # refused before anything connects or moves
    links = []
    try:
        for spec, twin in zip(robots, arms.twins):
            links.append(connect_robot(spec, client, twin.setup))
        sensor = ArmsSimHall(arms, links) if hall == "sim" else connect_hall(hall, arms.twins[0], links[0])
        bar = Progress("run: waypoints", plan.n_targets)
        result = execute_arms_plan(plan, arms, links, sensor, out, resume=resume, speed=speed,
                                   on_waypoint=lambda record, total: bar(record["index"], total - 1))
        bar.done(f"{result.completed} of {result.total}")
    finally:
        for link in links:
            link.close()
    summary = {"completed": result.completed, "total": result.total, "log": str(result.log),
               "stopped": result.stopped, "arms": list(arms.names)}
    if result.stopped:
        print(f"magtwin run: stopped every arm safely after {result.completed} of {result.total} waypoints: "
              f"{result.stopped}; log {result.log} (continue with --resume)", file=sys.stderr)
        return JobResult(summary, f"{result.completed} of {result.total} waypoints done", exit_code=3)
    return JobResult(summary, f"{result.completed} of {result.total} waypoints done by {len(arms)} arms; log "
                              f"{result.log}")


LENIENT_CHECK = ("no calibration in use: each waypoint's Hall reading was only checked within 1 mT + 20 % of |B| "
                 "of the uncalibrated twin; with --calibration CAL.toml the check holds the calibration's own "
                 "uncertainty (a misplaced sensor or magnet then stops the run)")


def plan_setup(setup, plan):
    """The setup to run ``plan`` on: ``setup`` itself when it is a Setup; for setup options (``SetupOptions``, what
    the command line gave), the plan's own (``Plan.made_with``) with every option given on top. A plan written
    before plans kept their options gives its built-in scene."""
    from calibration.calfile import setup_from_options
    from twin.bench.setup_file import SetupOptions, with_recipe
    from twin.core.assets import builtin_scenes

    if not isinstance(setup, SetupOptions):
        return setup
    made_with = plan.made_with or ({"scene": plan.setup.get("scene")} if plan.setup.get("scene") in builtin_scenes()
                                   else {})
    try:
        return setup_from_options(with_recipe(setup, made_with))
    except MagtwinError as err:
        if not made_with:
            raise
        raise ConfigError(f"the setup this plan was made with cannot be built again ({err}); give its options "
                          f"(--scene, --tool, --calibration, --setup)") from None


def _prepared(plan, twin, out: Path, resume: bool, speed: float, gate):
    """``prepare_run``, with a bar while a long plan's segments go through the gate."""
    bar = Progress("run: checking the plan", len(plan.segments)) if len(plan.segments) >= 500 else None
    prepared = prepare_run(plan, twin, out, resume, speed, gate, progress=bar)
    if bar:
        bar.done(f"{len(plan.segments)} segments through the safety gate")
    return prepared


def _recorder(target, twin):
    if not target:
        return None

    rec = Recorder(target)
    rec.log_model(twin)
    return rec


def teach(setup, *, robot="127.0.0.1:40001", client="pyniryo", hall="sim", out, rerun=None, lines=None) -> JobResult:
    """Hand-guided teaching in learning mode: Enter records a pose, q ends; writes plan.json and teach.csv."""
    folder = OutputFolder(out, "teach")
    twin = Twin(setup)
    recorder = _recorder(rerun, twin)
    robot_link = connect_robot(robot, client, twin.setup)
    try:
        session = TeachSession(twin, robot_link, connect_hall(hall, twin, robot_link))
        session.start()
        print("learning mode on: guide the arm by hand. Enter = record this pose, q + Enter = finish.", flush=True)
        for command in teach_commands(lines if lines is not None else sys.stdin.buffer):
            if command == "q":
                break
            if command == "":
                _record_one(session, twin, recorder)
            else:
                print(command, flush=True)
        if not session.records:
            session.stop()
            raise ConfigError("no pose was recorded (press Enter at each pose, q to finish): nothing written")
        with folder as tmp:
            session.finish(tmp)
    finally:
        robot_link.close()
        if recorder:
            recorder.close()
    n = len(session.records)
    return JobResult({"n_poses": n, "plan": str(Path(out) / "plan.json"), "data": str(Path(out) / "teach.csv")},
                     f"{n} poses: plan {Path(out) / 'plan.json'}, data {Path(out) / 'teach.csv'}")


MAX_TEACH_LINE = 200  # bytes of one typed command


def teach_commands(stream):
    """What a person types at ``teach``, line by line: "" (Enter: record), "q" (finish), or a one-line note for
    anything else, which records nothing. Input that is not text (binary data piped in, a line of kilobytes)
    ends the session as q does, with a note: nothing of it is taken for a command."""
    for raw in stream:
        data = raw.encode() if isinstance(raw, str) else bytes(raw)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            text = None
        if text is None or len(data) > MAX_TEACH_LINE or not text.rstrip("\r\n").isprintable():
            yield "standard input is not typed text (binary data?): finishing with the poses recorded so far"
            yield "q"
            return
        text = text.strip()
        yield text.lower() if text.lower() in ("", "q") else f"{text!r:.40} is not a command: Enter records, q finishes"


def _record_one(session, twin, recorder) -> None:
    rec = session.record()
    state = session.poll()
    if recorder:
        recorder.log_frame(twin, rec["q"], B_pred_T=rec["B_pred_T"], B_meas_T=rec["B_meas_T"])
    print(f"recorded {rec['label']}: B meas {np.round(rec['B_meas_T'] * 1e3, 3).tolist()} mT, pred "
          f"{np.round(rec['B_pred_T'] * 1e3, 3).tolist()} mT"
          + (f"; warning: {state['warning']}" if state["warning"] else ""), flush=True)


def runlog_csv(run_dir, *, out) -> JobResult:
    """A run log's waypoints as the calibration fit's CSV (q1..q6 rad, bx_mT, by_mT, bz_mT)."""
    recs = waypoint_records(run_dir)
    check_replaceable(out, is_hall_csv, "Hall data CSV")
    write_csv(out, HALL_CSV_HEADER, [[*r["q_meas"], *r["B_meas_mT"]] for r in recs])
    return JobResult({"n_waypoints": len(recs), "csv": str(out)}, f"{len(recs)} waypoints written to {out}")


def runlog_summary(run_dir) -> JobResult:
    """Measured against predicted field over a run's waypoints."""
    s = run_summary(waypoint_records(run_dir))
    if not s["n_waypoints"]:
        return JobResult(s, "no waypoint in the log")
    return JobResult(s, f"{s['n_waypoints']} waypoints: |B_meas - B_pred| mean {s['field_error_mT']['mean']:.3f} / "
                        f"max {s['field_error_mT']['max']:.3f} mT, angle mean {s['angle_error_deg']['mean']:.2f} deg")
