"""The twin as a dm_control environment: ``magtwin.env.load(scene, task)`` -> ``dm_env.Environment``.

Built on ``dm_control.rl.control.Environment`` with a ``Physics`` of ours (``TwinPhysics``: the assembled model,
arm, tool, sensor and the field plugin's sensors) and the tasks of this package, one per file:

* ``align``: reach a target field at the sensor (``align.py``);
* ``track``: follow a target field that turns slowly, like a tumbling nanodiamond's axis (``track.py``).

Observations ``qpos`` (rad), ``qvel`` (rad/s), ``B_sensor_T`` and ``B_target_T`` (T, sensor frame); actions are
joint position targets for the arm's position servos (rad), bounded by the planning range; the reward is the
similarity S = exp(-|B - B_target|^2 / (2 (3 mT)^2)) in [0, 1]; an episode ends (discount 0) when the arm comes
within the safety margin of the scene or of itself.

Examples
--------
>>> import magtwin.env                                    # doctest: +SKIP
>>> env = magtwin.env.load("confocal", "align")           # doctest: +SKIP
>>> step = env.reset(); sorted(step.observation)          # doctest: +SKIP
['B_sensor_T', 'B_target_T', 'qpos', 'qvel']
"""
from __future__ import annotations

CONTROL_TIMESTEP_S = 0.04
MAX_TIME_LIMIT_S = 3600.0  # an episode of an hour is 90 000 steps; more is a typo
TASKS = ("align", "track")


def load(scene: str = "confocal", task: str = "align", *, setup=None, time_limit_s: float = 10.0, seed=None,
         **task_kwargs):
    """A ``dm_env.Environment`` for ``task`` in ``scene`` (or a whole ``setup``)."""
    from dm_control.rl import control

    from magtwin.env.physics import TwinPhysics
    from twin.bench.setup import Setup
    from twin.core.errors import ConfigError

    if task not in TASKS:
        raise ConfigError(f"task must be one of {', '.join(TASKS)}, got {task!r}")
    if isinstance(time_limit_s, bool) or not isinstance(time_limit_s, (int, float)) or not (
            0 < time_limit_s <= MAX_TIME_LIMIT_S):
        raise ConfigError(f"time_limit_s must be a number of seconds in (0, {MAX_TIME_LIMIT_S:g}], got {time_limit_s!r}")
    physics = TwinPhysics(setup or Setup(scene=scene))
    if task == "align":
        from magtwin.env.align import Align as Task
    else:
        from magtwin.env.track import Track as Task
    return control.Environment(physics, Task(random=seed, **task_kwargs), time_limit=time_limit_s,
                               control_timestep=CONTROL_TIMESTEP_S)
