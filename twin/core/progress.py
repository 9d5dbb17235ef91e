"""Progress bars on stderr for the long stages of a command: tqdm's bar (count, rate, time left) while a stage
runs, shown only on a terminal and not with ``--quiet``; then one line per stage, "stage done in X s: note",
which stays in the output (and is all a log file or a pipe gets)."""
from __future__ import annotations

import contextlib
import sys
import threading
import time

from tqdm import tqdm


class Progress:
    """One stage's bar: ``progress(done, total)`` as the work goes, ``done(note)`` at its end.

    Attributes
    ----------
    quiet : bool
        Class-wide: no bars (the command line's ``--quiet``); the closing lines are still written.
    silent : bool
        Class-wide: neither bars nor closing lines (``--json``: the output is the JSON and one-line errors).
    """

    quiet = False
    silent = False

    def __init__(self, stage: str, total: int = 1, stream=None):
        self.stage, self.t0 = stage, time.perf_counter()
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.bar = tqdm(total=max(total, 1), desc=f"{stage:<28}", file=self.stream, leave=False, mininterval=0.2,
                        disable=Progress.quiet or Progress.silent or not self.tty, dynamic_ncols=True)

    def __call__(self, done: int, total: int | None = None) -> None:
        if total and total != self.bar.total:
            self.bar.total = max(total, 1)
        self.bar.update(max(done - self.bar.n, 0))

    def done(self, note: str = "") -> None:
        self.bar.close()
        if Progress.silent:
            return
        self.stream.write(f"{self.stage:<28} done in {time.perf_counter() - self.t0:.1f} s"
                          f"{(': ' + note) if note else ''}\n")
        self.stream.flush()


@contextlib.contextmanager
def working(stage: str, refresh_s: float = 0.5):
    """A stage with no count to show (one long fit, a decomposition): its bar counts the seconds it has run, and
    its "done in X s" line closes it. On a terminal only, and not with ``--quiet``."""
    bar = Progress(stage, total=0)
    bar.bar.total, bar.bar.unit = None, "s"
    stop = threading.Event()

    def tick():
        while not stop.wait(refresh_s):
            bar.bar.n = round(time.perf_counter() - bar.t0)
            bar.bar.refresh()

    ticker = threading.Thread(target=tick, daemon=True, name=f"progress-{stage}")
    ticker.start()
    try:
        yield bar
    except BaseException:
        bar.bar.close()  # a stage that failed says nothing of its own: the error is the one line
        raise
    else:
        bar.done()
    finally:
        stop.set()
        ticker.join()
