"""On-disk format of a run: atomic writes, compact encoding, typed errors on damaged files.

Every file is written to a temporary file in the same folder, flushed to disk and renamed
over the target (``os.replace``): a reader sees the old file or the new one, never half of
one. ``result.npz`` and ``summary.json`` carry the same ``run_id``; :func:`read_npz` refuses a
pair whose ids differ (a run killed by SIGKILL between the two renames).

Two encodings of ``result.npz`` (the key ``format`` says which):

* ``full`` (format 2, the library default): every array as recorded (float64), one key per
  array; exact round trip; ``np.load`` reads it directly.
* ``compact`` (format 3, the CLI default): float arrays as float32 (7 significant digits:
  1e-4 px on a 640 px image, 1e-7 rad), byte-shuffled (the four byte planes of each column
  stored one after another, as HDF5's shuffle filter does, so zlib finds the smooth high
  bytes) under ``<name>.f32s``; arrays equal to another (``x_meas`` = ``x`` with ideal sensors,
  ``tau_applied`` = ``tau`` without saturation) or to a column block of ``estimates``
  (``a_d_hat``, ``a_z_hat``, ``a_zperp_hat``) are stored once. A 20 s Panda run at 1 kHz:
  34.7 MB full, about 4.4 MB compact. Read it with :func:`visadapt.sim.load`.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import uuid

import numpy as np

from ..errors import OutputError, ResultFileDamaged

FULL, COMPACT = 2, 3
_SHUF = ".f32s"


def new_run_id() -> str:
    """A fresh random run id (32 hex digits) shared by one save's two files."""
    return uuid.uuid4().hex


def atomic_write(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename).

    Raises:
        OutputError: the folder cannot be written.
    """
    folder = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".",
                                   suffix=".tmp")
    except OSError as exc:
        raise OutputError(folder, f"cannot write here ({exc.strerror or exc})") from None
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a result is an ordinary file
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise OutputError(folder, f"cannot write '{os.path.basename(path)}' "
                                  f"({exc.strerror or exc})") from None
    except BaseException:
        _remove(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def _shuffle(a: np.ndarray) -> np.ndarray:
    f = np.ascontiguousarray(a.astype(np.float32).reshape(a.shape[0], -1).T)  # (cols, T)
    return np.ascontiguousarray(f.view(np.uint8).reshape(f.shape[0], f.shape[1], 4).transpose(2, 0, 1))


def _unshuffle(b: np.ndarray, shape) -> np.ndarray:
    planes, cols, rows = b.shape
    if planes != 4:
        raise ValueError("bad byte planes")
    f = np.ascontiguousarray(b.transpose(1, 2, 0)).view(np.float32).reshape(cols, rows)
    return f.T.astype(np.float64).reshape(shape)


def encode(arrays: dict, compact: bool) -> tuple[dict, dict]:
    """(npz entries, layout) for the recorded ``arrays``."""
    if not compact:
        return dict(arrays), {"format": FULL}
    out, layout = {}, {"format": COMPACT, "alias": {}, "columns": {}, "shapes": {}}
    est = arrays.get("estimates")
    stored = []
    for name, a in arrays.items():
        a = np.asarray(a)
        layout["shapes"][name] = list(a.shape)
        if name.startswith("a_") and est is not None and a.ndim == 2 and a.shape[0] == est.shape[0]:
            start = _column_block(est, a)
            if start is not None:
                layout["columns"][name] = [start, start + a.shape[1]]
                continue
        twin = next((s for s in stored if arrays[s].shape == a.shape and arrays[s].dtype == a.dtype
                     and np.array_equal(arrays[s], a, equal_nan=a.dtype.kind == "f")), None)
        if twin is not None:
            layout["alias"][name] = twin
            continue
        stored.append(name)
        if a.dtype.kind == "f" and name != "t" and a.size:
            out[name + _SHUF] = _shuffle(a)
        else:
            out[name] = a
    return out, layout


def _column_block(est: np.ndarray, a: np.ndarray) -> int | None:
    w = a.shape[1]
    if w == 0:
        return 0
    for start in range(est.shape[1] - w + 1):  # the first row rules out most offsets cheaply
        if (np.array_equal(est[0, start:start + w], a[0], equal_nan=True)
                and np.array_equal(est[:, start:start + w], a, equal_nan=True)):
            return start
    return None


def npz_bytes(entries: dict, *, status: str, metadata: dict, layout: dict, run_id: str) -> bytes:
    """The bytes of ``result.npz`` (status and run id as strings, metadata and layout as JSON)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, status=np.array(status), metadata=np.array(json.dumps(metadata)),
                        layout=np.array(json.dumps(layout)), run_id=np.array(run_id), **entries)
    return buf.getvalue()


def read_npz(path: str, names, summary_path: str | None = None,
             optional=()) -> tuple[dict, dict]:
    """(arrays by name, meta strings decoded from JSON) of a result file; the ``optional``
    names are read when present (arrays added after older files were written).

    Raises:
        ResultFileDamaged: not a readable npz, a missing or malformed array, or a summary
            of another run beside it.
    """
    try:
        with np.load(path, allow_pickle=False) as npz:
            files = set(npz.files)
            raw = {k: npz[k] for k in files}
    except Exception as exc:  # noqa: BLE001 - zipfile, zlib and numpy each have their own errors
        # (BadZipFile, zlib.error, NotImplementedError for a damaged version field, ValueError,
        # EOFError, MemoryError for a damaged shape ...): all mean the same to the reader
        raise ResultFileDamaged(path, f"not a readable .npz ({type(exc).__name__}: "
                                      f"{str(exc)[:200]!r})") from None
    meta = {}
    try:
        for k in ("status", "run_id"):
            if k in raw:
                meta[k] = str(raw.pop(k))
        for k in ("metadata", "layout"):
            if k in raw:
                meta[k] = json.loads(str(raw.pop(k)))
    except (ValueError, TypeError) as exc:
        raise ResultFileDamaged(path, f"damaged header ({str(exc)[:200]!r})") from None
    if "status" not in meta or not isinstance(meta.get("metadata"), dict):
        raise ResultFileDamaged(path, "no status or metadata (not a visadapt result)")
    layout = meta.get("layout") or {"format": FULL}
    arrays = {}
    try:
        for name in (*names, *optional):
            if name in raw:
                arrays[name] = raw[name]
            elif name + _SHUF in raw:
                arrays[name] = _unshuffle(raw[name + _SHUF], layout["shapes"][name])
        for name, twin in layout.get("alias", {}).items():
            arrays[name] = arrays[twin].copy()
        for name, (a, b) in layout.get("columns", {}).items():
            arrays[name] = arrays["estimates"][:, a:b].copy()
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise ResultFileDamaged(path, f"malformed array data ({type(exc).__name__}: "
                                      f"{str(exc)[:200]!r})") from None
    missing = [n for n in names if n not in arrays]
    if missing:
        raise ResultFileDamaged(path, f"arrays {missing} are missing")
    rows = {a.shape[0] if a.ndim else -1 for a in arrays.values()}
    if len(rows) != 1:
        raise ResultFileDamaged(path, "arrays have different numbers of rows")
    if summary_path and os.path.isfile(summary_path) and "run_id" in meta:
        try:
            with open(summary_path, encoding="utf-8") as fh:
                sid = json.load(fh).get("run_id")
        except (OSError, ValueError, AttributeError):
            sid = "?"
        if sid != meta["run_id"]:
            raise ResultFileDamaged(path, "summary.json beside it belongs to another run")
    return arrays, meta
