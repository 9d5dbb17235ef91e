"""``magtwin track`` on the simulated bench: a hidden NV tumbling by rotational diffusion, simulated ODMR, the
tracker and its two baselines against the same NV, the report (docs/nv.md section 7)."""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.links.clients import DEFAULT_CLIENT
from bridge.runs.log import RunLog, inputs_digest, next_attempt_dir, open_resumable_folder
from calibration.calfile import apply_calibration, load_calibration
from calibration.nv.motion import RotatingNV, diffuse
from calibration.nv.tracker import lines_at
from magtwin.instrument.vector_magnet import VectorMagnet
from magtwin.workflows.tracking import (
    TrackRun,
    arm_clock_s,
    cone_coverage,
    field_magnitudes,
    field_to_axis_deg,
    hold,
    refit,
    set_first_reachable,
    steps_from_records,
    track,
)
from twin.bench.setup import Setup
from twin.bench.setup_file import SetupOptions, build_setup
from twin.core.errors import ConfigError
from twin.core.io import write_json
from twin.field.targets import direction
from twin.model.recording import Recorder
from twin.model.twin import Twin

SPEED = 0.5  # of the arm's maximum joint speed: the bridge's cap
DEFAULT_AXIS_DEG = (50.0, 40.0)  # alpha_y, alpha_z of the hidden NV at the start (inside the confocal octant)



class SimODMR:
    """The simulated bench's ODMR and clock: the lines of the rotating NV at the field (sensor frame) at the
    measurement's midpoint, with Gaussian noise; time is the simulated arm's plus the ODMR's."""

    def __init__(self, nv, robot, odmr_s: float, noise_Hz: float, seed: int):
        self.nv, self.robot, self.odmr_s, self.noise_Hz = nv, robot, odmr_s, noise_Hz
        self.rng = np.random.default_rng(seed)
        self.start()

    def start(self, at_s: float = 0.0) -> None:
        """The clock reads ``at_s`` now (a resumed run goes on from where its log ends)."""
        self._t0, self._odmr_total = arm_clock_s(self.robot), at_s

    def now(self) -> float:
        return arm_clock_s(self.robot) - self._t0 + self._odmr_total

    def __call__(self, B_T):
        n = self.nv.axis_at(self.now() + self.odmr_s / 2)
        nu = np.sort(lines_at(B_T, n[None])[0] + self.rng.normal(0, self.noise_Hz, 2))
        self._odmr_total += self.odmr_s
        return float(nu[0]), float(nu[1]), self.noise_Hz


@dataclass
class TrackBench:
    scene: str
    D_rad2_per_s: float
    duration_s: float
    odmr_s: float = 2.0
    noise_Hz: float = 0.2e6
    field_range_T: tuple = (5e-3, 20e-3)
    seed: int = 0
    axis_deg: tuple = DEFAULT_AXIS_DEG
    robot: str = "sim"
    client: str = DEFAULT_CLIENT
    setup_file: str = ""  # a setup .toml (e.g. magtwin place's best_setup.toml): base pose and magnet; scene wins
    calibration: str = ""  # a cal.toml applied to the twin the tracker designs with
    motion: str = "smooth"  # the VectorMagnet's ("stops": the benchmark's rest-to-rest baseline)

    def __post_init__(self) -> None:
        if self.odmr_s > self.duration_s:
            raise ConfigError(f"--odmr-s {self.odmr_s:g} is longer than --duration-s {self.duration_s:g}: not one "
                              f"ODMR measurement fits in the run")
        lo, hi = self.field_range_T
        if lo > hi:
            raise ConfigError(f"--field-range-mT {lo * 1e3:g} {hi * 1e3:g}: give LO <= HI")

    def setup(self):
        """The bench's Setup: the setup file's with ``scene`` over it (or the scene alone), calibrated when a
        calibration is given."""
        setup = (build_setup(SetupOptions(setup_file=self.setup_file, scene=self.scene))[0] if self.setup_file
                 else Setup(scene=self.scene))
        return apply_calibration(setup, load_calibration(self.calibration)) if self.calibration else setup


