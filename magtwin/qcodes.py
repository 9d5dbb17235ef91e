"""``RobotVectorMagnet``: the robot as a QCoDeS vector magnet (optional extra ``qcodes``, MIT-licensed).

Parameter names and coordinate conventions follow QCoDeS's AMI430 3D driver (``AMIModel4303D``), so a measurement
loop written for a three-axis coil magnet can sweep the robot instead:

* setpoints ``x``, ``y``, ``z``, ``field`` (= r), ``rho`` in tesla, ``theta`` (from +z) and ``phi`` (from +x in
  the x-y plane) in degrees, all in the **sensor frame**; ``cartesian`` (x, y, z), ``spherical`` (r, theta, phi)
  and ``cylindrical`` (rho, phi, z) set or read all three at once. Setting one component keeps the others of the
  same setpoint (a ``qcodes.math_utils.FieldVector``), so the setpoint is remembered in every coordinate system;
* ``*_measured`` (the same names) from the Hall sensor, when one is connected;
* ``block_during_ramp`` (default True): a set returns once the field is there; False returns at once
  (``is_ramping``, ``wait_while_ramping``);
* ``nv_theta``, ``nv_phi`` (deg): the field direction relative to the NV axis set by ``set_nv_axis`` (at the
  setpoint's |B|), ``field_limit`` (T, read-only);
* read-only ``joints`` (rad, the arm's measured configuration after the last move) and ``field_predicted``
  (T, sensor frame, what the calibrated twin predicts there).

After every set (and when a non-blocking ramp ends) every parameter's cached value is the new state, in every
coordinate system, so ``snapshot(update=False)``, a ``Station``'s snapshot and the metadata QCoDeS stores with each
dataset tell the truth; ``nv_theta`` and ``nv_phi`` are snapshotted from that cache (None before an NV axis is set).
Units are the AMI430 3D driver's: T, deg, and "(T, deg, deg)" for ``spherical``; ``field`` and ``rho`` refuse
negative values and ``theta`` anything outside [0, 180] deg, in one component or in a tuple.

A setpoint the robot cannot make (beyond the magnet's range, or no free pose in the scene) is refused before
anything moves, and the setpoint stays what it was.
"""
from __future__ import annotations

import numpy as np
from qcodes.instrument import Instrument
from qcodes.math_utils import FieldVector
from qcodes.validators import Anything, Bool, Numbers

from magtwin.instrument.vector_magnet import VectorMagnet

_SETPOINTS = {"x": ("x",), "y": ("y",), "z": ("z",), "field": ("r",), "theta": ("theta",), "phi": ("phi",),
              "rho": ("rho",), "cartesian": ("x", "y", "z"), "spherical": ("r", "theta", "phi"),
              "cylindrical": ("rho", "phi", "z")}
_UNITS = {"theta": "deg", "phi": "deg", "cartesian": "T", "spherical": "(T, deg, deg)", "cylindrical": "(T, deg, T)"}
_RANGES = {"r": (0.0, np.inf), "rho": (0.0, np.inf), "theta": (0.0, 180.0)}  # as the AMI430 3D driver refuses


