"""Fuzzing every boundary: file parsers (CSV, TOML tool/setup/experiment/calibration files, plans, run logs),
the pyniryo and rosbridge framing of the emulators, the serial line parser and the command line's number
options. Seeded (derandomised) and sized, not timed: well over 10 000 generated inputs in all. Each input is
either accepted or refused with a MagtwinError (one line at the CLI); no other exception, no hang (every call
is bounded), no NaN in any JSON printed, no output left half-written."""
import asyncio
import contextlib
import functools
import io
import json
import math
import socket
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.core.errors import MagtwinError

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

FUZZ = settings(derandomize=True, deadline=None, database=None, suppress_health_check=list(HealthCheck),
                print_blob=False)


def fuzz(n: int):
    return settings(FUZZ, max_examples=n)

# --- generators --------------------------------------------------------------------------------------------

numbers = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0, -0.0, 1e308, -1e-308, 5e-324]))
text_values = st.one_of(st.text(max_size=40), st.sampled_from(["nan", "inf", "-inf", "1e999", "", " ", "0x10"]))
json_scalars = st.one_of(st.none(), st.booleans(), numbers, text_values)
json_values = st.recursive(json_scalars, lambda inner: st.one_of(st.lists(inner, max_size=6),
                                                                  st.dictionaries(st.text(max_size=12), inner,
                                                                                  max_size=6)), max_leaves=30)
raw_bytes = st.one_of(st.binary(max_size=400), st.text(max_size=400).map(lambda s: s.encode("utf-8", "replace")))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))


def _toml(tables: dict) -> str:
    lines = []
    for table, keys in tables.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in keys.items()]
    return "\n".join(lines) + "\n"


toml_scalar = st.one_of(st.booleans(), numbers, st.text(max_size=10), st.lists(numbers, max_size=4))


def toml_docs(tables: dict[str, list[str]]):
    """TOML documents over the given tables and keys (and strangers), with values of every type."""
    table = st.sampled_from(list(tables) + ["stranger"])
    keys = lambda t: st.sampled_from(tables.get(t, ["x"]) + ["unknown_key"])  # noqa: E731
    doc = st.dictionaries(table, st.just(None), max_size=len(tables) + 1).flatmap(
        lambda chosen: st.fixed_dictionaries({t: st.dictionaries(keys(t), toml_scalar, max_size=6) for t in chosen}))
    return st.one_of(doc.map(_toml), st.text(max_size=200))


def _write(tmp_path, name, data) -> str:
    path = tmp_path / name
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data, encoding="utf-8", errors="surrogatepass") if "\ud800" not in data else \
            path.write_bytes(data.encode("utf-8", "replace"))
    return str(path)


# --- file parsers ------------------------------------------------------------------------------------------

CSV_COLUMNS = ["q1", "bx_mT", "alpha_y_deg", "nu1_MHz", "freq_MHz", "signal"]
csv_cell = st.one_of(numbers.map(repr), text_values, st.just(""))
csv_docs = st.one_of(
    st.lists(st.lists(csv_cell, min_size=1, max_size=6), min_size=1, max_size=8).map(
        lambda rows: ",".join(CSV_COLUMNS[:len(rows[0])]) + "\n" + "\n".join(",".join(r) for r in rows)),
    raw_bytes)


@fuzz(1500)
@given(doc=csv_docs)
def test_csv_reader(tmp_path_factory, doc):
    from twin.core.textfiles import read_csv_columns

    path = _write(tmp_path_factory.mktemp("csv"), "d.csv", doc)
    try:
        cols = read_csv_columns(path, ["q1"])
    except MagtwinError:
        return
    assert all(math.isfinite(v) for v in cols["q1"])


def _accepted(tmp_path_factory, name: str, doc, loader):
    """``loader(path)`` of ``doc`` written to a file: its value, or None when refused with a MagtwinError."""
    path = _write(tmp_path_factory.mktemp("doc"), name, doc)
    try:
        return loader(path)
    except MagtwinError:
        return None


TOOL_TABLES = {"magnet": ["diameter_mm", "length_mm", "grade", "polarization_T", "hole", "hole_diameter_mm", "count",
                          "polarity", "shape", "size_mm", "magnetisation", "magnetisation_axis"],
               "holder": ["flange_diameter_mm", "flange_thickness_mm", "shaft_diameter_mm", "shaft_length_mm",
                          "density_kg_m3"]}


@fuzz(1500)
@given(doc=toml_docs(TOOL_TABLES))
def test_tool_files(tmp_path_factory, doc):
    from twin.bench.config import load_tool

    tool = _accepted(tmp_path_factory, "t.toml", doc, load_tool)
    assert tool is None or (0 < tool.mass_kg <= 0.3 and math.isfinite(tool.moment_Am2))