def run_strategies(bench: TrackBench, out: Path, log, resumed: dict | None = None) -> dict[str, tuple[TrackRun, np.ndarray]]:
    """The tracker, hold and re-fit against one NV path; per strategy its run and field-to-axis angles (deg).
    ``resumed``: per strategy the steps an interrupted run logged; a finished strategy is not run again."""
    true0 = direction(*np.radians(bench.axis_deg))
    nv = RotatingNV(true0, bench.D_rad2_per_s, bench.duration_s + 60, seed=bench.seed)
    # the start: an axis fitted to 1 deg (1-sigma per component), as from ``magtwin nv fit``
    axis0 = diffuse(true0[None], math.radians(1.0) ** 2 / 2, 1.0, np.random.default_rng(bench.seed + 1))[0]
    kw = dict(axis0=axis0, duration_s=bench.duration_s, field_range_T=bench.field_range_T, truth=nv.axis_at,
              log=log)
    out_runs = {}
    for name in ("track", "hold", "refit"):
        done = (resumed or {}).get(name, [])
        if done and (name == "hold" or done[-1].t_end_s >= bench.duration_s):
            run = TrackRun(name, done)
        else:
            run = _run_one(bench, name, nv, done, out, dict(kw, axis0=done[-1].estimate if done else axis0))
        out_runs[name] = (run, field_to_axis_deg(run, nv.axis_at, bench.duration_s))
    return out_runs


def _run_one(bench: TrackBench, name: str, nv, done: list, out: Path, kw: dict) -> TrackRun:
    """One strategy on a fresh arm, from the start or from the end of its logged steps."""
    with VectorMagnet(bench.robot, setup=bench.setup(), client=bench.client, speed=SPEED, prefer="travel",
                      log_dir=next_attempt_dir(out / f"session_{name}"), motion=bench.motion) as vm:
        odmr = SimODMR(nv, vm.robot, bench.odmr_s, bench.noise_Hz, [bench.seed + 2, len(done)] if done else bench.seed + 2)
        skipped = SkipLog(kw["log"], name)
        # where every strategy starts, before the clock: along its estimate, as strong as it goes
        set_first_reachable(vm, [kw["axis0"]], field_magnitudes(bench.field_range_T), skipped)
        odmr.start(done[-1].t_end_s if done else 0.0)
        if name == "track":
            return track(vm, odmr, D_rad2_per_s=bench.D_rad2_per_s, seed=bench.seed, clock=odmr, resume=done,
                         skipped=skipped, **kw)
        if name == "hold":
            return hold(vm, clock=odmr, skipped=skipped, **kw)
        return refit(vm, odmr, clock=odmr, resume=done, skipped=skipped, **kw)


class SkipLog(list):
    """The candidate fields a strategy passed over (no path to them passed the gate; ``set_first_reachable``),
    each also a ``skipped`` record in the track log."""

    def __init__(self, log, strategy: str):
        super().__init__()
        self.log, self.strategy = log, strategy

    def append(self, reason: str) -> None:
        super().append(reason)
        if self.log is not None:
            self.log.append({"type": "skipped", "strategy": self.strategy, "reason": reason})


def small_turn_moves(steps, max_turn_deg: float = 5.0) -> list[float]:
    """The move times (command to the settled arm, s) of the steps whose field turned by a little (at most
    ``max_turn_deg``, and at all) from the step before at the same magnitude (within 1 %): a tracking step."""
    from twin.core.rotations import angle_between

    out = []
    for a, b in zip(steps[:-1], steps[1:]):
        turn = float(np.degrees(angle_between(a.B_T, b.B_T)))
        same = abs(np.linalg.norm(b.B_T) / np.linalg.norm(a.B_T) - 1) < 0.01
        if 0 < turn <= max_turn_deg and same:
            out.append(b.t_field_s - b.t_move_s)
    return out


