"""The bridge's commands: emulate ned2|hall, run, teach, runlog csv|summary."""
from __future__ import annotations

from magtwin.cli.options import (
    PORT,
    Parser,
    add_json,
    add_rerun,
    add_robot_options,
    add_setup_options,
    number,
    setup_from_args,
    setup_options,
)
from magtwin.cli.output import emit


def add_commands(sub) -> None:
    emulate = sub.add_parser("emulate", help="emulated hardware on loopback").add_subparsers(
        dest="emulate_command", required=True, parser_class=Parser)
    p = emulate.add_parser("ned2", help="a virtual Ned2 serving the pyniryo TCP protocol")
    add_setup_options(p)
    p.add_argument("--port", type=PORT, default=40001, help="pyniryo TCP port (default 40001, the Ned2's)")
    p.add_argument("--state-port", type=PORT, default=40011, help="read-only joint state for the Hall emulator")
    p.add_argument("--rosbridge-port", type=PORT, default=9090, help="rosbridge for pyniryo2 (0: none)")
    p.add_argument("--time-scale", type=number(0, 100), default=1.0, help="1 = real time, 0 = as fast as possible")
    p.add_argument("--arm", metavar="NAME", help="which arm of a setup of several ([[arm]]) this is (default: the first)")
    p.add_argument("--fault-injection", action="store_true",
                   help="answer the test commands EMULATOR_STALL and EMULATOR_RAISE_COLLISION (off: refused, so "
                        "no client can spoil the arm for the others)")
    add_rerun(p)
    p.set_defaults(func=cmd_emulate_ned2)
    p = emulate.add_parser("hall", help="a virtual 2GO kit on a pseudo-terminal")
    add_setup_options(p)
    p.add_argument("--robot-state", action="append", metavar="HOST:PORT",
                   help="the Ned2 emulator's state port, for the arm's pose (default 127.0.0.1:40011); once per arm "
                        "of a setup of several, in its order: the field is then every magnet's")
    p.add_argument("--link", metavar="PATH", help="also make PATH a symbolic link to the device")
    p.set_defaults(func=cmd_emulate_hall)

    p = sub.add_parser("run", help="run a plan on the sim, an emulated or the real arm")
    add_setup_options(p)
    p.add_argument("plan", metavar="PLAN.json", help="a plan from magtwin plan, design or calibrate plan")
    add_robot_options(p, hall=True, per_arm=True)
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder: run.jsonl (append-only) and summary")
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR (made for this plan)")
    p.add_argument("--speed", type=number(0, 0.5, open_lo=True), default=0.3,
                   help="fraction of the maximum joint velocity (<= 0.5)")
    p.add_argument("--refine", action="store_true",
                   help="finish each waypoint with a field target in closed loop from the Hall reading (a Hall "
                        "sensor at the sample; docs/calibration.md section 7)")
    p.add_argument("--motion", choices=["smooth", "stops"], default="smooth",
                   help="smooth: each segment one time-optimal motion, the arm stopping only at waypoints, where the "
                        "arm executes trajectories (the simulated one; others fall back to stops); stops: a "
                        "rest-to-rest move per via point (default smooth; docs/planning.md section 8)")
    add_rerun(p)
    add_json(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("teach", help="hand-guided teaching in learning mode")
    add_setup_options(p)
    add_robot_options(p, default="127.0.0.1:40001", hall=True)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_rerun(p)
    p.set_defaults(func=cmd_teach)

    runlog = sub.add_parser("runlog", help="run-log tools").add_subparsers(dest="runlog_command", required=True,
                                                                         parser_class=Parser)
    p = runlog.add_parser("csv", help="a run log as the calibration fit's CSV")
    p.add_argument("run_dir", help="a run folder (holds run.jsonl)")
    p.add_argument("--out", required=True, metavar="DATA.csv", help="the CSV to write (q1..q6, bx_mT, by_mT, bz_mT)")
    p.set_defaults(func=cmd_runlog_csv)
    p = runlog.add_parser("summary", help="measured vs predicted field of a run")
    p.add_argument("run_dir", help="a run folder (holds run.jsonl)")
    add_json(p)
    p.set_defaults(func=cmd_runlog_summary)



def _jobs():
    from magtwin.jobs import bridge as bridge_jobs

    return bridge_jobs


def cmd_emulate_ned2(args) -> int:
    return emit(args, _jobs().emulate_ned2(setup_from_args(args), port=args.port, state_port=args.state_port,
                                           rosbridge_port=args.rosbridge_port, time_scale=args.time_scale,
                                           rerun=args.rerun, fault_injection=args.fault_injection, arm=args.arm))


def cmd_emulate_hall(args) -> int:
    return emit(args, _jobs().emulate_hall(setup_from_args(args), robot_state=args.robot_state or ["127.0.0.1:40011"],
                                           link=args.link))


def cmd_run(args) -> int:
    return emit(args, _jobs().run(setup_options(args), args.plan, robot=args.robot or ["sim"], client=args.client,
                                  hall=args.hall, out=args.out, resume=args.resume, speed=args.speed, rerun=args.rerun,
                                  refine=args.refine, motion=args.motion))


def cmd_teach(args) -> int:
    return emit(args, _jobs().teach(setup_from_args(args), robot=args.robot, client=args.client, hall=args.hall,
                                    out=args.out, rerun=args.rerun))


def cmd_runlog_csv(args) -> int:
    return emit(args, _jobs().runlog_csv(args.run_dir, out=args.out))


def cmd_runlog_summary(args) -> int:
    return emit(args, _jobs().runlog_summary(args.run_dir))