def _catalogue(entries: list[dict]) -> str:
    return "".join("[[magnet]]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in e.items()) for e in entries)


catalogue_entry = st.dictionaries(st.sampled_from(TOOL_TABLES["magnet"] + ["name", "unknown_key"]),
                                  st.one_of(toml_scalar, st.sampled_from(["cuboid", "diametric", "N52", "none"])),
                                  max_size=8)


@fuzz(600)
@given(doc=st.one_of(st.lists(catalogue_entry, max_size=4).map(_catalogue), st.text(max_size=200)))
def test_magnet_catalogues(tmp_path_factory, doc):
    from twin.placement.catalogue import read_catalogue

    magnets = _accepted(tmp_path_factory, "c.toml", doc, read_catalogue)
    assert magnets is None or all(0 < m.tool.mass_kg <= 0.3 and m.name.strip() for m in magnets)


SETUP_TABLES = {"setup": ["scene", "margin_mm", "calibration"], "base": ["xy_mm", "yaw_deg"],
                "sensor": ["position_mm", "rpy_deg"], "background": ["field_mT"], "tool": ["file"],
                "magnet": TOOL_TABLES["magnet"]}


@fuzz(600)
@given(doc=toml_docs(SETUP_TABLES))
def test_setup_files(tmp_path_factory, doc):
    from twin.bench.setup_file import read_setup_file

    _accepted(tmp_path_factory, "s.toml", doc, read_setup_file)


EXPERIMENT_TABLES = {"experiment": ["name", "seed", "scene", "kind"], "bench": ["sensor_offset_mm", "sensor_rotation_deg",
                                                                                "polarization_error"],
                     "track": ["diffusion_deg2_per_s", "duration_s", "odmr_s", "odmr_noise_MHz", "field_mT", "axis_deg"],
                     "sweep": ["plane", "range_deg", "step_deg", "field_mT"], "session": ["file"],
                     "noise": ["hall_noise_mT", "hall_lsb_mT", "hall_samples", "odmr_counts"],
                     "targets": ["field_mT", "step_deg", "final_field_mT"], "nv": ["D_GHz", "Pi_MHz", "axis"],
                     "robot": ["connection", "client"], "hall": ["connection"]}


@fuzz(600)
@given(doc=toml_docs(EXPERIMENT_TABLES))
def test_experiment_files(tmp_path_factory, doc):
    from magtwin.workflows.experiment import load_experiment

    _accepted(tmp_path_factory, "e.toml", doc, load_experiment)


CAL_TABLES = {"calibration": ["id", "created_utc", "source", "n_points"], "sensor": ["position_m", "rpy_deg"],
              "magnet": ["polarization_scale"], "hall": ["offset_mT", "gain"]}


@fuzz(800)
@given(doc=toml_docs(CAL_TABLES))
def test_calibration_files(tmp_path_factory, doc):
    from calibration.calfile import load_calibration

    cal = _accepted(tmp_path_factory, "c.toml", doc, load_calibration)
    assert cal is None or 0.5 <= cal.magnet.polarization_scale <= 1.5


@pytest.fixture(scope="module")
def plan_json(plan3):
    return plan3.to_json()


def _mutated(data, path, value):
    data = json.loads(json.dumps(data))
    node = data
    for key in path[:-1]:
        node = node[key] if isinstance(node, dict) or (isinstance(key, int) and key < len(node)) else node
        if not isinstance(node, (dict, list)):
            return data
    last = path[-1]
    if isinstance(node, dict) or (isinstance(node, list) and isinstance(last, int) and last < len(node)):
        node[last] = value
    return data


plan_paths = st.sampled_from([("waypoints", 1, "q_rad", 0), ("waypoints", 1, "t_s"), ("waypoints", 2, "B_pred_mT"),
                              ("waypoints", 0), ("segments", 0, "q_rad"), ("segments", 1, "t_s", 0), ("segments",),
                              ("setup", "tool"), ("limits", "velocity_rad_s"), ("version",), ("format",),
                              ("content_sha256",), ("waypoints", 1, "target"), ("skipped",)])


@fuzz(1500)
@given(path=plan_paths, value=json_values, rehash=st.booleans())
def test_plans(plan_json, path, value, rehash):
    from twin.planning.plans import Plan, content_digest

    data = _mutated(plan_json, path, value)
    if rehash:
        data["content_sha256"] = content_digest(data)
    try:
        plan = Plan.from_json(data)
    except MagtwinError:
        return
    for w in plan.waypoints:
        assert all(math.isfinite(v) for v in (*w.q, *w.B_pred_T, w.t_s))


@fuzz(300)
@given(data=st.one_of(raw_bytes, json_values.map(lambda v: json.dumps(v).encode())))
def test_plan_files(tmp_path_factory, data):
    from twin.planning.plans import Plan

    path = _write(tmp_path_factory.mktemp("plan"), "p.json", data)
    with contextlib.suppress(MagtwinError):
        Plan.load(path)


@fuzz(800)
@given(lines=st.lists(st.one_of(raw_bytes, json_values.map(lambda v: json.dumps(v).encode())), max_size=6),
       torn=st.booleans())
def test_run_logs(tmp_path_factory, lines, torn):
    from bridge.runs.log import check_resumable, completed_waypoints, read_records

    path = tmp_path_factory.mktemp("log") / "run.jsonl"
    path.write_bytes(b"\n".join(lines) + (b"" if torn else b"\n"))
    try:
        records = read_records(path)
    except MagtwinError as err:  # a bad line with more after it: reported, in one line
        assert "is not a run-log record" in str(err) and "\n" not in str(err)
        return
    assert all(isinstance(r, dict) for r in records)
    assert all(isinstance(i, int) for i in completed_waypoints(records))
    with contextlib.suppress(MagtwinError):
        check_resumable(path, "0" * 64)


@fuzz(800)
@given(line=st.one_of(st.text(max_size=80), st.sampled_from(["Value X is: 1e999 mT", "1;2;3", "12,1,2,3,4",
                                                            "nan ; nan ; nan"])))
def test_serial_line_parser(line):
    from bridge.hall import LineParser

    sample = LineParser().feed(line)
    assert sample is None or sample.shape == (3,)


# --- network framing ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def emulator():
    from bridge.emulators.ned2 import Ned2Emulator

    with Ned2Emulator(port=0, time_scale=0, fault_injection=True) as emu:
        yield emu


commands = st.sampled_from(["HANDSHAKE", "GET_JOINTS", "MOVE", "MOVE_JOINTS", "SET_ARM_MAX_VELOCITY",
                            "SET_LEARNING_MODE", "GET_LEARNING_MODE", "EMULATOR_SET_JOINTS", "EMULATOR_STALL",
                            "CLEAR_COLLISION_DETECTED", "GET_COLLISION_DETECTED", "CALIBRATE", "NOPE", ""])
requests = st.one_of(
    st.fixed_dictionaries({"command": commands, "param_list": st.lists(json_values, max_size=7)}),
    st.fixed_dictionaries({"command": st.just("MOVE"), "param_list": st.tuples(
        st.fixed_dictionaries({"obj_type": st.just("JOINTS"), **{f"joint_{i}": numbers for i in range(6)}}),
        st.just("FALSE")).map(list)}),
    json_values)


@fuzz(1500)
@given(body=st.one_of(requests.map(lambda r: json.dumps(r).encode()), raw_bytes))
def test_pyniryo_requests(emulator, body):
    """Any message body gets a well-formed reply (the arm may move when it is a valid move)."""
    if emulator.sim._stop.is_set() or emulator.sim.learning_mode():
        emulator.sim.set_learning_mode(False)
    emulator._stall_s = 0.0
    emulator.sim.clear_collision()
    reply = emulator._reply(body)
    assert reply["status"] in ("OK", "KO") and "command" in reply
    json.dumps(reply, allow_nan=False)  # replies are valid JSON


@fuzz(400)
@given(chunks=st.lists(raw_bytes, min_size=1, max_size=4))
def test_pyniryo_stream_framing(emulator, chunks):
    """Random byte streams on a real connection: afterwards the emulator still answers a well-formed request."""
    with socket.create_connection(("127.0.0.1", emulator.port), timeout=5) as s:
        for c in chunks:
            with contextlib.suppress(OSError):
                s.sendall(c)
    body = json.dumps({"command": "GET_JOINTS", "param_list": []}).encode()
    with socket.create_connection(("127.0.0.1", emulator.port), timeout=5) as s:
        s.sendall(struct.pack("<H", len(body)) + body)
        head = s.recv(2)
        (n,) = struct.unpack("<H", head)
        data = b""
        while len(data) < n:
            data += s.recv(n - len(data))
    assert json.loads(data)["status"] == "OK"


class _FakeSocket:
    def __init__(self):
        self.sent = []

    async def send(self, text):
        self.sent.append(text)


@pytest.fixture(scope="module")
def rosbridge():
    from bridge.emulators.rosbridge import RosbridgeEmulator
    from bridge.links.sim import SimRobot

    return RosbridgeEmulator(SimRobot(), port=0)


rosbridge_messages = st.one_of(
    st.fixed_dictionaries({"op": st.sampled_from(["subscribe", "unsubscribe", "call_service", "publish", "advertise"]),
                           "topic": st.one_of(st.text(max_size=20), st.just("/joint_states"), json_values),
                           "service": st.one_of(st.sampled_from(["/rosapi/get_param",
                                                                 "/niryo_robot_arm_commander/set_max_velocity_scaling_factor",
                                                                 "/niryo_robot/learning_mode/activate"]), json_values),
                           "args": json_values, "msg": json_values}),
    json_values)


@fuzz(1000)
@given(message=st.one_of(rosbridge_messages.map(json.dumps), st.text(max_size=100)))
def test_rosbridge_messages(rosbridge, message):
    """A malformed rosbridge message is refused without ending the session."""
    ws, subscribed = _FakeSocket(), {}

    async def one():
        try:
            await rosbridge._message(ws, message, subscribed)
        except (ValueError, TypeError, KeyError, AttributeError):
            rosbridge.refused_messages += 1
        await asyncio.sleep(0)

    asyncio.run(one())
    for text in ws.sent:
        json.loads(text)


# --- command-line numbers ----------------------------------------------------------------------------------

cli_numbers = st.one_of(numbers.map(repr), st.sampled_from(["nan", "inf", "-inf", "1e999", "", "abc", "-0", "1e-400",
                                                            "0x10", "1_000", "99999999999999999999"]))
NUMBER_OPTIONS = [("scan", "--step-deg"), ("scan", "--field-mT"), ("scan", "--seed"), ("ramp", "--steps"),
                  ("ramp", "--b-max-mT"), ("ramp", "--lattice-mm"), ("workspace", "--samples"),
                  ("workspace", "--voxel-mm"), ("plan", "--timeout-s"), ("design", "--step-deg"),
                  ("emulate ned2", "--port"), ("emulate ned2", "--time-scale"), ("run", "--speed"),
                  ("info", "--margin-mm"), ("info", "--polarization-T"), ("info", "--magnet-count"),
                  ("odmr fit", "--D-GHz"), ("calibrate plan", "--noise-mT"), ("design", "--workers"),
                  ("sweep", "--step-deg"), ("sweep", "--field-mT"), ("place", "--grid-mm"), ("place", "--seed"),
                  ("place", "--yaw-step-deg"), ("place", "--step-deg"), ("place", "--workers")]


@functools.cache
def _parser():
    """One parser for every example: parsing leaves it unchanged, building it costs 20 ms."""
    from magtwin.cli import build_parser

    return build_parser()


@fuzz(1500)
@given(option=st.sampled_from(NUMBER_OPTIONS), value=cli_numbers)
def test_cli_number_options_parse_or_refuse_in_one_line(option, value):
    command, flag = option
    argv = command.split() + ([] if command not in ("run", "odmr fit") else ["x.json"]) + ["--out", "o"] * (
        command in ("plan", "run")) + [flag, value]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            args = _parser().parse_args(argv)
        except SystemExit as exit_:
            assert exit_.code == 2 and len(err.getvalue().strip().splitlines()) == 1, err.getvalue()
            return
    parsed = getattr(args, flag.lstrip("-").replace("-", "_"))
    assert isinstance(parsed, (int, float)) and math.isfinite(parsed)


joint_values = st.lists(st.one_of(st.floats(-400, 400), st.sampled_from([float("nan"), 1e308])), min_size=6,
                        max_size=6)


@fuzz(400)
@given(q=joint_values, rad=st.booleans())
def test_field_command_in_process(q, rad, capsys):
    """The cheapest command end to end: exit 0 with finite JSON, or exit 2 and one line."""
    capsys.readouterr()  # the fixture spans every example: start clean
    code = _main(["field", "--json", "--joints", *map(repr, q)] + (["--rad"] if rad else []))
    out, err = capsys.readouterr()
    if code == 0:
        data = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in JSON output"))
        assert len(data["B_sensor_mT"]) == 3
    else:
        assert code == 2 and len(err.strip().splitlines()) == 1 and "internal error" not in err, err


def _main(argv) -> int:
    from magtwin.cli import main

    try:
        return main(argv)
    except SystemExit as exit_:  # argparse's refusals
        return exit_.code


@fuzz(30)
@given(step=st.floats(30, 90), lo=st.floats(-100, 100), hi=st.floats(-100, 100), fails=st.booleans())
def test_output_folders_are_never_half_written(tmp_path_factory, step, lo, hi, fails, capsys):
    """collisions --out over random grids: the folder is complete (marker, csv, png, json) or absent."""
    capsys.readouterr()
    out = tmp_path_factory.mktemp("out") / "o"
    argv = ["collisions", "--distance-mm", "120", "--step-deg", repr(step), "--alpha-y-deg", repr(lo), repr(hi),
            "--alpha-z-deg", "0", "10", "--out", str(out)]
    if fails:
        argv += ["--scene", "nowhere"]
    code = _main(argv)
    _, err = capsys.readouterr()
    assert code in (0, 2) and "internal error" not in err, err
    if code == 0:
        assert sorted(p.name for p in out.iterdir()) == [".magtwin-output", "collisions.csv", "collisions.png",
                                                         "summary.json"]
    else:
        assert not out.exists() and len(err.strip().splitlines()) == 1
