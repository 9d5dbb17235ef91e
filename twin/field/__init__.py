"""The magnet's field at the sensor: its sources and the functional core on arrays (``sources``), the same field
as a MuJoCo sensor plugin in C (``plugin`` and ``native/``), the magnet placements that make a given field
(``placements``), the pose targets of the scans (``targets``), the field across the sample (``gradient``, ``sample``,
``quality``: the gradient tensor and the spread over a cube, for one magnet or several) and the force between
magnets against an arm's payload (``forces``). It imports ``twin.core`` and ``twin.bench``."""
