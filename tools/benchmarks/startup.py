"""Start-up: ``import magtwin; magtwin.VectorMagnet`` in a fresh interpreter."""
from __future__ import annotations

import statistics
import sys


def import_time(repeats: int = 5) -> dict:
    """Seconds for ``import magtwin; magtwin.VectorMagnet`` in a fresh interpreter (median of repeats), beside a
    bare ``import mujoco`` and ``import magpylib`` (what the lazy API spares a ``magtwin --help``)."""
    import subprocess

    def seconds(code: str) -> float:
        runs = []
        for _ in range(repeats):
            out = subprocess.run([sys.executable, "-c", f"import time; t0 = time.perf_counter(); {code}; "
                                  "print(time.perf_counter() - t0)"], capture_output=True, text=True, check=True)
            runs.append(float(out.stdout))
        return statistics.median(runs)

    return {"magtwin_VectorMagnet_s": seconds("import magtwin; magtwin.VectorMagnet"),
            "mujoco_s": seconds("import mujoco"), "magpylib_s": seconds("import magpylib"), "repeats": repeats}
