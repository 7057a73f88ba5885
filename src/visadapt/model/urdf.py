"""URDF intake: read a URDF from the wild, check it, and say exactly what is wrong.

Pinocchio's parser (urdfdom) accepts files that are not what they look like: it silently
drops ``<mass value="nan"/>`` (the link gets mass 0), treats ``<mimic>`` joints as
independent ones, and fails on xacro files with a float-conversion message. This module reads
the text once (:func:`read_urdf`, standard library only: no yourdfpy/trimesh at start-up),
checks it, and returns the facts the robot loader needs (joints, mimic joints, robot name).

Checks (each failure is a one-line :class:`~visadapt.errors.InvalidURDF` naming the element):

* the file is UTF-8 XML with a ``<robot>`` root, at most :data:`MAX_URDF_BYTES` bytes and
  :data:`MAX_JOINTS` joints; xacro files are recognised (:class:`~visadapt.errors.XacroFile`);
* links and joints have unique names, joints name existing parent and child links, the links
  form one tree (one root, no link the child of two joints, no cycle);
* every number (origins, axes, limits, masses, inertias, geometry sizes, mimic factors) is
  finite; masses are >= 0; moving joints have a nonzero axis.

Mesh paths (:func:`geometry_text`) are resolved here too, for the scene only: a
``package://`` or relative mesh must resolve *inside* one of the package folders (or the
URDF's folder); a mesh that is missing or would escape them becomes a small placeholder box
and a warning, never a crash and never a read outside those folders.
"""

from __future__ import annotations

import math
import os
import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from ..errors import InvalidURDF, RobotFileNotFound, XacroFile

#: Largest URDF accepted [bytes] (the largest arm URDFs we know are ~200 kB).
MAX_URDF_BYTES = 20_000_000
#: Most joints accepted in one URDF.
MAX_JOINTS = 200
#: Longest link or joint name accepted [characters].
MAX_NAME = 256

MOVING = ("revolute", "continuous", "prismatic")
JOINT_TYPES = (*MOVING, "fixed", "floating", "planar")
_XACRO = re.compile(r"<\s*xacro:|\$\{|\$\(\s*(find|arg)\b")


@dataclass(frozen=True)
class UrdfInfo:
    """What :func:`read_urdf` found.

    Attributes:
        path: absolute path of the file.
        text: the URDF text (what Pinocchio builds the model from).
        robot_name: the ``<robot name>`` attribute ("" if absent).
        links: link names, in file order.
        joints: joint name -> (type, parent link, child link).
        mimic: mimic joint name -> the joint it follows.
        masses: link name -> mass [kg] (links with an ``<inertial>``).
    """

    path: str
    text: str
    robot_name: str
    links: tuple[str, ...]
    joints: dict = field(default_factory=dict)
    mimic: dict = field(default_factory=dict)
    masses: dict = field(default_factory=dict)


def _short(value, limit: int = 60) -> str:
    s = repr(value)
    return s if len(s) <= limit else s[: limit - 5] + "...'" + f" ({len(s)} chars)"


def read_urdf(path: str) -> UrdfInfo:
    """Read and check the URDF at ``path`` (module docstring).

    Raises:
        RobotFileNotFound, XacroFile, InvalidURDF.
    """
    path = os.path.abspath(str(path))
    if not os.path.isfile(path):
        raise RobotFileNotFound(path)
    size = os.path.getsize(path)
    if size > MAX_URDF_BYTES:
        raise InvalidURDF(path, f"file is {size} bytes; at most {MAX_URDF_BYTES} are accepted")
    with open(path, "rb") as fh:
        raw = fh.read(MAX_URDF_BYTES + 1)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidURDF(path, f"not UTF-8 text (byte {exc.start}); a URDF is UTF-8 XML") from None
    if path.endswith(".xacro"):
        raise XacroFile(path)
    return check_urdf_text(text, path)


