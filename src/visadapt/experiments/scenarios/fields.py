"""Typed conversion of scenario-file values: each checker names the key, what was given
(cut to a few dozen characters) and what is valid, in a :class:`ScenarioError`."""

from __future__ import annotations

import math
import os

import numpy as np

from ...errors import ScenarioError, short

#: Largest scenario file accepted [bytes].
MAX_FILE_BYTES = 1_000_000
#: Longest string value accepted [characters].
MAX_STRING = 4096


def _check_keys(section: str, table, allowed: set) -> None:
    if not isinstance(table, dict):
        raise ScenarioError(section, f"must be a table, got {short(table)}",
                            f"[{section}] with keys {sorted(allowed)}")
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{section}.{short(key, 60)[1:-1]}", "unknown key", ", ".join(sorted(allowed)))


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (OverflowError, TypeError, ValueError):
        return False


def _num(table, section, key, default=None, positive=False, nonnegative=False, integer=False,
         lo=None, hi=None):
    if key not in table:
        return default
    v = table[key]
    name = f"{section}.{key}"
    if isinstance(v, bool) or not isinstance(v, int | float) or not _finite(v):
        raise ScenarioError(name, f"must be a number, got {short(v)}")
    if integer and not isinstance(v, int):
        raise ScenarioError(name, f"must be an integer, got {short(v)}")
    if positive and v <= 0:
        raise ScenarioError(name, f"must be > 0, got {short(v)}")
    if nonnegative and v < 0:
        raise ScenarioError(name, f"must be >= 0, got {short(v)}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = " and ".join(t for t in ((f">= {lo}" if lo is not None else ""),
                                       (f"<= {hi}" if hi is not None else "")) if t)
        raise ScenarioError(name, f"got {short(v)}", f"a number {rng}")
    return int(v) if integer else float(v)


def _array(value, name, ndim):
    """A finite float array of ``ndim`` dimensions from TOML lists (typed error otherwise)."""
    def ok(x, depth):
        if depth == 0:
            return not isinstance(x, bool) and isinstance(x, int | float) and _finite(x)
        return isinstance(x, list) and len(x) <= 10_000 and all(ok(e, depth - 1) for e in x)

    what = "a list of numbers" if ndim == 1 else "a list of lists of numbers"
    if not ok(value, ndim):
        raise ScenarioError(name, f"must be {what} (finite), got {short(value)}")
    if ndim == 2 and (not value or not value[0]):
        raise ScenarioError(name, f"must not be empty, got {short(value)}",
                            "at least one row of numbers")
    if ndim == 2 and len({len(r) for r in value}) > 1:
        raise ScenarioError(name, f"rows must have equal lengths, got {short(value)}")
    return np.asarray(value, dtype=float).reshape((len(value), -1) if ndim == 2 else (-1,))


def _vec(table, section, key, size=None, default=None):
    if key not in table:
        return default
    arr = _array(table[key], f"{section}.{key}", 1)
    if size is not None and arr.shape != (size,):
        raise ScenarioError(f"{section}.{key}", f"must have {size} numbers, got shape {arr.shape}")
    return arr


def _mat(table, section, key, shape, default=None):
    if key not in table:
        return default
    arr = _array(table[key], f"{section}.{key}", 2)
    if any(want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)):
        raise ScenarioError(f"{section}.{key}", f"must have shape {shape}, got {arr.shape}")
    return arr


def _str(table, section, key, default=None):
    if key not in table:
        return default
    v = table[key]
    if not isinstance(v, str) or not v or len(v) > MAX_STRING or "\0" in v:
        raise ScenarioError(f"{section}.{key}", f"must be a non-empty string of at most {MAX_STRING} "
                                                f"characters, got {short(v)}")
    return v


def _bool(table, section, key, default):
    v = table.get(key, default)
    if not isinstance(v, bool):
        raise ScenarioError(f"{section}.{key}", f"must be true or false, got {short(v)}")
    return v


def _strings(table, section, key, default=None):
    if key not in table:
        return default
    v = table[key]
    if not isinstance(v, list) or len(v) > 1000 or not all(
            isinstance(e, str) and 0 < len(e) <= MAX_STRING for e in v):
        raise ScenarioError(f"{section}.{key}", f"must be a list of names, got {short(v)}")
    return v


def _path(table, section, key, base_dir, allow_outside, default=None):
    """A path from the file, resolved against the file's folder, kept inside it unless
    ``allow_outside``."""
    v = _str(table, section, key)
    if v is None:
        return default
    full = os.path.abspath(os.path.join(base_dir, v))
    if not allow_outside:
        root = os.path.realpath(base_dir)
        real = os.path.realpath(full)
        if os.path.isabs(v) or not (real == root or real.startswith(root.rstrip(os.sep) + os.sep)):
            raise ScenarioError(f"{section}.{key}", f"{short(v)} lies outside the scenario file's "
                                                    "folder", "a relative path below that folder "
                                                    "(or --allow-outside-paths)")
    return full