def track_summary(bench: TrackBench, runs: dict) -> dict:
    """The interface keys (``mean_angle_deg``, ``p95_angle_deg``, ``hold_mean_angle_deg``,
    ``refit_mean_angle_deg``, ``cone_coverage_2sigma``) and what else a report needs."""
    track_run, a = runs["track"]
    field_mT = [float(np.linalg.norm(s.B_T) * 1e3) for s in track_run.steps]
    moves = [s.t_field_s - s.t_move_s for s in track_run.steps]
    small = small_turn_moves(track_run.steps)
    return {"mean_angle_deg": float(a.mean()), "p95_angle_deg": float(np.percentile(a, 95)),
            "hold_mean_angle_deg": float(runs["hold"][1].mean()),
            "hold_p95_angle_deg": float(np.percentile(runs["hold"][1], 95)),
            "refit_mean_angle_deg": float(runs["refit"][1].mean()),
            "refit_p95_angle_deg": float(np.percentile(runs["refit"][1], 95)),
            "cone_coverage_2sigma": cone_coverage(track_run),
            "improvement_over_hold": float(runs["hold"][1].mean() / a.mean()),
            "n_steps": len(track_run.steps), "field_mT_median": float(np.median(field_mT)),
            "skipped": {name: len(run.skipped) for name, (run, _) in runs.items()},
            "move_s_median": float(np.median(moves)),
            "move_s_median_small_turns": float(np.median(small)) if small else None, "n_small_turns": len(small),
            "scene": bench.scene,
            "diffusion_deg2_per_s": math.degrees(math.degrees(bench.D_rad2_per_s)), "duration_s": bench.duration_s,
            "odmr_s": bench.odmr_s, "odmr_noise_MHz": bench.noise_Hz / 1e6,
            "field_mT": [x * 1e3 for x in bench.field_range_T], "seed": bench.seed,
            "rms_diffusion_deg_per_min": math.degrees(math.sqrt(4 * bench.D_rad2_per_s * 60))}


def track_figure(runs: dict, path: Path, title: str) -> Path:
    """The angle between the field and the true axis over time, the three strategies; and the tracker's
    estimate error against its reported 2-sigma cone."""
    from matplotlib.figure import Figure

    from twin.studies.figures import save_figure

    fig = Figure(figsize=(11, 7), constrained_layout=True)
    top, bottom = fig.subplots(2, 1, sharex=True)
    for name, (run, a) in runs.items():
        t = np.arange(len(a)) * 0.1
        top.plot(t, a, lw=1, label=f"{name}: mean {a.mean():.2f} deg, p95 {np.percentile(a, 95):.2f}")
    top.set_ylabel("field to true NV axis (deg)")
    top.legend(fontsize=8)
    steps = runs["track"][0].steps
    t = [s.t_end_s for s in steps]
    err = [math.degrees(math.acos(min(1.0, abs(float(s.estimate @ s.true_axis))))) for s in steps]
    bottom.plot(t, err, lw=1, label="tracker: estimate to true axis")
    bottom.plot(t, [2 * math.degrees(s.cone_rad) for s in steps], lw=1, label="reported 2-sigma cone")
    bottom.set_xlabel("time (s)")
    bottom.set_ylabel("deg")
    bottom.legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


def check_bench(bench: TrackBench) -> None:
    """ConfigError in one line for numbers a tracking run cannot take."""
    checks = [(0 <= bench.D_rad2_per_s <= math.radians(math.radians(100)), "--diffusion-deg2-per-s must be 0-100"),
              (1 <= bench.duration_s <= 86_400, "--duration-s must be 1-86400 s"),
              (0.01 <= bench.odmr_s <= 600, "--odmr-s must be 0.01-600 s"),
              (1e3 <= bench.noise_Hz <= 100e6, "--odmr-noise-MHz must be 0.001-100 MHz"),
              (0.5e-3 <= bench.field_range_T[0] <= bench.field_range_T[1] <= 100e-3,
               "--field-mT needs 0.5 <= LO <= HI <= 100 mT")]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)