class RobotVectorMagnet(Instrument):
    def __init__(self, name: str, robot="sim", scene: str | None = None, calibration=None, hall=None, *,
                 client: str = "pyniryo", magnet: VectorMagnet | None = None, log_dir=None, **kwargs):
        super().__init__(name, **kwargs)
        self.magnet = magnet or VectorMagnet(robot=robot, scene=scene, calibration=calibration, hall=hall,
                                             client=client, log_dir=log_dir)
        B = self.magnet.get_field(1).B_predicted_T
        self._set_point = FieldVector(x=float(B[0]), y=float(B[1]), z=float(B[2]))
        for pname, names in _SETPOINTS.items():
            self.add_parameter(pname, get_cmd=lambda n=names: self._get_setpoint(n),
                               set_cmd=lambda v, n=names: self._set_setpoint(n, v),
                               unit=_UNITS.get(pname, "T"), vals=Anything() if len(names) > 1 else
                               Numbers(*_RANGES.get(names[0], (-np.inf, np.inf))))
        if self.magnet.hall is not None:
            for pname, names in _SETPOINTS.items():
                self.add_parameter(f"{pname}_measured", get_cmd=lambda n=names: self._get_measured(n),
                                   unit=_UNITS.get(pname, "T"))
        self.add_parameter("block_during_ramp", set_cmd=None, initial_value=True, vals=Bool())
        # no NV axis, no angle: a snapshot reads the cache (None until an axis is set) instead of failing
        self.add_parameter("nv_theta", unit="deg", get_cmd=lambda: self._get_nv()[0],
                           set_cmd=lambda v: self._set_nv(theta=v), vals=Numbers(0, 180), snapshot_get=False)
        self.add_parameter("nv_phi", unit="deg", get_cmd=lambda: self._get_nv()[1],
                           set_cmd=lambda v: self._set_nv(phi=v), vals=Numbers(-360, 360), snapshot_get=False)
        self.add_parameter("field_limit", unit="T", get_cmd=lambda: self.magnet.field_limits.max_T)
        self.add_parameter("joints", unit="rad", get_cmd=self.magnet.joints, snapshot_value=True)
        self.add_parameter("field_predicted", unit="T",
                           get_cmd=lambda: self.magnet.twin.state(self.magnet.joints()).B_sensor)
        self._refresh_caches()

    def get_idn(self) -> dict[str, str | None]:
        from twin._version import __version__

        return {"vendor": "magtwin", "model": f"Niryo Ned2 vector magnet ({self.magnet.robot.name})",
                "serial": None, "firmware": __version__}

    # --- setpoints ------------------------------------------------------------------------------------------
    def _get_setpoint(self, names):
        values = [float(v) for v in self._set_point.get_components(*names)]
        return values[0] if len(values) == 1 else values

    def _set_setpoint(self, names, values) -> None:
        kwargs = dict(zip(names, np.atleast_1d(np.asarray(values, float))))
        if len(kwargs) != len(names) or np.size(values) != len(names):
            raise ValueError(f"{'/'.join(names)} takes {len(names)} values, got {values!r}")
        for key, value in kwargs.items():
            lo, hi = _RANGES.get(key, (-np.inf, np.inf))
            if not (np.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{key} must be a finite number in [{lo}, {hi}], got {value!r}")
        point = FieldVector()
        point.copy(self._set_point)
        if len(names) == 3:
            point.set_vector(**kwargs)
        else:
            point.set_component(**kwargs)
        self._go(point)

    def _go(self, point: FieldVector) -> None:
        B = np.array(point.get_components("x", "y", "z"), float)
        self.magnet.set_field(B, "sensor", wait=bool(self.block_during_ramp()))
        self._set_point = point  # only once the magnet accepted it
        self._refresh_caches()

    def _refresh_caches(self) -> None:
        """Every parameter's cached value (what ``snapshot(update=False)`` and a dataset's metadata store) from the
        state after a setter: each coordinate system of the setpoint, the NV angles, the joints, the prediction
        (the AMI430 3D driver's behaviour). Called after every set and when a ramp ends."""
        for pname, names in _SETPOINTS.items():
            self.parameters[pname].cache.set(self._get_setpoint(names))
        if self.magnet._nv_rotation is not None:
            theta, phi = self._get_nv()
            self.nv_theta.cache.set(theta)
            self.nv_phi.cache.set(phi)
        if not self.magnet.is_ramping():
            self.joints.cache.set(self.magnet.joints())
            self.field_predicted.cache.set(self.field_predicted.get_raw())

    def _get_measured(self, names):
        B = self.magnet.get_field().B_measured_T
        vector = FieldVector(x=float(B[0]), y=float(B[1]), z=float(B[2]))
        values = [float(v) for v in vector.get_components(*names)]
        return values[0] if len(values) == 1 else values

    # --- relative to the NV axis ----------------------------------------------------------------------------
    def set_nv_axis(self, axis=None, **kwargs) -> np.ndarray:
        """The NV axis (sensor frame) for ``nv_theta`` / ``nv_phi``: see ``VectorMagnet.set_nv_axis``."""
        axis = self.magnet.set_nv_axis(axis, **kwargs)
        self._refresh_caches()
        return axis

    def _nv_rotation(self) -> np.ndarray:
        if self.magnet._nv_rotation is None:
            raise ValueError("nv_theta / nv_phi need the NV axis first: set_nv_axis(...)")
        return self.magnet._nv_rotation

    def _get_nv(self) -> tuple[float, float]:
        B = self._nv_rotation().T @ np.array(self._set_point.get_components("x", "y", "z"), float)
        v = FieldVector(x=float(B[0]), y=float(B[1]), z=float(B[2]))
        return float(v.get_components("theta")[0]), float(v.get_components("phi")[0])

    def _set_nv(self, theta: float | None = None, phi: float | None = None) -> None:
        now_theta, now_phi = self._get_nv()
        r = float(self._set_point.get_components("r")[0])
        local = FieldVector(r=r, theta=now_theta if theta is None else theta, phi=now_phi if phi is None else phi)
        B = self._nv_rotation() @ np.array(local.get_components("x", "y", "z"), float)
        self._go(FieldVector(x=float(B[0]), y=float(B[1]), z=float(B[2])))

    # --- ramping --------------------------------------------------------------------------------------------
    def is_ramping(self) -> bool:
        ramping = self.magnet.is_ramping()
        if not ramping:
            self._refresh_caches()
        return ramping

    def wait_while_ramping(self, timeout_s: float | None = None) -> None:
        self.magnet.wait(timeout_s)
        self._refresh_caches()

    def close(self) -> None:
        """Close the vector magnet and free the instrument's name. Unlike QCoDeS's own ``close`` the parameters
        stay: using one afterwards raises the vector magnet's one-line error ("closed"), not an AttributeError
        from a stripped instance. Closing twice is harmless."""
        if getattr(self, "magnet", None) is not None:
            self.magnet.close()
        self.remove_instance(self)
