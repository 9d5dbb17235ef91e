"""``auto``: the first of axis, field-ik, replace whose candidates are within tolerance (each design says which
it came from, as ``auto:axis`` and so on); when none is, the best similarity any of them reached, with every
method's reason. Methods already evaluated for the target (``known``) are not evaluated again.

``first_within`` is the choice itself, for any list of methods and any further acceptance test:
``FieldDesigner.design(min_clearance_m=...)`` asks it for poses with room (the ``VectorMagnet``'s sag
correction), and this is the one place the ``auto:`` names are given."""
from __future__ import annotations

import copy

from twin.design.base import Candidates, DesignMethod
from twin.design.methods import ORDER


class AutoMethod(DesignMethod):
    name = "auto"
    order: tuple[str, ...] = ORDER  # the methods tried, in turn (a setup search's screen may leave replace out)

    def candidates(self, B_sensor_T, known: dict | None = None) -> Candidates:
        known = known if known is not None else {}
        first = first_within(self.designer, B_sensor_T, self.order, known=known, named=True)
        if first.designs:
            return first
        designs = [_as_auto(d, c.method) for name, c in known.items() if name in self.order for d in c.designs]
        if designs:
            return Candidates(self.name, B_sensor_T, [max(designs, key=lambda d: d.similarity)])
        return Candidates(self.name, B_sensor_T, [], first.reason)


def first_within(designer, B_sensor_T, methods=ORDER, *, accept=None, pool: bool = False,
                 known: dict | None = None, named: bool | None = None) -> Candidates:
    """The designs within tolerance (and passing ``accept(design)``, when given) of the first of ``methods`` that
    has any, or with ``pool`` of all of them; named ``auto:<method>`` when ``methods`` are auto's own (or when
    ``named``). Without any, the reason of each method. ``known`` keeps each method's candidates (read and filled)."""
    known = known if known is not None else {}
    named = named if named is not None else tuple(methods) == ORDER
    found, reasons = [], []
    for name in methods:
        c = known.get(name) or designer.methods[name].candidates(B_sensor_T)
        known[name] = c
        good = [d for d in c.designs if d.within_tolerance and (accept is None or accept(d))]
        found += [_as_auto(d, name) if named else d for d in good]
        if found and not pool:
            break
        reasons.append(f"{name}: {c.reason or 'no design within tolerance'}")
    return Candidates("auto" if named else methods[0], B_sensor_T, found, None if found else "; ".join(reasons))


def _as_auto(design, method: str):
    d = copy.copy(design)
    d.method = f"auto:{method}"
    return d
