"""``magtwin.track``: follow a tumbling NV (a nanodiamond turning in a cell) with the field (docs/nv.md section 7).

Each step: the particle filter (``calibration.nv.tracker``) chooses the next field (along its estimate, or off
it when that teaches more), the ``VectorMagnet`` designs a free pose and moves the arm through the safety gate,
the lab measures the two ODMR lines at that field (``measure_lines(B_T) -> (nu1_Hz, nu2_Hz, sigma_Hz)``), and
the filter updates. Every step goes into an append-only, fsynced log. Fields and axes are in the sensor frame,
tesla; times in seconds from the start.

On the simulated bench (``SimODMR``) the NV turns by rotational diffusion (``calibration.nv.motion``), the clock
is the simulated arm's time plus the ODMR time, and two baselines run against the same NV: align once and hold,
and re-fit the axis from scratch (a few probe fields, ``fit_nv_axis``) before each re-alignment.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from bridge.motion import PathRefused
from bridge.runs.log import RunLogError
from calibration.errors import DataError
from calibration.nv.axis import fit_nv_axis
from calibration.nv.tracker import AxisTracker
from magtwin.instrument.vector_magnet import FieldUnreachable
from twin.core.errors import ConfigError
from twin.core.rotations import cone_directions

TRACKER_WEIGHT = 2.0  # the uncertainty's weight against the angle spent now (docs/nv.md section 7)
STEP_S_GUESS = 3.0  # a step's time (move and ODMR) for the filter's horizon
MOVE_COST = 0.1  # rad of score per rad of field turn (docs/nv.md section 7)
MAGNITUDE_STEPS = 4  # field magnitudes tried, from the top of the range down
REFIT_PROBES = 4  # probe fields per fresh fit of the re-fit baseline
REFIT_PROBE_RAD = math.radians(10.0)
REFIT_HOLD = 4  # aligned measurements between two fresh fits


@dataclass
class TrackStep:
    """One step of a tracking run.

    Attributes
    ----------
    t_move_s, t_field_s, t_end_s : float
        When the move began, the field was there, and the ODMR ended (s).
    B_T : ndarray, shape (3,)
        The field set, sensor frame (T).
    nu_Hz : ndarray, shape (2,), or None
        The measured lines.
    estimate : ndarray, shape (3,)
        The axis estimate after the step.
    cone_rad : float
        Its 1-sigma cone.
    true_axis : ndarray, shape (3,), or None
        The simulated NV's axis (a simulation only).
    """
    t_move_s: float  # the move to this field began
    t_field_s: float  # the field was there: the ODMR began
    t_end_s: float  # the ODMR ended
    B_T: np.ndarray  # the field during the ODMR (the twin's at the arm's joints), sensor frame
    nu_Hz: np.ndarray | None  # the measured lines (None: not measured, the hold baseline)
    estimate: np.ndarray  # the axis estimate after this step
    cone_rad: float  # its radial RMS cone
    true_axis: np.ndarray | None = None  # at the ODMR's midpoint (simulated bench)


@dataclass
class TrackRun:
    """A tracking run.

    Attributes
    ----------
    strategy : str
        ``tracker``, ``hold`` or ``refit``.
    steps : list of TrackStep
        Every step, in order.
    skipped : list of str
        Why each candidate field was passed over although it had a free pose: no path from the arm's pose to it
        passed the safety gate (``bridge.motion.PathRefused``); the next candidate was set instead.
    """
    strategy: str
    steps: list[TrackStep]
    skipped: list[str] = field(default_factory=list)  # candidate fields whose every path the gate refused


def arm_clock_s(robot) -> float:
    """The arm's own clock (s): the simulated arm's time spent moving and settling; for a real or emulated arm,
    whose moves take real time, the wall clock."""
    return robot.sim_time_s if hasattr(robot, "sim_time_s") else time.monotonic()


class WallClock:
    def __init__(self):
        self.t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self.t0


def checked_lines(out) -> tuple[np.ndarray, float]:
    """``measure_lines``'s answer as (lines (2,), sigma); DataError for anything but two finite lines and a
    positive sigma, in Hz."""
    try:
        nu1, nu2, sigma = (float(x) for x in out)
    except (TypeError, ValueError):
        raise DataError(f"measure_lines must return (nu1_Hz, nu2_Hz, sigma_Hz), got {out!r:.80}") from None
    if not (all(math.isfinite(x) for x in (nu1, nu2, sigma)) and 0 < nu1 <= nu2 < 2e10 and 0 < sigma < 1e9):
        raise DataError(f"measure_lines gave nu1={nu1:g}, nu2={nu2:g}, sigma={sigma:g}: need finite lines "
                        f"between 0 and 20 GHz with nu1 <= nu2 and 0 < sigma < 1 GHz, in Hz")
    return np.array([nu1, nu2]), sigma


def field_magnitudes(field_range_T) -> np.ndarray:
    lo, hi = field_range_T
    return np.linspace(hi, lo, MAGNITUDE_STEPS) if hi > lo else np.array([hi])


def set_first_reachable(magnet, directions, magnitudes, skipped: list | None = None) -> np.ndarray:
    """Put the first reachable of the directions (best first; each also as its opposite, the same NV axis) on
    the sensor at the largest magnitude that has a free pose and a path there the safety gate passes; the field
    there (sensor frame, T). A candidate whose every path the gate refused (nothing moved) is passed over, and
    why is appended to ``skipped``."""
    for d in directions:
        for sign in (1.0, -1.0):
            for F in magnitudes:
                try:
                    return magnet.set_field(sign * d * F).B_predicted_T
                except (FieldUnreachable, ConfigError):
                    continue
                except PathRefused as err:
                    if skipped is not None:
                        skipped.append(str(err))
    raise FieldUnreachable("no candidate field along or near the NV estimate has a free pose in this scene")


def _tracker(steps: list[TrackStep], axis0, sigma0_rad: float, D_rad2_per_s: float, seed: int):
    """The filter at the start, or where a resumed run's last step left it (its own seed stream)."""
    if steps:
        axis0, sigma0_rad = steps[-1].estimate, max(steps[-1].cone_rad / math.sqrt(2), 1e-4)
    return AxisTracker(axis0, sigma0_rad, D_rad2_per_s, 0.2e6, seed=[seed, len(steps)] if steps else seed)