def check_urdf_text(text: str, path: str = "<string>") -> UrdfInfo:
    """Check URDF ``text`` (see :func:`read_urdf`); ``path`` is only used in messages."""
    root = _robot_root(text, path)

    def bad(reason):
        return InvalidURDF(path, reason)
    links = []
    for el in root.findall("link"):
        name = _name(el, "link", bad)
        if name in links:
            raise bad(f"link '{name}' is defined twice")
        links.append(name)
    if not links:
        raise bad("no <link> elements")
    joint_els = root.findall("joint")
    if len(joint_els) > MAX_JOINTS:
        raise bad(f"{len(joint_els)} joints; at most {MAX_JOINTS} are accepted")
    link_set = set(links)
    joints, mimic = {}, {}
    for el in joint_els:
        name = _name(el, "joint", bad)
        if name in joints:
            raise bad(f"joint '{name}' is defined twice")
        joints[name] = _joint(el, name, link_set, bad)
        leader = _mimic_leader(el, f"joint '{name}'", bad)
        if leader is not None:
            mimic[name] = leader
    for follower, leader in mimic.items():
        if leader not in joints:
            raise bad(f"joint '{follower}' mimics unknown joint {_short(leader)}")
    _check_tree(links, joints, bad)
    masses = {}
    for el in root.findall("link"):
        m = _check_link(el, bad)
        if m is not None:
            masses[el.get("name")] = m
    return UrdfInfo(path=path, text=text, robot_name=root.get("name") or "", links=tuple(links),
                    joints=joints, mimic=mimic, masses=masses)


def _robot_root(text: str, path: str):
    """The parsed ``<robot>`` element; xacro and XML that is not a URDF are refused."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        if _XACRO.search(text):
            raise XacroFile(path) from None
        raise InvalidURDF(path, f"not well-formed XML ({exc})") from None
    except (ValueError, RecursionError) as exc:  # e.g. entity expansion refused
        raise InvalidURDF(path, f"XML rejected ({type(exc).__name__})") from None
    if _is_xacro(root):
        raise XacroFile(path)
    if root.tag != "robot":
        raise InvalidURDF(path, f"root element is <{_short(root.tag, 40)[1:-1]}>, expected <robot>")
    return root


def _joint(el, name: str, link_set: set, bad) -> tuple[str, str, str]:
    """``(type, parent link, child link)`` of a ``<joint>``, with every attribute checked."""
    jtype = el.get("type")
    if jtype not in JOINT_TYPES:
        raise bad(f"does not contain a valid URDF model: joint '{name}' has type {_short(jtype)}; "
                  f"valid: {', '.join(JOINT_TYPES)}")
    ends = []
    for role in ("parent", "child"):
        sub = el.find(role)
        link = None if sub is None else sub.get("link")
        if link is None:
            raise bad(f"joint '{name}' has no <{role} link=...>")
        if link not in link_set:
            raise bad(f"joint '{name}' names unknown {role} link {_short(link)}")
        ends.append(link)
    what = f"joint '{name}'"
    _origin(el, what, bad)
    axis = el.find("axis")
    if axis is not None:
        xyz = _floats(axis.get("xyz", "1 0 0"), 3, f"{what} <axis xyz>", bad)
        if jtype in MOVING and math.sqrt(sum(v * v for v in xyz)) < 1e-9:
            raise bad(f"{what} has a zero axis (it moves nothing); give a nonzero <axis xyz>")
    _check_limit(el.find("limit"), jtype, what, bad)
    for tag in ("dynamics", "calibration", "safety_controller"):
        sub = el.find(tag)
        if sub is not None:
            for k, v in sub.attrib.items():
                _float(v, f"{what} <{tag} {k}>", bad)
    return jtype, ends[0], ends[1]


def _check_limit(lim, jtype: str, what: str, bad) -> None:
    """A joint's ``<limit>`` (required for revolute and prismatic joints), checked."""
    if lim is not None:
        vals = {k: _float(lim.get(k), f"{what} <limit {k}>", bad)
                for k in ("lower", "upper", "effort", "velocity") if lim.get(k) is not None}
        if jtype in ("revolute", "prismatic") and vals.get("lower", 0) > vals.get("upper", 0):
            raise bad(f"{what}: <limit lower> {vals['lower']} > upper {vals['upper']}")
        for k in ("effort", "velocity"):
            if vals.get(k, 0.0) < 0:
                raise bad(f"{what}: <limit {k}> is negative ({vals[k]}); must be >= 0")
    elif jtype in ("revolute", "prismatic"):
        raise bad(f"{what} ({jtype}) has no <limit>; give lower, upper, effort and velocity "
                  "(or make it 'continuous')")


