"""The design methods' names, defined here once: the library, the ``magtwin design --method`` choices, the design
grid and the figures all read them from this module (standard library only, so the command line can).

* ``ORDER``: the concrete methods, in the order ``auto`` tries them (``axis``, then ``field-ik``, then ``replace``,
  which costs the most; ``twin.design.auto``);
* ``QUICK_ORDER``: those without ``replace`` (60 % of a setup's design time), for screens and quick grids;
* ``AUTO``: the method that chooses among them;
* ``METHODS``: every name a user may ask for.
"""
from __future__ import annotations

ORDER: tuple[str, ...] = ("axis", "field-ik", "replace")
QUICK_ORDER: tuple[str, ...] = tuple(m for m in ORDER if m != "replace")
AUTO = "auto"
METHODS: tuple[str, ...] = (*ORDER, AUTO)
