"""The field: the twin's batched field and whole configurations per second against bare magpylib."""
from __future__ import annotations

import numpy as np

from benchmarks.timing import median_time, side_by_side


def field_throughput(n: int = 10_000, repeats: int = 7) -> dict:
    """B at the sensor for n magnet poses: the twin's batched field vs a bare magpylib getB of the same magnet
    (Collection of outer cylinder and hole) on a path of the same poses."""
    import magpylib as magpy
    from scipy.spatial.transform import Rotation

    from twin import Twin

    twin = Twin()
    rng = np.random.default_rng(0)
    pos = twin.sensor_pos + rng.normal(size=(n, 3)) * 0.05 + [-0.12, 0, 0]
    rot = Rotation.random(n, random_state=1).as_matrix()

    m, src = twin.setup.tool.magnet, twin.field.sources
    parts = [magpy.magnet.Cylinder(dimension=tuple(d), polarization=tuple(p), position=tuple(x),
                                   orientation=Rotation.from_matrix(r))
             for d, p, x, r in zip(src.dimensions, src.polarizations, src.positions, src.rotations)]
    magnet = magpy.Collection(*parts)
    magnet.position = pos
    magnet.orientation = Rotation.from_matrix(rot)
    sensor = magpy.Sensor(position=twin.sensor_pos)

    def twin_fn():
        return twin.field_at_sensor(pos, rot)

    def bare_fn():
        return magpy.getB(magnet, sensor, sumup=True)

    np.testing.assert_allclose(twin_fn()[1], np.squeeze(bare_fn()), rtol=1e-7, atol=1e-12)  # same work
    out = side_by_side(n, twin_fn, bare_fn, repeats)
    out.update(_configurations(twin, magnet, sensor, n, repeats, rng))
    out["magnet"] = f"D{m.diameter_m * 1e3:g} x {m.length_m * 1e3:g} mm, hole {m.hole}"
    return out


def _configurations(twin, magnet, sensor, n, repeats, rng) -> dict:
    """Whole configurations (forward kinematics + field at the sensor) per second: through the field plugin's
    batched MuJoCo forward passes (``Twin.states`` with the plugin, all cores), through the Python path, and a
    bare baseline written here: a plain loop of ``mj_kinematics`` and one batched magpylib ``getB``."""
    import mujoco
    from scipy.spatial.transform import Rotation

    from twin.core.parallel import default_workers
    from twin.field.plugin import unavailable_reason

    Q = rng.uniform(*twin.joint_range.T, size=(n, 6))
    model, data, adr, site = twin.model, mujoco.MjData(twin.model), twin.assembly.joint_qpos, twin.assembly.magnet_site

    def bare():
        pos, rot = np.empty((n, 3)), np.empty((n, 3, 3))
        for i, q in enumerate(Q):
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            pos[i], rot[i] = data.site_xpos[site], data.site_xmat[site].reshape(3, 3)
        magnet.position, magnet.orientation = pos, Rotation.from_matrix(rot)
        return magpy_getB(magnet, sensor)

    engine = twin.engine
    twin.engine = "python"
    out = {"configurations_per_s": n / median_time(lambda: twin.states(Q), repeats)}
    twin.engine = engine
    bare_rate = n / median_time(bare, repeats)
    out["bare_configurations_per_s"] = bare_rate
    if engine != "plugin":
        out["plugin"] = f"not available: {unavailable_reason()}"
        return out
    np.testing.assert_allclose(twin.states(Q).B_world, np.squeeze(bare()), rtol=1e-7, atol=1e-12)  # same work
    rate = n / median_time(lambda: twin.states(Q), repeats)
    out.update({"plugin_configurations_per_s": rate, "plugin_threads": default_workers(),
                "plugin_ratio": rate / bare_rate})
    return out


def magpy_getB(magnet, sensor):
    import magpylib as magpy

    return magpy.getB(magnet, sensor, sumup=True)