def _mimic_leader(el, what: str, bad) -> str | None:
    """The joint a ``<mimic>`` joint follows (None: not a mimic joint)."""
    mim = el.find("mimic")
    if mim is None:
        return None
    leader = mim.get("joint")
    if not leader:
        raise bad(f"{what} has a <mimic> without joint=...")
    for k in ("multiplier", "offset"):
        if mim.get(k) is not None:
            _float(mim.get(k), f"{what} <mimic {k}>", bad)
    return leader


def _is_xacro(root) -> bool:
    """xacro elements, or ``${...}`` / ``$(...)`` in an attribute (comments do not count)."""
    for el in root.iter():
        if isinstance(el.tag, str) and (el.tag.startswith(("{http://www.ros.org/wiki/xacro}",
                                                            "{http://ros.org/wiki/xacro}",
                                                            "xacro:"))):
            return True
        if any("${" in v or "$(" in v for v in el.attrib.values()):
            return True
    return False


def _name(el, kind, bad) -> str:
    name = el.get("name")
    if not name:
        raise bad(f"a <{kind}> has no name")
    if len(name) > MAX_NAME:
        raise bad(f"a <{kind}> name is {len(name)} characters long; at most {MAX_NAME}")
    return name


def _float(text, what, bad) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise bad(f"{what}: could not convert string to float: {_short(text)}") from None
    if not math.isfinite(v):
        raise bad(f"{what} = {_short(text)} is not finite; give a finite number") from None
    return v


def _floats(text, n, what, bad) -> list[float]:
    parts = str(text).split()
    if len(parts) != n:
        raise bad(f"{what} = {_short(text)} must be {n} numbers")
    return [_float(p, what, bad) for p in parts]


def _origin(el, what, bad) -> None:
    o = el.find("origin")
    if o is not None:
        for k in ("xyz", "rpy"):
            if o.get(k) is not None:
                _floats(o.get(k), 3, f"{what} <origin {k}>", bad)


def _check_link(el, bad) -> float | None:
    name = el.get("name")
    what = f"link '{name}'"
    mass = None
    inertial = el.find("inertial")
    if inertial is not None:
        _origin(inertial, f"{what} <inertial>", bad)
        m = inertial.find("mass")
        if m is not None:
            mass = _float(m.get("value"), f"{what} <mass value>", bad)
            if mass < 0:
                raise bad(f"{what} <mass value> = {mass} is negative; must be >= 0 [kg]")
        inertia = inertial.find("inertia")
        if inertia is not None:
            for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if inertia.get(k) is not None:
                    _float(inertia.get(k), f"{what} <inertia {k}>", bad)
    for kind in ("visual", "collision"):
        for g in el.findall(kind):
            _origin(g, f"{what} <{kind}>", bad)
            geo = g.find("geometry")
            if geo is None:
                continue
            for shape in geo:
                for k, v in shape.attrib.items():
                    if k == "size" or k == "scale":
                        _floats(v, 3, f"{what} <{kind}> <{shape.tag} {k}>", bad)
                    elif k in ("radius", "length"):
                        _float(v, f"{what} <{kind}> <{shape.tag} {k}>", bad)
    return mass