def track(magnet, measure_lines, *, axis0, duration_s: float, D_rad2_per_s: float, field_range_T=(5e-3, 20e-3),
          sigma0_rad: float = math.radians(1.0), seed: int = 0, clock=None, log=None, truth=None,
          resume: list[TrackStep] = (), skipped: list | None = None) -> TrackRun:
    """Follow a tumbling NV with the field.

    Parameters
    ----------
    magnet : VectorMagnet
        The instrument.
    measure_lines : callable
        ``measure_lines(B_T) -> (nu1_Hz, nu2_Hz, sigma_Hz)``: your ODMR at the field set.
    axis0 : array_like, shape (3,)
        The axis at the start (sensor frame; e.g. ``fit_nv_axis(...).axis``).
    duration_s : float
        How long to follow (s).
    D_rad2_per_s : float
        The rotational diffusion the filter assumes.
    field_range_T : tuple of 2 float
        The field magnitudes the tracker may choose (T).
    sigma0_rad : float
        The start's 1-sigma.
    seed : int
        Of the filter.
    clock : object, optional
        With ``now()`` (default: wall time from the call).
    log : RunLog, optional
        Where each step is logged.
    truth : callable, optional
        ``truth(t) -> axis`` of a simulated NV.
    resume : list of TrackStep
        The steps of an interrupted run (``steps_from_records``).
    skipped : list, optional
        Where the candidates passed over are said (``set_first_reachable``); the run's own list by default.

    Returns
    -------
    TrackRun
        Every step.
    """
    skipped = [] if skipped is None else skipped
    steps = list(resume)
    tracker = _tracker(steps, axis0, sigma0_rad, D_rad2_per_s, seed)
    clock = clock or WallClock()
    magnitudes = field_magnitudes(field_range_T)
    t_filter = (steps[-1].t_field_s + steps[-1].t_end_s) / 2 if steps else clock.now()
    while clock.now() < duration_s:
        t_move = clock.now()
        B = _next_field(magnet, tracker, magnitudes, None if not steps else steps[-1].B_T, skipped)
        t_field = clock.now()
        nu, sigma = checked_lines(measure_lines(B))
        t_end = clock.now()
        tracker.predict((t_field + t_end) / 2 - t_filter)
        t_filter = (t_field + t_end) / 2
        tracker.sigma_Hz = sigma
        tracker.update(B, nu)
        step = TrackStep(t_move, t_field, t_end, B, nu, tracker.estimate, tracker.cone_rms_rad,
                         None if truth is None else truth(t_filter))
        steps.append(step)
        _log_step(log, "track", step)
    return TrackRun("track", steps, skipped)


