"""``auto``: the first of axis, field-ik, replace whose candidates are within tolerance (each design says which
it came from, as ``auto:axis`` and so on); when none is, the best similarity any of them reached, with every
method's reason. Methods already evaluated for the target (``known``) are not evaluated again."""
from __future__ import annotations

import copy

from twin.design.base import Candidates, DesignMethod

ORDER = ("axis", "field-ik", "replace")


class AutoMethod(DesignMethod):
    name = "auto"

    def candidates(self, B_sensor_T, known: dict | None = None) -> Candidates:
        known = known if known is not None else {}
        tried = []
        for name in ORDER:
            c = known.get(name) or self.designer.methods[name].candidates(B_sensor_T)
            known[name] = c
            within = [_as_auto(d, name) for d in c.designs if d.within_tolerance]
            if within:
                return Candidates(self.name, B_sensor_T, within)
            tried.append(c)
        designs = [_as_auto(d, c.method) for c in tried for d in c.designs]
        if designs:
            return Candidates(self.name, B_sensor_T, [max(designs, key=lambda d: d.similarity)])
        return Candidates(self.name, B_sensor_T, [], "; ".join(f"{c.method}: {c.reason}" for c in tried))


def _as_auto(design, method: str):
    d = copy.copy(design)
    d.method = f"auto:{method}"
    return d