def _choice(table, section, key, valid, default):
    v = table.get(key, default)
    if not isinstance(v, str) or v not in valid:
        raise ScenarioError(f"{section}.{key}", f"got {short(v)}", ", ".join(map(str, valid)))
    return v




#: keys of a scenario file's [vision] section (:class:`visadapt.vision.VisionSettings` fields)
VISION_KEYS = {"detector", "dictionary", "refine", "render", "features", "camera_hz",
               "latency_frames", "noise", "exposure", "exposure_noise", "marker_side",
               "marker_id", "standoff", "drop", "seed"}


def vision_table(table):
    """The [vision] section as :class:`visadapt.vision.VisionSettings` (None when absent); a
    bad value is a :class:`ScenarioError` naming the key."""
    from ...errors import InputError
    from ...vision.settings import DETECTORS, VisionSettings

    if table is None:
        return None
    sec = "vision"
    kw = {"detector": _choice(table, sec, "detector", tuple(DETECTORS), "aruco")}
    for key in ("dictionary", "refine", "render", "features"):
        if key in table:
            kw[key] = _str(table, sec, key)
    for key in ("camera_hz", "marker_side"):
        if key in table:
            kw[key] = _num(table, sec, key, positive=True)
    for key in ("noise", "exposure", "exposure_noise"):
        if key in table:
            kw[key] = _num(table, sec, key, nonnegative=True)
    for key in ("latency_frames", "marker_id", "seed"):
        if key in table:
            kw[key] = _num(table, sec, key, integer=True, lo=0, hi=2**31 - 1)
    if "standoff" in table:
        kw["standoff"] = _num(table, sec, "standoff")
    if "drop" in table:
        kw["drop"] = _num(table, sec, "drop", lo=0.0, hi=0.99)
    try:
        return VisionSettings(**kw)
    except InputError as exc:
        raise ScenarioError("vision", str(exc)) from None


def vision_robot(table, hook, robot, camera, q0):
    """``(settings, marker, robot)`` of a scenario's [vision] table: the settings (passed
    through ``hook(settings)`` when given, e.g. to apply command-line flags; None without
    vision), the marker mounted on the first feature point facing ``camera`` at ``q0``, and
    the robot with the feature points the measurement delivers (its corners or centre)."""
    settings = vision_table(table)
    settings = hook(settings) if hook is not None else settings
    if settings is None:
        return None, None, robot
    marker = settings.marker_for(robot, camera, q0)
    return settings, marker, settings.robot_for(robot, marker) if settings.changes_features() else robot
def plant_table(table) -> dict:
    """The [plant] values, checked (:class:`~visadapt.sim.imperfections.PlantImperfections`)."""
    out = {k: _num(table, "plant", k, nonnegative=True) for k in
           ("damping", "armature", "friction", "servo_lag") if k in table}
    if "inertia_error" in table:
        out["inertia_error"] = _num(table, "plant", "inertia_error", lo=0.0, hi=0.9)
    if "seed" in table:
        out["seed"] = _num(table, "plant", "seed", integer=True, lo=0, hi=2**63 - 1)
    return out


def dynamic_coordinates(unknowns) -> str:
    """The [unknowns] ``dynamics`` value: "base" (default) or "full" (ten per body)."""
    return _choice(unknowns, "unknowns", "dynamics", ("base", "full"), "base")


def loop_table(table: dict, mode: str):
    """The [loop] table as robust mode's :class:`~visadapt.runtime.options.LoopOptions` (None
    when empty); a [loop] key in paper mode is refused: the paper's loop has none of them."""
    from ...runtime.options import LoopOptions

    if not table:
        return None
    if mode != "robust":
        key = next(iter(table))
        raise ScenarioError(f"loop.{key}", "paper mode runs the paper's loop (all off)",
                            "[loop] keys with [controller] mode = 'robust'")
    values = {}
    for key in ("predict_image", "observer_bias"):
        if key in table:
            values[key] = _bool(table, "loop", key, True)
    for key in ("observer_tau", "torque_stop", "governor"):
        if key in table:
            values[key] = _num(table, "loop", key, nonnegative=True)
    if not values.get("governor", 0.0) < 1.0:
        raise ScenarioError("loop.governor", f"got {values['governor']}", "a number in [0, 1)")
    return LoopOptions.robust(**values)