def _check_tree(links, joints, bad) -> None:
    children = {}
    for name, (_, parent, child) in joints.items():
        if child in children:
            raise bad(f"a link is the child of two joints (not a tree): '{child}' of "
                      f"'{children[child]}' and '{name}'")
        if child == parent:
            raise bad(f"joint '{name}' connects link '{child}' to itself")
        children[child] = name
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        raise bad(f"expected one root link, found {roots[:10]}" + ("" if roots else
                                                                  " (the joints form a cycle)"))
    kids = {}
    for _, parent, child in joints.values():
        kids.setdefault(parent, []).append(child)
    seen, stack = {roots[0]}, [roots[0]]
    while stack:
        for c in kids.get(stack.pop(), ()):
            if c not in seen:
                seen.add(c)
                stack.append(c)
    if len(seen) != len(links):
        missing = [link for link in links if link not in seen][:10]
        raise bad(f"links {missing} are not connected to the root '{roots[0]}' (a cycle)")


# -- meshes -----------------------------------------------------------------------------------

#: Edge of the box drawn for a mesh that cannot be loaded [m].
PLACEHOLDER_SIZE = 0.04


def _inside(path: str, folder: str) -> bool:
    path, folder = os.path.realpath(path), os.path.realpath(folder)
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def resolve_mesh(filename: str, urdf_dir: str, package_dirs) -> tuple[str | None, str]:
    """Absolute path of a mesh, or ``(None, reason)``.

    ``package://pkg/rel`` is looked up as ``<dir>/pkg/rel`` (or ``<dir>/rel`` when the folder
    itself is called ``pkg``) for each package folder; a relative path against the URDF's
    folder, then each package folder; ``file://`` and absolute paths are kept only inside those folders. A result
    that leaves its folder (``..``, symlinks) is refused.
    """
    roots = [os.path.abspath(d) for d in package_dirs] + [urdf_dir]
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, rel = rest.partition("/")
        candidates = []
        for d in package_dirs:
            d = os.path.abspath(d)
            candidates.append((os.path.join(d, pkg, rel), d))
            if os.path.basename(d.rstrip(os.sep)) == pkg:
                candidates.append((os.path.join(d, rel), d))
    else:
        if filename.startswith("file://"):
            filename = filename[len("file://"):]
        if os.path.isabs(filename):
            candidates = [(filename, r) for r in roots]
        else:  # relative: the URDF's folder first, then each package folder
            candidates = [(os.path.join(r, filename), r) for r in [urdf_dir] + roots[:-1]]
    escaped = False
    for cand, root in candidates:
        if not _inside(cand, root):
            escaped = True
            continue
        if os.path.isfile(cand):
            return os.path.realpath(cand), ""
    if escaped:
        return None, "it points outside the package folders (refused)"
    searched = list(dict.fromkeys(root for _, root in candidates))
    return None, "not found in " + (", ".join(f"'{r}'" for r in searched) or "any package folder")


def geometry_text(info: UrdfInfo, package_dirs) -> str:
    """The URDF text with every mesh path made absolute (inside the package folders), and
    each mesh that is missing or escapes them replaced by a placeholder box (a warning each)."""
    root = ET.fromstring(info.text)
    urdf_dir = os.path.dirname(info.path)
    problems = []
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for g in link.findall(kind):
                geo = g.find("geometry")
                mesh = None if geo is None else geo.find("mesh")
                if mesh is None:
                    continue
                fname = mesh.get("filename") or ""
                resolved, reason = resolve_mesh(fname, urdf_dir, package_dirs)
                if resolved is not None:
                    mesh.set("filename", resolved)
                    continue
                if kind == "visual":
                    problems.append(f"mesh {_short(fname)} of link '{link.get('name')}': {reason}")
                geo.remove(mesh)
                ET.SubElement(geo, "box", size=" ".join([str(PLACEHOLDER_SIZE)] * 3))
    if problems:
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        warnings.warn("drawn as placeholder boxes: " + "; ".join(problems[:3]) + more
                      + "; give the folders holding the meshes with package_dirs / --package-dirs",
                      MeshWarning, stacklevel=3)
    return ET.tostring(root, encoding="unicode")


class MeshWarning(UserWarning):
    """A mesh could not be loaded and is drawn as a placeholder box."""
