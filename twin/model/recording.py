"""rerun recordings of the twin: the robot, the scene, the magnet tool, the sensor, field arrows, the TCP path,
time series of the field and the joints, and maps as images.

Entities: ``world/<body>/<geom>`` (static shapes, each under its body's per-frame transform),
``world/field/{target,predicted,measured}`` (arrows of 2 cm per mT, side by side beside the sensor on the side away
from the magnet, so that the tool hides none of them), ``world/tcp_path``,
``plots/B/{x,y,z}/{predicted,measured}`` (mT), ``plots/joints/joint_i`` (deg), ``maps/<name>`` (images).
Whole trajectories go in with the columnar API (``send_columns``); ``log_frame`` logs one live frame.
Targets: a file (``out.rrd``), ``spawn`` (a viewer), ``connect`` or ``connect=ADDR`` (a running viewer),
``web``, ``web=PORT`` or ``web=HOST:PORT`` (a page for browsers, ``twin.model.web_viewer``).
Uses its own RecordingStream, so nothing leaks into other rerun users in the process.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from twin.core.lazy import lazy_module
from twin.model.web_viewer import WebViewer, analytics_off, check_free, is_web_target, parse_web_target

mujoco = lazy_module("mujoco")

ARROW_M_PER_T = 20.0  # 2 cm per mT: 5 mT is a 10 cm arrow, seen in a view of the whole bench
ARROW_ANCHOR_M = 0.05  # the arrows start this far from the sensor, on the side away from the magnet (not in the tool)
ARROW_GAP_M = 0.02  # target, predicted and measured side by side, so that equal fields are three arrows
ARROW_RADIUS_M = 0.006
FIELD_ARROWS = (("target", 0, [60, 220, 60]), ("predicted", 1, [0, 160, 255]), ("measured", 2, [255, 80, 40]))


def _xyzw(wxyz) -> np.ndarray:
    wxyz = np.asarray(wxyz, float)
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def blueprint(maps: bool = False):
    """The viewer's layout: the twin in 3-D, the field and the joints over time, and the maps panel only once a
    map has been logged (no empty panel)."""
    import rerun.blueprint as rrb

    panels = [rrb.TimeSeriesView(origin="plots/B", name="B at the sensor (mT)"),
              rrb.TimeSeriesView(origin="plots/joints", name="joints (deg)")]
    if maps:
        panels.append(rrb.Spatial2DView(origin="maps", name="maps"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="world", name="twin"), rrb.Vertical(*panels),
                                        column_shares=[3, 2]))


def arrow_origins(sensor_pos, magnet_pos) -> np.ndarray:
    """(3, N, 3) starts of the target, predicted and measured arrows for magnet centres ``magnet_pos`` (N, 3):
    ARROW_ANCHOR_M from the sensor on the side away from the magnet, ARROW_GAP_M apart across that line."""
    away = np.asarray(sensor_pos, float) - np.asarray(magnet_pos, float)
    away /= np.maximum(np.linalg.norm(away, axis=-1, keepdims=True), 1e-12)
    up = np.where(np.abs(away[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    side = np.cross(away, up)
    side /= np.linalg.norm(side, axis=-1, keepdims=True)
    anchor = sensor_pos + ARROW_ANCHOR_M * away
    return np.stack([anchor + (k - 1) * ARROW_GAP_M * side for k in range(3)])


def check_recording_target(target: str | Path) -> str:
    """``target`` if a recording can go there, else ConfigError in one line: checked before any work, so a long
    job does not lose its recording (or its results) at the end. A file must be ``.rrd`` in a folder that exists
    or can be made and is writable; ``spawn``; ``connect`` or ``connect=ADDR`` with an address; ``web[=[HOST:]PORT]``
    with a port free on that address."""
    import os
    import tempfile

    from twin.core.errors import ConfigError

    target = str(target)
    if target == "spawn" or target == "connect" or (target.startswith("connect=") and len(target) > len("connect=")):
        return target
    if is_web_target(target):
        check_free(parse_web_target(target), target)
        return target
    path = Path(target)
    if path.suffix != ".rrd":
        raise ConfigError(f"--rerun {target!r}: give a file ending in .rrd, spawn, connect[=ADDR] or "
                          "web[=[HOST:]PORT]")
    if path.is_dir():
        raise ConfigError(f"--rerun {target}: is a folder; give a file name ending in .rrd")
    blocked = next((a for a in path.parents if a.exists() and not a.is_dir()), None)
    if blocked is not None:
        raise ConfigError(f"--rerun {target}: {blocked} is a file, so the recording cannot go there")
    existing = next(a for a in (path.parent, *path.parent.parents) if a.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"--rerun {target}: no permission to write in {existing}")
    try:  # a real write: permissions say nothing of a read-only or virtual file system (/proc)
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".magtwin-probe.", suffix=".rrd")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ConfigError(f"--rerun {target}: nothing can be written in {existing} ({err.strerror or err})") from None
    return target


HEARTBEAT_S = 1.0  # a watched arm at rest is logged this often
LIVE_FLUSH_S = 0.5  # the batcher's tick: live rows of one entity within it go out as one chunk


def _batching(rr):
    """The stream's batcher: rerun's default thresholds with a LIVE_FLUSH_S tick (a frame reaches the viewer at
    most that much later; far fewer, larger chunks for it to ingest)."""
    from datetime import timedelta

    config = rr.ChunkBatcherConfig.DEFAULT()
    config.flush_tick = timedelta(seconds=LIVE_FLUSH_S)
    return config


class Recorder:
    def __init__(self, target: str | Path, application_id: str = "magtwin"):
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream(application_id, batcher_config=_batching(rr))
        target = str(target)
        self.web = None
        if target == "spawn":
            with analytics_off():  # the viewer it starts sends nothing anywhere
                self.rec.spawn(default_blueprint=blueprint())
        elif is_web_target(target):
            self.web = WebViewer(parse_web_target(target), target)
            self.rec.connect_grpc(self.web.grpc_url, default_blueprint=blueprint())
            self.web.announce()
        elif target.startswith("connect"):
            _, _, addr = target.partition("=")
            self.rec.connect_grpc(addr or "rerun+http://127.0.0.1:9876/proxy", default_blueprint=blueprint())
        else:
            Path(target).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(target, default_blueprint=blueprint())
        self.target = target
        self._frames = 0
        self._maps = False
        self._threads = threading.local()

    # --- static ------------------------------------------------------------------------------------------
    def log_model(self, twin) -> None:
        rr, m = self.rr, twin.model
        for g in range(m.ngeom):
            if m.geom_group[g] > 3:
                continue
            body = m.body(m.geom_bodyid[g]).name or "world"
            name = m.geom(g).name or f"geom_{g}"
            path = f"world/{body}/{name}" if body != "world" else f"world/scene/{name}"
            rgba = (np.clip(m.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
            if m.body_rootid[m.geom_bodyid[g]] != 0:  # the arm and its tool solid (a see-through arm hides nothing
                rgba[3] = 255  # but reads as a ghost), the scene as drawn
            self.rec.log(path, rr.Transform3D(translation=m.geom_pos[g], quaternion=_xyzw(m.geom_quat[g])), static=True)
            shape = self._shape(m, g, rgba)
            if shape is not None:
                self.rec.log(path, shape, static=True)
        self.rec.log("world/sensor", rr.Points3D([twin.sensor_pos], radii=0.004, colors=[255, 220, 0],
                                                 labels=["sensor"]), static=True)

    def _shape(self, m, g, rgba):
        rr, t, s = self.rr, m.geom_type[g], m.geom_size[g]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            return rr.Boxes3D(half_sizes=[s], colors=[rgba], fill_mode="solid")
        if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            return rr.Cylinders3D(lengths=[2 * s[1]], radii=[s[0]], colors=[rgba], fill_mode="solid")
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            return rr.Ellipsoids3D(half_sizes=[[s[0]] * 3], colors=[rgba], fill_mode="solid")
        if t == mujoco.mjtGeom.mjGEOM_MESH:
            mid = m.geom_dataid[g]
            v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
            f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
            return rr.Mesh3D(vertex_positions=m.mesh_vert[v0:v0 + nv], triangle_indices=m.mesh_face[f0:f0 + nf],
                             albedo_factor=rgba)
        return None

    # --- trajectories (columnar) ----------------------------------------------------------------------------
    def log_trajectory(self, twin, Q, times_s=None, *, timeline: str = "step", B_pred_T=None, B_meas_T=None,
                       B_target_T=None) -> None:
        """A whole trajectory of configurations Q (N,6) with optional fields (N,3, sensor frame) in one go."""
        rr = self.rr
        Q = np.atleast_2d(np.asarray(Q, float))
        n = len(Q)
        seq = np.arange(self._frames, self._frames + n)
        self._frames += n
        index = [rr.TimeColumn(timeline, sequence=seq)]
        if times_s is not None:
            index.append(rr.TimeColumn("time", duration=np.asarray(times_s, float)))
        m = twin.model
        bodies, pos, quat, tcp = self._kinematics(twin, Q)
        for i, b in enumerate(bodies):
            self.rec.send_columns(f"world/{m.body(b).name}", indexes=index,
                                  columns=rr.Transform3D.columns(translation=pos[i], quaternion=_xyzw(quat[i])))
        self.rec.log("world/tcp_path", rr.LineStrips3D([tcp], colors=[[80, 200, 255]], radii=0.001))
        for j in range(6):
            self.rec.send_columns(f"plots/joints/joint_{j + 1}", indexes=index,
                                  columns=rr.Scalars.columns(scalars=np.degrees(Q[:, j])))
        origins = arrow_origins(twin.sensor_pos, tcp)
        for name, slot, color in FIELD_ARROWS:
            B = {"target": B_target_T, "predicted": B_pred_T, "measured": B_meas_T}[name]
            if B is None:
                continue
            B_world = np.asarray(B, float) @ twin.sensor_rot.T
            self.rec.send_columns(f"world/field/{name}", indexes=index,
                                  columns=rr.Arrows3D.columns(origins=origins[slot], vectors=B_world * ARROW_M_PER_T,
                                                              colors=np.tile(color, (n, 1)),
                                                              radii=np.full(n, ARROW_RADIUS_M)))
            for c, axis in enumerate("xyz"):
                self.rec.send_columns(f"plots/B/{axis}/{name}", indexes=index,
                                      columns=rr.Scalars.columns(scalars=np.asarray(B)[:, c] * 1e3))

    def _kinematics(self, twin, Q):
        """(bodies, positions (B, N, 3), quaternions w-first (B, N, 4), magnet centres (N, 3)) of the bodies the
        joints move (or that sit on other bodies), at each configuration of Q, on a MjData kept per twin and thread
        (the watch thread and the job's own log frames side by side)."""
        m, kept = twin.model, self._threads.__dict__
        if kept.get("twin") is not twin:
            kept.update(twin=twin, data=mujoco.MjData(m), bodies=sorted(
                {int(m.geom_bodyid[g]) for g in range(m.ngeom)
                 if m.body_dofnum[m.geom_bodyid[g]] > 0 or m.body_parentid[m.geom_bodyid[g]] != 0}))
        d, bodies = kept["data"], kept["bodies"]
        pos, quat, tcp = np.empty((len(bodies), len(Q), 3)), np.empty((len(bodies), len(Q), 4)), np.empty((len(Q), 3))
        for k, q in enumerate(Q):
            d.qpos[twin.assembly.joint_qpos] = q
            mujoco.mj_kinematics(m, d)
            pos[:, k], quat[:, k], tcp[k] = d.xpos[bodies], d.xquat[bodies], d.site_xpos[twin.assembly.magnet_site]
        return bodies, pos, quat, tcp

    def log_frame(self, twin, q, *, B_pred_T=None, B_meas_T=None, B_target_T=None) -> None:
        """One live frame (during run, teach and the emulator's watch): rows through the stream's batcher, which
        sends each entity's rows of one flush tick as one chunk. A viewer ingests a few chunks per tick, not the
        ~20 per frame that columns would be, and so keeps up with the arm (docs/inspection.md section 3)."""
        rr, m = self.rr, twin.model
        q = np.asarray(q, float)
        bodies, pos, quat, tcp = self._kinematics(twin, q[None])
        self.rec.set_time("step", sequence=self._frames)
        self._frames += 1
        for i, b in enumerate(bodies):
            self.rec.log(f"world/{m.body(b).name}", rr.Transform3D(translation=pos[i, 0], quaternion=_xyzw(quat[i, 0])))
        for j in range(6):
            self.rec.log(f"plots/joints/joint_{j + 1}", rr.Scalars(float(np.degrees(q[j]))))
        origins = arrow_origins(twin.sensor_pos, tcp)
        for name, slot, color in FIELD_ARROWS:
            B = {"target": B_target_T, "predicted": B_pred_T, "measured": B_meas_T}[name]
            if B is None:
                continue
            B = np.asarray(B, float)
            self.rec.log(f"world/field/{name}", rr.Arrows3D(origins=origins[slot], vectors=[twin.sensor_rot @ B *
                                                                                        ARROW_M_PER_T],
                                                            colors=[color], radii=ARROW_RADIUS_M))
            for c, axis in enumerate("xyz"):
                self.rec.log(f"plots/B/{axis}/{name}", rr.Scalars(float(B[c] * 1e3)))

    def log_waypoint(self, twin, record: dict, total: int) -> None:
        """One waypoint of a run as it happens (``bridge.runs.run.stop_record``'s keys, mT): the arm at its measured
        joints, the twin's predicted field, the Hall reading and the target as arrows at the sensor, and the run's
        progress (``plots/progress/waypoints_done``, a text line under ``log/run``)."""
        fields = {name: None if record.get(key) is None else np.asarray(record[key], float) * 1e-3
                  for name, key in (("B_pred_T", "B_pred_mT"), ("B_meas_T", "B_meas_mT"))}
        target = record.get("target") or {}
        if target.get("B_target_mT") is not None:
            fields["B_target_T"] = np.asarray(target["B_target_mT"], float) * 1e-3
        self.log_frame(twin, record["q_meas"], **fields)
        self.rec.set_time("step", sequence=self._frames - 1)
        self.rec.log("plots/progress/waypoints_done", self.rr.Scalars(float(record["index"])))
        line = f"waypoint {record['index']} of {total - 1} ({record.get('label', '')})"
        if fields["B_meas_T"] is not None:
            line += f": Hall {np.round(record['B_meas_mT'], 3).tolist()} mT, twin {np.round(record['B_pred_mT'], 3).tolist()} mT"
        self.rec.log("log/run", self.rr.TextLog(line))

    def watch(self, twin, joints, period_s: float = 0.1, field: bool = True) -> threading.Event:
        """Log the arm live from ``joints()`` (a thread-safe callable: a simulated arm's) every ``period_s``
        while it moves, and every HEARTBEAT_S at rest (a viewer sees the arm is still there, not a stalled
        stream), with the twin's field at the sensor (``field``); set the returned event to stop."""
        stop = threading.Event()

        def follow():
            last, logged = None, 0.0
            while not stop.wait(period_s):
                q = np.asarray(joints(), float)
                now = time.monotonic()
                if last is None or np.max(np.abs(q - last)) > 1e-5 or now - logged >= HEARTBEAT_S:
                    self.log_frame(twin, q, B_pred_T=twin.state(q).B_sensor if field else None)
                    last, logged = q, now

        threading.Thread(target=follow, daemon=True, name="rerun-watch").start()
        return stop

    def log_axis_tracking(self, times_s, origin, estimates, cones_rad, fields_T, true_axes=None,
                          frame_rot=np.eye(3)) -> None:
        """An NV axis followed over time (``magtwin track``): at the sensor, arrows of the estimated axis, the
        field and (simulated bench) the true axis, the estimate's uncertainty cone as a circle, and the angles
        as time series (``plots/tracking/*``, deg). Vectors (N,3) in the sensor frame ``frame_rot``."""
        from twin.core.rotations import angle_between, cone_directions

        rr, L = self.rr, 0.03  # arrows 3 cm long
        origin = np.asarray(origin, float)
        for k, t in enumerate(np.asarray(times_s, float)):
            self.rec.set_time("time", duration=float(t))
            est = frame_rot @ estimates[k]
            field = frame_rot @ fields_T[k]
            self.rec.log("world/nv/estimate", rr.Arrows3D(origins=[origin], vectors=[est * L], colors=[[250, 200, 0]]))
            self.rec.log("world/nv/field", rr.Arrows3D(origins=[origin], vectors=[field / np.linalg.norm(field) * L],
                                                        colors=[[0, 160, 255]]))
            self.rec.log("world/nv/cone", rr.LineStrips3D([origin + L * cone_directions(est, cones_rad[k], np.linspace(0, 2 * np.pi, 49))], colors=[[250, 200, 0]]))
            self.rec.log("plots/tracking/cone_deg", rr.Scalars(np.degrees(cones_rad[k])))
            if true_axes is not None:
                true = frame_rot @ true_axes[k]
                self.rec.log("world/nv/true", rr.Arrows3D(origins=[origin], vectors=[true * L], colors=[[60, 220, 60]]))
                self.rec.log("plots/tracking/field_to_axis_deg",
                             rr.Scalars(float(np.degrees(min(angle_between(field, true), angle_between(-field, true))))))

    def log_image(self, name: str, png_path: Path | str) -> None:
        from PIL import Image

        if not self._maps:  # the maps panel appears with the first map
            self._maps = True
            self.rec.send_blueprint(blueprint(maps=True))
        self.rec.log(f"maps/{name}", self.rr.Image(np.asarray(Image.open(png_path).convert("RGB"))), static=True)

    def close(self) -> None:
        """Flush and end the stream. A web viewer keeps serving what was sent until the process ends, or until
        Ctrl-C in ``web_viewer.serve_until_interrupted`` (what the commands call when their job is done)."""
        self.rec.flush()
        self.rec.disconnect()
