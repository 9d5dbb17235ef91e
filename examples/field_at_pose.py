"""The field at the sensor for joint configurations: one pose, then a batch of a thousand.

Run: python examples/field_at_pose.py
"""
import numpy as np

import magtwin

twin = magtwin.Twin(magtwin.Setup(scene="confocal"))
q = np.array([0.3, 0.2, -0.4, 0.2, -1.0, 0.0])  # rad, joints 1..6
state = twin.state(q)
print(f"B at the sensor: {np.round(state.B_sensor * 1e3, 3)} mT (sensor frame), magnet centre "
      f"{np.round(state.magnet_pos * 1e3, 1)} mm (world)")

Q = q + np.random.default_rng(0).normal(scale=0.02, size=(1000, 6))  # a cloud of nearby poses
B = twin.states(Q).B_sensor  # one batched evaluation, (1000, 3) T
print(f"1000 poses within ~1 deg per joint: |B| {np.linalg.norm(B, axis=1).min() * 1e3:.3f}-"
      f"{np.linalg.norm(B, axis=1).max() * 1e3:.3f} mT")
