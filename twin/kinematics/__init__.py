"""Joint configurations for magnet poses: the complete closed-form inverse kinematics of the magnet's centre and
axis (``magnet_ik``, its 1-D search compiled in C where a compiler is available: ``native_ik``), the pose IK that keeps the branches free of the scene and chooses among them (``pose_ik``),
and the mink task that polishes a configuration onto a field (``field_task``). It imports the wings below it:
``twin.core``, ``twin.bench``, ``twin.field``, ``twin.model``."""
