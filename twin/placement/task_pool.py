"""Independent tasks (one setup each) on local processes or on a Dask cluster, results in task order.

``map_tasks(fn, tasks, workers=N)`` runs ``fn(task)`` on N spawned local processes; ``dask="tcp://host:8786"``
sends every task to that Dask scheduler instead (optional extra ``magtwin[dask]``; ``dask-jobqueue`` starts such
a scheduler on a SLURM cluster). Either way a task runs entirely in one process (``twin.core.parallel`` keeps grids
in-process inside a worker), results stream back as they finish (``progress(done, total)``) and come out in task
order, so the outcome depends only on the tasks: a worker lost mid-run costs only the tasks it held, which the
scheduler runs again elsewhere (Dask reschedules tasks of a lost worker; ``DASK_RETRIES`` more attempts cover a
task that raised on a dying worker). ``fn`` must be importable by name on the workers (a module-level function of
an installed package).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import re
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from twin.core.errors import ConfigError, MagtwinError
from twin.core.parallel import default_workers, exit_with_parent, in_worker

DASK_RETRIES = 2
DASK_CONNECT_TIMEOUT_S = 10
# inproc:// names a scheduler inside the same process: never one a command line can reach
_ADDRESS = re.compile(r"^(tcp|tls|ws|wss)://[\w.\-\[\]:]+(:\d{1,5})?$")


def _mark_worker() -> None:
    os.environ["MAGTWIN_IN_WORKER"] = "1"
    exit_with_parent()


def map_tasks(fn, tasks, workers: int | None = None, dask: str | None = None, progress=None) -> list:
    """[fn(t) for t in tasks], on local processes (``workers``, default all cores) or on the Dask scheduler at
    ``dask``."""
    tasks = list(tasks)
    if dask is not None:
        return _on_dask(fn, tasks, dask, progress)
    workers = default_workers() if workers is None else max(1, int(workers))
    if workers == 1 or len(tasks) <= 1 or in_worker():
        out = []
        for k, task in enumerate(tasks):
            out.append(fn(task))
            if progress:
                progress(k + 1, len(tasks))
        return out
    results = [None] * len(tasks)
    try:
        with ProcessPoolExecutor(min(workers, len(tasks)), mp_context=mp.get_context("spawn"),
                                 initializer=_mark_worker) as pool:
            futures = {pool.submit(fn, task): k for k, task in enumerate(tasks)}
            for done, future in enumerate(as_completed(futures), 1):
                results[futures[future]] = future.result()
                if progress:
                    progress(done, len(tasks))
    except BrokenProcessPool:
        # as twin.core.parallel.map_ordered: a worker that could not start (a script without the __main__ guard that
        # spawned processes need) or died; the same results, in this process
        warnings.warn("worker processes failed; computing in this process", RuntimeWarning, stacklevel=2)
        return map_tasks(fn, tasks, 1, None, progress)
    return results


def check_dask_address(address: str) -> str:
    if not isinstance(address, str) or not _ADDRESS.match(address):
        raise ConfigError(f"--dask must be a scheduler address such as tcp://scheduler:8786, got {address!r}")
    return address


def _is_scheduler(address: str) -> str | None:
    """Why ``address`` is not a Dask scheduler (None when it is): one connection, Dask's own handshake and an
    ``identity`` request, within DASK_CONNECT_TIMEOUT_S. Whatever else listens there (a web server, a stray
    service) is found here, before a Client that would read its bytes as frame lengths (a MemoryError) and
    leave threads behind."""
    import asyncio

    from distributed.comm import connect

    async def ask():
        comm = await connect(address, timeout=DASK_CONNECT_TIMEOUT_S)
        try:
            await comm.write({"op": "identity"})
            return await asyncio.wait_for(comm.read(), DASK_CONNECT_TIMEOUT_S)
        finally:
            comm.abort()

    try:
        reply = asyncio.run(ask())
    except Exception as err:  # noqa: BLE001 - any failure of a peer that is not a scheduler
        return f"{type(err).__name__}"
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        return f"it answered {str(reply)[:60]!r}"
    return None


def _client(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--dask needs the optional extra: pip install 'magtwin[dask]'") from None
    check_dask_address(address)
    why = _is_scheduler(address)
    if why:
        raise ConfigError(f"--dask {address} is not a Dask scheduler that answers ({why}): start one (dask "
                          f"scheduler) or give its address")
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as err:
        raise ConfigError(f"cannot reach the Dask scheduler at {address} within {DASK_CONNECT_TIMEOUT_S} s "
                          f"({type(err).__name__})") from None


def _on_dask(fn, tasks, address: str, progress) -> list:
    from concurrent.futures import CancelledError

    from distributed import as_completed as dask_completed
    from distributed.comm.core import CommClosedError

    client = _client(address)
    try:
        # pure=False: every task runs (no result cache across runs); the keys still identify the task.
        futures = client.map(fn, tasks, pure=False, retries=DASK_RETRIES)
        index = {f.key: k for k, f in enumerate(futures)}
        results = [None] * len(tasks)
        for done, future in enumerate(dask_completed(futures, loop=client.loop), 1):
            results[index[future.key]] = future.result()
            if progress:
                progress(done, len(tasks))
        return results
    except (CancelledError, CommClosedError, OSError) as err:  # the scheduler went away: no result is partial
        raise MagtwinError(f"the Dask cluster at {address} was lost mid-run ({type(err).__name__}); nothing was "
                           f"written: run again") from None
    finally:
        client.close()
