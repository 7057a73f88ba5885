"""Run a function over many items on local processes or a Dask cluster, a lost task a row
(used by :mod:`.sweep`, :mod:`.envelope` and :mod:`.compare`)."""

from __future__ import annotations

import os

from ..errors import InputError, short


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
                 on_result=None, on_error=None) -> list:
    """``[fn(item) for item in items]`` in completion order, on local processes (default:
    all cores; 1: in this process) or on a Dask cluster; ``on_result(row)`` after each.
    ``fn`` must be importable (it is pickled to the workers) and should never raise; a task
    that still fails (a crashed worker process: ``BrokenProcessPool``) gives the row
    ``on_error(item, exc)`` instead (without ``on_error`` the exception propagates)."""
    rows = []

    def report(row):
        rows.append(row)
        if on_result is not None:
            on_result(row)

    def collect(get, item):
        try:
            row = get()
        except Exception as exc:  # noqa: BLE001 -- a lost task is a row, not a lost sweep
            if on_error is None:
                raise
            row = on_error(item, exc)
        report(row)

    if dask_address:
        from distributed import Client, as_completed

        client = dask_client(Client, dask_address)
        with client:
            futures = client.map(fn, items, pure=False)
            owner = {f.key: item for f, item in zip(futures, items, strict=True)}
            for fut in as_completed(futures):
                collect(fut.result, owner[fut.key])
    else:
        workers = workers or os.cpu_count() or 1
        if workers == 1:
            for item in items:
                collect(lambda item=item: fn(item), item)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                owner = {pool.submit(fn, s): s for s in items}
                for fut in as_completed(owner):
                    collect(fut.result, owner[fut])
    return rows