def _next_field(magnet, tracker, magnitudes, B_now, skipped=None) -> np.ndarray:
    """The tracker's choice, set on the sensor: the candidate with the least score plus a move cost
    (``MOVE_COST`` per radian from the field now: a move costs time in which nothing is measured); staying
    (measuring again at the field now, no move) is a candidate too."""
    dirs = tracker.candidate_directions()
    if B_now is not None:
        now = B_now / np.linalg.norm(B_now)
        dirs = np.vstack([dirs, now if now @ tracker.estimate >= 0 else -now])
    score = tracker.score(dirs, magnitudes[0], TRACKER_WEIGHT * tracker.horizon(STEP_S_GUESS))
    if B_now is not None:
        score += MOVE_COST * np.arccos(np.clip(np.abs(dirs @ dirs[-1]), 0, 1))
        if int(np.argmin(score)) == len(dirs) - 1:
            return B_now
        # the magnitude now first: changing it moves the magnet along its axis, often onto another branch
        now_T = float(np.linalg.norm(B_now))
        magnitudes = [now_T, *(m for m in magnitudes if abs(m - now_T) > 1e-4)]
    return set_first_reachable(magnet, dirs[np.argsort(score)], magnitudes, skipped)


def steps_from_records(records: list[dict], strategy: str) -> list[TrackStep]:
    """The logged steps of one strategy, in order: what ``track(..., resume=...)`` goes on from.

    Parameters
    ----------
    records : list of dict
        A track log's records (``bridge.runs.log.read_records`` of ``track.jsonl``).
    strategy : {"track", "hold", "refit"}
        Whose steps.

    Returns
    -------
    list of TrackStep
        The steps as they were logged.

    Raises
    ------
    RunLogError
        Naming the record when one is not a step this code wrote (missing keys, text where numbers belong,
        wrong lengths).
    """
    steps = []
    for number, r in enumerate(records, 1):
        if r.get("type") == "step" and r.get("strategy") == strategy:
            try:
                steps.append(_step(r))
            except (KeyError, TypeError, ValueError) as err:
                raise RunLogError(f"record {number} of the track log is not a step magtwin wrote ({type(err).__name__}: "
                                  f"{err}): not resuming from it") from None
    return steps


def _number(x) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise TypeError(f"{x!r:.40} is not a number")
    return float(x)


def _step(r: dict) -> TrackStep:
    def vec(x, scale=1.0, n=3, optional=True):
        if x is None and optional:
            return None
        if not isinstance(x, list) or len(x) != n:
            raise ValueError(f"expected a list of {n} numbers, got {x!r:.60}")
        v = np.array([_number(e) for e in x]) * scale
        if not np.all(np.isfinite(v)):
            raise ValueError(f"expected {n} finite numbers, got {x!r:.60}")
        return v

    times = [_number(r[k]) for k in ("t_move_s", "t_field_s", "t_end_s")]
    cone = _number(r["cone_deg"])
    if not all(math.isfinite(t) and t >= 0 for t in times) or not math.isfinite(cone):
        raise ValueError(f"times and cone must be finite numbers, got {times + [cone]}")
    return TrackStep(*times, vec(r["B_mT"], 1e-3, optional=False), vec(r["nu_MHz"], 1e6, 2),
                     vec(r["estimate"], optional=False), math.radians(cone), vec(r["true_axis"]))


def _log_step(log, strategy: str, s: TrackStep) -> None:
    if log is not None:
        log.append({"type": "step", "strategy": strategy, "t_move_s": s.t_move_s, "t_field_s": s.t_field_s,
                    "t_end_s": s.t_end_s, "B_mT": (s.B_T * 1e3).tolist(),
                    "nu_MHz": None if s.nu_Hz is None else (s.nu_Hz / 1e6).tolist(),
                    "estimate": s.estimate.tolist(), "cone_deg": math.degrees(s.cone_rad),
                    "true_axis": None if s.true_axis is None else s.true_axis.tolist()})


