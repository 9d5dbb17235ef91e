"""Run logs: append-only JSON Lines that survive a crash mid-write and never hold a NaN."""
import json
import re

import pytest

from bridge.runs.log import RunLog, RunLogError, completed_waypoints, read_records


def test_runlog_ignores_a_torn_last_line(tmp_path):
    path = tmp_path / "run.jsonl"
    with RunLog(path) as log:
        log.append({"type": "waypoint", "index": 1})
    with open(path, "a") as fh:
        fh.write('{"type": "waypoint", "ind')  # a crash mid-write
    assert [r["index"] for r in read_records(path)] == [1]
    with RunLog(path) as log:  # appending repairs the tear first
        log.append({"type": "waypoint", "index": 2})
    assert [r["index"] for r in read_records(path)] == [1, 2]


def test_records_are_valid_json_without_nan(tmp_path):
    path = tmp_path / "run.jsonl"
    with RunLog(path) as log:
        log.append({"type": "waypoint", "index": 1, "B_meas_mT": [float("nan"), 1.0, float("inf")]})
    line = path.read_text().splitlines()[0]
    assert "NaN" not in line and "Infinity" not in line
    assert json.loads(line)["B_meas_mT"] == [None, 1.0, None]


def test_only_passed_waypoints_count_as_done():
    records = [{"type": "start"}, {"type": "waypoint", "index": 1}, {"type": "waypoint_failed", "index": 2},
               {"type": "waypoint", "index": "3"}]
    assert completed_waypoints(records) == [1]


def test_garbage_at_the_end_ends_the_records_and_inside_is_reported(tmp_path):
    """A crash tears the last line only; a bad line with records after it was put there, and skipping it would
    hide what the run did."""
    path = tmp_path / "run.jsonl"
    path.write_bytes(b'{"type": "start"}\n\xff\xfe\n')
    assert read_records(path) == [{"type": "start"}]
    for inside in (b"\xff\xfe\n", b"not json\n", b"[1, 2]\n", b"[" * 10_000 + b"\n"):
        path.write_bytes(b'{"type": "start"}\n' + inside + b'{"type": "done"}\n')
        with pytest.raises(RunLogError, match="line 2 of 3 is not a run-log record"):
            read_records(path)


@pytest.mark.parametrize("record, says", [
    ('{"type":"waypoint","index":"a","q_meas":[0,0,0,0,0,0],"B_pred_mT":[1,2,3]}', "has no whole-number index"),
    ('{"type":"waypoint","index":1}', "has q_meas None, not 6 numbers"),
    ('{"type":"waypoint","index":1,"q_meas":["0",0,0,0,0,0],"B_pred_mT":[1,2,3]}', "has q_meas ['0', 0"),
    ('{"type":"waypoint","index":1,"q_meas":[0,0,0,0,0,0],"B_pred_mT":[1,2,3],"B_meas_mT":"x"}', "has B_meas_mT x, not 3"),
])
def test_waypoint_records_with_missing_keys_or_strings_are_named_not_dropped(tmp_path, record, says):
    """runlog summary/csv used to skip such records, reporting 'no waypoint in the log'."""
    from bridge.runs.log import RunLogError, waypoint_records

    (tmp_path / "run.jsonl").write_text('{"type":"start"}\n' + record + "\n")
    with pytest.raises(RunLogError, match=f"record 2 \\(a waypoint\\) {re.escape(says)}"):
        waypoint_records(tmp_path)
