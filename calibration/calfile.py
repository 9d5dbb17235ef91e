"""cal.toml: the result of a Hall calibration, loaded by every twin command with ``--calibration``.

    # magtwin calibration, written by `magtwin calibrate fit`
    [calibration]
    id = "cal-3f2a9c1d"               # content hash: plans record it, the bridge compares it
    created_utc = "2026-12-12T15:30:00Z"
    source = "hall.csv"
    n_points = 42
    residual_rms_before_mT = 1.24
    residual_rms_after_mT = 0.098

    [sensor]                          # absolute sensor pose, world frame
    position_m = [0.382, 0.079, 0.1005]
    rpy_deg = [2.85, 15.2, -0.35]

    [magnet]
    polarization_scale = 0.9718       # times the tool's grade polarization

    [hall]
    offset_mT = [-0.014, -0.015, -0.003]   # sensor frame; includes any constant background field
    gain = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]

The twin applies it by moving the sensor, scaling the magnet's polarization and adding the offset as a
constant background field (R o in the world frame). A gain other than identity is reported but not applied
to predictions (the twin's prediction is the true field; the bridge applies the gain to readings).
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError
from scipy.spatial.transform import Rotation

from calibration.errors import DataError
from twin.config import format_validation_error, read_toml
from twin.io import atomic_write_text
from twin.setup import SensorPose, Setup


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Meta(_Strict):
    id: str
    created_utc: str = ""
    source: str = ""
    n_points: int = 0
    residual_rms_before_mT: float | None = None
    residual_rms_after_mT: float | None = None


class _Sensor(_Strict):
    position_m: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]


class _Magnet(_Strict):
    polarization_scale: float = 1.0


class _Hall(_Strict):
    offset_mT: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gain: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]] = (
        (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class CalFile(_Strict):
    calibration: _Meta
    sensor: _Sensor
    magnet: _Magnet = _Magnet()
    hall: _Hall = _Hall()


def _toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(round(v, 12))
    return str(v)


def write_calibration(path, twin, cal, source: str = "") -> Path:
    """cal.toml from a HallCalibration fitted against ``twin``'s nominal setup."""
    v = cal.values
    position = (twin.sensor_pos + [v["dx_m"], v["dy_m"], v["dz_m"]]).tolist()
    R = cal.rotation @ twin.sensor_rot
    body = {
        "sensor": {"position_m": position, "rpy_deg": np.degrees(Rotation.from_matrix(R).as_euler("xyz")).tolist()},
        "magnet": {"polarization_scale": v["polarization_scale"]},
        "hall": {"offset_mT": [v["offset_x_T"] * 1e3, v["offset_y_T"] * 1e3, v["offset_z_T"] * 1e3],
                 "gain": (cal.gain if cal.gain is not None else np.eye(3)).tolist()},
    }
    cal_id = "cal-" + hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:8]
    meta = {"id": cal_id, "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "source": source,
            "n_points": cal.n_points, "residual_rms_before_mT": cal.residual_rms_before_T * 1e3,
            "residual_rms_after_mT": cal.residual_rms_after_T * 1e3}
    lines = ["# magtwin calibration, written by `magtwin calibrate fit`; sigmas in the fit report", ""]
    for section, values in (("calibration", meta), *body.items()):
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(x)}" for k, x in values.items()]
        lines.append("")
    return atomic_write_text(path, "\n".join(lines))


def load_calibration(path) -> CalFile:
    data = read_toml(path)
    try:
        return CalFile.model_validate(data)
    except ValidationError as err:
        raise DataError(format_validation_error(err, str(path))) from None


def apply_calibration(setup: Setup, cal: CalFile) -> Setup:
    """The setup as calibrated: sensor pose, polarization scale, Hall offset as background."""
    sensor = SensorPose(position_m=tuple(cal.sensor.position_m), rpy_rad=tuple(np.radians(cal.sensor.rpy_deg)))
    magnet = setup.tool.magnet
    tool = replace(setup.tool, magnet=replace(magnet, polarization_T=magnet.polarization_T * cal.magnet.polarization_scale,
                                              grade=None))
    background = sensor.rotation @ (np.array(cal.hall.offset_mT) * 1e-3)
    return replace(setup, sensor=sensor, tool=tool, background_T=tuple(background), calibration=cal.calibration.id)