def hold(magnet, *, axis0, duration_s: float, field_range_T, clock, truth=None, log=None, resume=(),
         skipped: list | None = None) -> TrackRun:
    """The baseline: align once along ``axis0`` and stay."""
    skipped = [] if skipped is None else skipped
    if resume:
        return TrackRun("hold", list(resume), skipped)
    t0 = clock.now()
    B = set_first_reachable(magnet, [np.asarray(axis0, float)], field_magnitudes(field_range_T), skipped)
    t1 = clock.now()
    step = TrackStep(t0, t1, max(duration_s, t1), B, None, np.asarray(axis0, float), 0.0,
                     None if truth is None else truth(duration_s))
    _log_step(log, "hold", step)
    return TrackRun("hold", [step], skipped)


def refit(magnet, measure_lines, *, axis0, duration_s: float, field_range_T, clock, truth=None, log=None,
          resume=(), skipped: list | None = None) -> TrackRun:
    """The baseline without memory: ``REFIT_PROBES`` probe fields around the last fit, a fresh ``fit_nv_axis``
    from those alone, then ``REFIT_HOLD`` measurements along it; again until the time is up (a resumed run
    starts a new cycle around its last fit)."""
    skipped = [] if skipped is None else skipped
    steps = list(resume)
    magnitudes = field_magnitudes(field_range_T)
    axis = steps[-1].estimate if steps else np.asarray(axis0, float)
    measured = dict(magnet=magnet, measure_lines=measure_lines, magnitudes=magnitudes, clock=clock, truth=truth,
                    log=log, skipped=skipped)
    azimuths = np.arange(REFIT_PROBES) * 2 * np.pi / REFIT_PROBES
    while clock.now() < duration_s:
        probes = []
        for d in cone_directions(axis, REFIT_PROBE_RAD, azimuths):
            if clock.now() >= duration_s:
                break
            probes.append(_measured_step(dirs=[d], estimate=axis, **measured))
        steps += probes
        if len(probes) < REFIT_PROBES:
            break
        fit = fit_nv_axis(np.array([s.B_T for s in probes]), np.array([s.nu_Hz for s in probes]))
        axis = fit.axis if fit.axis @ axis >= 0 else -fit.axis
        for _ in range(REFIT_HOLD):
            if clock.now() >= duration_s:
                break
            steps.append(_measured_step(dirs=[axis], estimate=axis, **measured))
    return TrackRun("refit", steps, skipped)


def _measured_step(magnet, measure_lines, dirs, magnitudes, clock, estimate, truth, log, skipped) -> TrackStep:
    t_move = clock.now()
    B = set_first_reachable(magnet, dirs, magnitudes, skipped)
    t_field = clock.now()
    nu, _ = checked_lines(measure_lines(B))
    t_end = clock.now()
    step = TrackStep(t_move, t_field, t_end, B, nu, estimate, 0.0, None if truth is None else truth((t_field + t_end) / 2))
    _log_step(log, "refit", step)
    return step


def field_to_axis_deg(run: TrackRun, truth, duration_s: float, dt_s: float = 0.1) -> np.ndarray:
    """The angle (deg) between the field and the true axis on a grid of times over [0, duration_s): a step's
    field counts from the end of its move (during a move, the previous field; before the first, the first)."""
    t = np.arange(0.0, duration_s, dt_s)
    starts = np.array([s.t_field_s for s in run.steps])
    k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(run.steps) - 1)
    B = np.array([run.steps[i].B_T for i in k])
    n = np.array([truth(x) for x in t])
    c = np.abs(np.sum(B * n, axis=1)) / np.linalg.norm(B, axis=1)
    return np.degrees(np.arccos(np.clip(c, 0, 1)))


def cone_coverage(run: TrackRun) -> float:
    """The fraction of steps whose true axis lies within twice the reported radial RMS cone."""
    ok = [math.degrees(math.acos(min(1.0, abs(float(s.estimate @ s.true_axis))))) <= 2 * math.degrees(s.cone_rad)
          for s in run.steps if s.true_axis is not None]
    return float(np.mean(ok)) if ok else float("nan")
