"""Run a function over many items on local processes or a Dask cluster, a lost task a row
(used by :mod:`.sweep`, :mod:`.envelope` and :mod:`.compare`).

Stopping a map: ``stop()`` (the CLI's: a signal arrived) is asked after every finished item;
once it says yes no new item starts, the running ones finish (local processes) or are
cancelled (Dask), and the rows done so far are returned. An :class:`~visadapt.errors.
Interrupted` raised in the middle (a second signal) is never a row: no further item starts,
and it propagates (once the running local items end) carrying the rows done so far as
``exc.rows``; a run the simulator stopped for it is re-raised (:func:`raise_if_interrupted`). Local worker
processes ignore SIGINT, so a terminal's Ctrl-C reaches the map's own process only.
"""

from __future__ import annotations

import os
import signal

from ..errors import InputError, Interrupted, short


def dask_client(Client, address: str, timeout_s: float = 10.0):
    """A connected Dask client (waiting up to ``timeout_s`` [s]), or an InputError naming
    --dask (bad address, nothing there)."""
    valid = "a scheduler address such as tcp://127.0.0.1:8786"
    if not isinstance(address, str) or len(address) > 1000 or "://" not in address:
        raise InputError(f"--dask: {short(address)} is not {valid}")
    try:
        return Client(address, timeout=timeout_s)
    except (ValueError, OSError, TimeoutError) as exc:
        raise InputError(f"--dask: cannot reach a scheduler at {short(address)} "
                         f"({type(exc).__name__}: {str(exc)[:200]}); give {valid}") from None


def map_parallel(fn, items, workers: int | None = None, dask_address: str | None = None,
                 on_result=None, on_error=None, stop=None) -> list:
    """``[fn(item) for item in items]`` in completion order, on local processes (default:
    all cores; 1: in this process) or on a Dask cluster; ``on_result(row)`` after each.
    ``fn`` must be importable (it is pickled to the workers) and should never raise; a task
    that still fails (a crashed worker process: ``BrokenProcessPool``) gives the row
    ``on_error(item, exc)`` instead (without ``on_error`` the exception propagates).
    ``stop``: asked after each row; True ends the map with the rows done (module docstring)."""
    rows = []

    def report(row):
        rows.append(row)
        if on_result is not None:
            on_result(row)

    def collect(get, item) -> bool:
        """Collect one row; True when the map should stop."""
        try:
            row = get()
        except Interrupted:
            raise
        except Exception as exc:  # noqa: BLE001 -- a lost task is a row, not a lost sweep
            if on_error is None:
                raise
            row = on_error(item, exc)
        report(row)
        return stop is not None and bool(stop())

    workers = workers or os.cpu_count() or 1
    try:
        if dask_address:
            _on_dask(fn, items, dask_address, collect)
        elif workers == 1:
            for item in items:
                if collect(lambda item=item: fn(item), item):
                    break
        else:
            _on_processes(fn, items, workers, collect)
    except Interrupted as exc:
        exc.rows = rows
        raise
    return rows


def raise_if_interrupted(result) -> None:
    """Raise :class:`~visadapt.errors.Interrupted` if the simulator stopped ``result`` because
    a signal interrupted its law (its status names it), so that a map never keeps it as a
    row."""
    status = str(getattr(result, "status", ""))
    if "Interrupted" in status:
        raise Interrupted("SIGINT" if "SIGINT" in status else "SIGTERM")


def _ignore_sigint() -> None:
    """A local worker's initializer: SIGINT is the map's own process's to act on."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _on_processes(fn, items, workers: int, collect) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_ignore_sigint)
    try:
        owner = {pool.submit(fn, s): s for s in items}
        for fut in as_completed(owner):
            if collect(fut.result, owner[fut]):
                break
    finally:  # a stop or an interruption: nothing new starts, the running items end
        pool.shutdown(wait=True, cancel_futures=True)


def _on_dask(fn, items, address: str, collect) -> None:
    from distributed import Client, as_completed

    client = dask_client(Client, address)
    with client:
        futures = client.map(fn, items, pure=False)
        owner = {f.key: item for f, item in zip(futures, items, strict=True)}
        try:
            for fut in as_completed(futures):
                if collect(fut.result, owner[fut.key]):
                    break
        finally:
            client.cancel([f for f in futures if not f.done()])
