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
constant background field (R o in the world frame). A gain K other than identity stays out of the twin's
predictions (they are the field itself); the bridge corrects every reading by it (``bridge.connect``: the model
is b = K B + o, so a reading becomes K^-1 (b - o) + o). Values that no real sensor or magnet has (a
non-finite number, a polarization scale outside 0.5-1.5, a gain matrix far from a rotation-free unit gain)
are refused when the file is written and when it is read.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, FiniteFloat, ValidationError, field_validator
from scipy.spatial.transform import Rotation

from calibration.errors import DataError
from twin.config import format_validation_error
from twin.textfiles import read_toml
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


Row = tuple[FiniteFloat, FiniteFloat, FiniteFloat]
SCALE_RANGE = (0.5, 1.5)
GAIN_SINGULAR_RANGE = (0.5, 2.0)


class _Sensor(_Strict):
    position_m: Row
    rpy_deg: Row


class _Magnet(_Strict):
    polarization_scale: FiniteFloat = 1.0

    @field_validator("polarization_scale")
    @classmethod
    def _physical(cls, v):
        if not SCALE_RANGE[0] <= v <= SCALE_RANGE[1]:
            raise ValueError(f"must be within {SCALE_RANGE[0]}-{SCALE_RANGE[1]} (a magnet 50 % off its grade is "
                             f"another magnet), got {v}")
        return v


class _Hall(_Strict):
    offset_mT: Row = (0.0, 0.0, 0.0)
    gain: tuple[Row, Row, Row] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @field_validator("gain")
    @classmethod
    def _plausible(cls, v):
        problem = gain_problem(np.array(v, float))
        if problem:
            raise ValueError(problem)
        return v


def gain_problem(K: np.ndarray) -> str | None:
    """Why a Hall gain matrix is not a real sensor's (None when it is plausible): its singular values are the
    axis gains, which a TLE493D keeps within a few per cent of 1; a negative determinant is a mirror."""
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        return "the gain matrix must be 3 x 3 finite numbers"
    s = np.linalg.svd(K, compute_uv=False)
    if np.linalg.det(K) <= 0 or s.min() < GAIN_SINGULAR_RANGE[0] or s.max() > GAIN_SINGULAR_RANGE[1]:
        return (f"the gain matrix has axis gains {np.round(s, 3).tolist()} and determinant "
                f"{np.linalg.det(K):.3g}: a Hall sensor's are within {GAIN_SINGULAR_RANGE[0]}-"
                f"{GAIN_SINGULAR_RANGE[1]} with a positive determinant")
    return None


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
    """cal.toml from a HallCalibration fitted against ``twin``'s nominal setup; DataError (nothing written) when
    the fit's values are not physical."""
    v = cal.values
    if not SCALE_RANGE[0] <= v["polarization_scale"] <= SCALE_RANGE[1]:
        raise DataError(f"the fitted polarization scale {v['polarization_scale']:.4g} is not physical (allowed "
                        f"{SCALE_RANGE[0]}-{SCALE_RANGE[1]}): the data cannot support this fit; not writing {path}")
    if cal.gain is not None and gain_problem(cal.gain):
        raise DataError(f"the fitted gain is not a real sensor's ({gain_problem(cal.gain)}); not writing {path}")
    if not all(np.isfinite(x) for x in v.values()):
        raise DataError(f"the fit returned non-finite values; not writing {path}")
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


def is_calibration_file(path) -> bool:
    """Whether ``path`` is a calibration magtwin wrote (the only kind of file a new one may replace)."""
    try:
        return read_toml(path).get("calibration", {}).get("id", "").startswith("cal-")
    except Exception:  # noqa: BLE001 - anything unreadable is not ours
        return False


def load_calibration(path) -> CalFile:
    data = read_toml(path, "calibration file", error=DataError)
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
    gain = tuple(tuple(row) for row in cal.hall.gain)
    return replace(setup, sensor=sensor, tool=tool, background_T=tuple(background), calibration=cal.calibration.id,
                   hall_gain=None if np.allclose(gain, np.eye(3)) else gain)