class _StepProgress:
    """The track log, and a bar per strategy over its simulated seconds, moved by each step it logs."""

    def __init__(self, log, duration_s: float):
        self.log, self.duration_s, self.bar, self.strategy = log, duration_s, None, None

    def append(self, record: dict) -> None:
        self.log.append(record)
        if record.get("type") != "step":
            return
        if record["strategy"] != self.strategy:
            self.close()
            from twin.core.progress import Progress

            self.strategy, self.bar = record["strategy"], Progress(f"track: {record['strategy']}",
                                                                    int(math.ceil(self.duration_s)))
        self.bar(int(min(record["t_end_s"], self.duration_s)))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.done()
        self.bar = None


def run_track(bench: TrackBench, out, rerun=None, resume: bool = False, progress: bool = False) -> tuple[dict, list]:
    """The tracker and its baselines on the simulated bench: ``(summary, notes)``. ``out`` gets track.jsonl
    (every step, append-only and fsynced, as it happens), each strategy's session log, and at the end track.json,
    track.png and track.rrd. ``resume``: go on with the log an interrupted run left in ``out`` (refused for
    other arguments). ``progress``: a bar per strategy on stderr."""
    check_bench(bench)
    out = Path(out)
    header = _header(bench)
    records = open_resumable_folder(out, "track.jsonl", "track", header["inputs_sha256"], resume)
    with RunLog(out / "track.jsonl") as log:
        if not records:
            log.append(header)
        resumed = {name: steps_from_records(records, name) for name in ("track", "hold", "refit")}
        shown = _StepProgress(log, bench.duration_s) if progress else log
        try:
            runs = run_strategies(bench, out, shown, resumed)
        finally:
            if progress:
                shown.close()
    summary = track_summary(bench, runs) | {"resumed_steps": sum(len(v) for v in resumed.values())}
    track_figure(runs, out / "track.png", f"{bench.scene}: D = {summary['diffusion_deg2_per_s']:g} deg^2/s, "
                                          f"{bench.duration_s:g} s, ODMR {bench.odmr_s:g} s")
    _record(runs, bench, rerun or out / "track.rrd")
    write_json(out / "track.json", summary)
    notes = [f"resumed after {summary['resumed_steps']} logged steps: a continuation of the same NV path, not the "
             f"uninterrupted run bit for bit (the filter's particles, the ODMR noise stream and the arm restart; "
             f"docs/nv.md section 7)"] if summary["resumed_steps"] else []
    passed_over = sum(summary["skipped"].values())
    if passed_over:
        notes.append(f"{passed_over} candidate field(s) had a free pose but no path there that the safety gate "
                     f"passed: each was passed over for the next candidate (the 'skipped' records of track.jsonl)")
    return summary, notes


def _header(bench: TrackBench) -> dict:
    """The log's first record: the run's arguments and their digest (a resume must give the same)."""
    inputs = {"scene": bench.scene, "D_rad2_per_s": bench.D_rad2_per_s, "duration_s": bench.duration_s,
              "odmr_s": bench.odmr_s, "noise_Hz": bench.noise_Hz, "field_range_T": list(bench.field_range_T),
              "seed": bench.seed, "axis_deg": list(bench.axis_deg), "robot": bench.robot}
    if bench.setup_file:  # (a log made without one keeps its digest)
        inputs["setup_sha256"] = hashlib.sha256(Path(bench.setup_file).read_bytes()).hexdigest()
    return {"type": "track", **inputs, "inputs_sha256": inputs_digest(inputs)}


def _record(runs: dict, bench: TrackBench, target) -> None:
    """The tracker's run in rerun: true and estimated axis, field, cone over time."""
    twin = Twin(bench.setup())
    steps = runs["track"][0].steps
    rec = Recorder(target)
    try:
        rec.log_model(twin)
        rec.log_axis_tracking([s.t_end_s for s in steps], twin.sensor_pos, np.array([s.estimate for s in steps]),
                              np.array([s.cone_rad for s in steps]), np.array([s.B_T for s in steps]),
                              np.array([s.true_axis for s in steps]), twin.sensor_rot)
    finally:
        rec.close()
