"""Problem files: a :class:`~jaxmorph.problem.Problem` on an :class:`~jaxmorph.cell.ArmSpace`,
described in TOML, so that a work cell can be designed without writing Python.

:func:`load` reads a file, :func:`loads` a string; both return the problem and write nothing. The
schema (every table but ``[task]`` is optional; a key not listed is an error, never ignored)::

    name = "shelf cell"              # optional: the problem's label in reports

    [task]                           # the path the tip must follow (metres)
    kind = "rectangle"               # circle | ellipse | rectangle | points | disc_region |
                                     #   annulus_region | rectangle_region | polygon_region | polyline |
                                     #   spline
    width = 0.30                     # circle: radius; ellipse: a, b; rectangle: width, height;
    height = 0.20                    #   points: xy = [[x, y], ...] (optional weights = [w, ...]);
                                     #   disc_region: radius; annulus_region: inner, outer;
                                     #   rectangle_region: width, height; polygon_region and
                                     #   polyline: vertices = [[x, y], ...] (polyline: closed = false);
                                     #   spline: control_points = [[x, y], ...] (closed = false)
    center = [0.25, 0.45]            # optional (not for points), default the origin
    # sampling = "grid"              # regions only: grid | halton [grid]

    [arm]                            # the design space (jaxmorph.ArmSpace); defaults in brackets
    lengths = [[0.05, 0.60], [0.05, 0.60]]  # L1 .. Ln (n >= 2 entries: n links), each a number
                                            #   (fixed) or [low, high] (a design variable) [the
                                            #   paper's box, 2 links]
    base = [0.0, 0.0]                # base x, y: each a number or [low, high] [the origin]
    base_angle = 0.0                 # a number or [low, high] [0]
    offsets = [0.0, 0.0]             # joint offsets, one per link, each a number or [low, high] [0]
    limits = [[-3.0, 3.0], "free"]   # per joint [q_min, q_max] or "free" [all free]
    limits_unit = "rad"              # "rad" or "deg": the unit of limits, base_angle, offsets and
                                     #   the orientation's angles
    radius = 0.02                    # the links' capsule radius (metres) [0]
    branch = "up"                    # up | down | best [up]
    # orientation = "tangent"        # n >= 3 only: a fixed tool angle (a number) or "tangent" [none]
    # orientation_offset = 0.0       # with "tangent": added to the path's direction [0]
    # rotation_length = 0.1          # metres weighing the tool angle against position [0.1]

    [scene]
    clearance = 0.01                 # metres every link capsule keeps from every obstacle [0]
    [[scene.obstacle]]               # one table per obstacle
    kind = "disc"                    # disc: center, radius | polygon: vertices (convex, >= 3
    center = [0.45, 0.2]             #   corners) | halfplane: point, normal (into the free side)
    radius = 0.05

    [[criteria]]                     # optional, one table per criterion (jaxmorph.Criterion)
    measure = "inverse_condition"    # yoshikawa | inverse_condition | min_singular |
                                     #   velocity_along | force_along
    aggregate = "min"                # mean | min | smooth_min | cvar [mean]
    # alpha = 0.1                    # cvar: the worst fraction [0.1]
    # temperature = 0.01             # smooth_min: its temperature (the measure's units)
    # name = "worst_conditioning"    # the term's name [<measure>_<aggregate>]

    [dynamics]                       # optional: torques along the timed path (jaxmorph.Dynamics)
    period = 2.0                     # seconds per cycle, or speed = ... (m/s); exactly one
    torque_limit = 10.0              # optional, N m: one number or one per joint
    speed_limit = 6.0                # optional, rad/s: one number or one per joint
    [dynamics.mass]                  # optional (jaxmorph.MassModel) [its defaults]
    density = 2700.0                 # kg/m^3; also outer_radius, inner_radius (m), motor_mass
    payload = 1.0                    #   (kg: one number or one per joint), payload (kg) and
    gravity = 9.81                   #   gravity (m/s^2 along -y; 0: a horizontal plane)

    [reward]
    kind = "hybrid"                  # raw | norm | band | hybrid | relative [hybrid]
    # [reward.terms]                 # or a composed reward instead of kind: term = weight, over
    # inverse_condition_min = 1.0    #   the terms, the criteria and the dynamics terms
    # unreach_penalty = -1.0
    n_points = 720                   # path samples [720; all points for points]
    temperature = 0.001              # optional: smooth feasibility (metres)
    [reward.weights]                 # optional, each key optional [the paper's: 5, 5, 5, 0.5]
    unr = 5.0
    inner = 5.0
    outer = 5.0
    length = 0.5

Degrees (``limits_unit = "deg"``) are converted to the float64 nearest to ``x pi / 180`` (correctly
rounded, so ``180`` is exactly ``numpy.pi`` and ``[-180, 180]`` is a free joint).

**Errors.** A malformed file raises one :class:`ValueError` whose message starts with the file, the
line and the dotted key, ``cell.toml:12: arm.limits[0]: ...`` (``scene.obstacle[1].radius`` is the
second obstacle's radius): TOML syntax errors, unknown keys (the message lists the allowed ones),
missing keys (the line of their table), wrong types, and every error of the library's constructors
(a length out of range, a non-convex polygon, ...), which name the value they refuse. Lines are
found by :func:`key_lines`, which maps every key of a TOML text to the line it is written on.
"""

from __future__ import annotations

import bisect
import math
import re
import tomllib
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable

import numpy as np

from jaxmorph.cell import BRANCHES, ArmSpace
from jaxmorph.criteria import Criterion
from jaxmorph.dynamics import Dynamics, MassModel
from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH
from jaxmorph.problem import Problem
from jaxmorph.reward import REWARD_KINDS, Weights
from jaxmorph.scene import Disc, HalfPlane, Polygon, Scene
from jaxmorph.regions import SAMPLINGS, AnnulusRegion, DiscRegion, PolygonRegion, Polyline, RectangleRegion, Spline
from jaxmorph.tasks import Circle, Ellipse, Points, Rectangle

__all__ = ["load", "loads", "key_lines", "radians"]

# ------------------------------------------------------------------------------------------------
# Where each key is: a scanner of (valid) TOML text.
# ------------------------------------------------------------------------------------------------

_BARE = re.compile(r"[A-Za-z0-9_-]+")
_SCALAR = re.compile(r"[^,\]}#\r\n]*")


class _Scanner:
    """Walks a TOML text that ``tomllib`` accepted, recording the offset of every key, table
    header and array element under its dotted path (``a.b[2].c``)."""

    def __init__(self, text: str):
        self.text, self.i, self.found = text, 0, {}
        self.arrays: dict[str, int] = {}  # array-of-tables path -> index of its last element

    def record(self, path: str, pos: int) -> None:
        self.found.setdefault(path, pos)

    def peek(self, s: str) -> bool:
        return self.text.startswith(s, self.i)

    def skip(self, newlines: bool) -> None:
        """Skip blanks and comments (and newlines when ``newlines``)."""
        chars = " \t\r\n" if newlines else " \t"
        while self.i < len(self.text):
            c = self.text[self.i]
            if c in chars:
                self.i += 1
            elif c == "#":
                end = self.text.find("\n", self.i)
                self.i = len(self.text) if end < 0 else end
            else:
                return

    def string(self) -> str:
        """Consume a string at ``i``; return its source text."""
        t, start = self.text, self.i
        if t.startswith('"""', start) or t.startswith("'''", start):
            self.i = self._close_multiline(start, t[start] * 3)
            return t[start : self.i]
        q, j = t[start], start + 1
        while t[j] != q:
            j += 2 if q == '"' and t[j] == "\\" else 1
        self.i = j + 1
        return t[start : self.i]

    def _close_multiline(self, start: int, q: str) -> int:
        """The end of a multi-line string opened at ``start``: its first unescaped run of three or
        more quotes (up to five: two may belong to the content)."""
        t, j = self.text, start + 3
        while True:
            if q == '"""' and t[j] == "\\":
                j += 2
            elif t.startswith(q, j):
                k = j
                while k < len(t) and t[k] == q[0] and k - j < 5:
                    k += 1
                return k
            else:
                j += 1

    def key(self) -> list[str]:
        """A (dotted) key at ``i``: its parts."""
        parts = []
        while True:
            self.skip(False)
            if self.peek('"') or self.peek("'"):
                raw = self.string()
                parts.append(tomllib.loads(f"k = {raw}")["k"])
            else:
                m = _BARE.match(self.text, self.i)
                parts.append(m.group(0))
                self.i = m.end()
            self.skip(False)
            if not self.peek("."):
                return parts
            self.i += 1

    def value(self, path: str) -> None:
        self.skip(False)
        t = self.text
        if self.peek("["):
            self.i += 1
            n = 0
            while True:
                self.skip(True)
                if self.peek("]"):
                    self.i += 1
                    return
                self.record(f"{path}[{n}]", self.i)
                self.value(f"{path}[{n}]")
                self.skip(True)
                if self.peek(","):
                    self.i += 1
                n += 1
        elif self.peek("{"):
            self.i += 1
            while True:
                self.skip(True)
                if self.peek("}"):
                    self.i += 1
                    return
                if self.peek(","):
                    self.i += 1
                    continue
                self.pair(path)
        elif self.peek('"') or self.peek("'"):
            self.string()
        else:  # a number, boolean or date: up to a delimiter
            self.i = _SCALAR.match(t, self.i).end()

    def pair(self, table: str) -> None:
        pos = self.i
        path = table
        for part in self.key():
            path = f"{path}.{part}" if path else part
            self.record(path, pos)
        self.skip(False)
        self.i += 1  # "="
        self.value(path)

    def header(self) -> str:
        pos, many = self.i, self.peek("[[")
        self.i += 2 if many else 1
        parts = self.key()
        self.i += 2 if many else 1
        path = ""
        for k, part in enumerate(parts):
            path = f"{path}.{part}" if path else part
            if many and k == len(parts) - 1:
                self.record(path, pos)
                self.arrays[path] = self.arrays.get(path, -1) + 1
            if path in self.arrays:
                path = f"{path}[{self.arrays[path]}]"
            self.record(path, pos)
        return path

    def run(self) -> dict[str, int]:
        table = ""
        while True:
            self.skip(True)
            if self.i >= len(self.text):
                break
            if self.peek("["):
                table = self.header()
            else:
                self.pair(table)
        starts = [m.start() for m in re.finditer(r"^", self.text, re.M)]
        return {k: bisect.bisect_right(starts, pos) for k, pos in self.found.items()}


def key_lines(text: str) -> dict[str, int]:
    """The line (1-based) each key of a TOML ``text`` is written on, by dotted path: ``"task"`` (its
    table header), ``"task.width"``, ``"scene.obstacle[1].radius"``, ``"arm.limits[0]"`` (an array
    element's first character, on its own line in a multi-line array), ``"a.b"`` of an inline
    table ``a = {b = 1}``. A table made only by a dotted key or a header below it gets the line of
    its first mention. Raises :class:`tomllib.TOMLDecodeError` when ``text`` is not valid TOML."""
    tomllib.loads(text)  # the scanner assumes valid TOML
    return _Scanner(text).run()


# ------------------------------------------------------------------------------------------------
# Degrees.
# ------------------------------------------------------------------------------------------------

# pi to 60 digits: enough for the correctly rounded float64 of x pi / 180 for any float64 x
_PI = Fraction("3.14159265358979323846264338327950288419716939937510582097494")


def radians(degrees: float) -> float:
    """``degrees`` in radians: the float64 nearest to ``degrees * pi / 180`` (so ``radians(180)``
    is ``math.pi`` and ``radians(90)`` is ``math.pi / 2``, exactly)."""
    if not math.isfinite(degrees):
        return float(degrees)
    return float(Fraction(degrees) * _PI / 180)


# ------------------------------------------------------------------------------------------------
# Reading a file: the schema, checked key by key.
# ------------------------------------------------------------------------------------------------


class _File:
    """The text of a problem file and where its keys are, for messages ``source:line: key: ...``."""

    def __init__(self, text: str, source: str):
        self.source, self.lines = source, key_lines(text)

    def line(self, key: str) -> int | None:
        """The line of ``key``, else of the nearest enclosing key written in the file."""
        while key:
            if key in self.lines:
                return self.lines[key]
            key = re.sub(r"(\.[^.\[\]]+|\[\d+\])$", "", key) if re.search(r"[.\[]", key) else ""
        return None

    def error(self, key: str, message: str) -> ValueError:
        line = self.line(key)
        where = self.source if line is None else f"{self.source}:{line}"
        return ValueError(f"{where}: {key}: {message}")


def _join(table: str, key: str) -> str:
    return f"{table}.{key}" if table else key


def _table(f: _File, value: Any, key: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
    """``value`` as a table with keys from ``allowed`` only, and every key of ``required``."""
    if not isinstance(value, dict):
        what = f"[{key}]" if key else "a table"
        raise f.error(key, f"must be a table ({what}), got {_show(value)}")
    for k in value:
        if k not in allowed:
            raise f.error(_join(key, k), f"unknown key {k!r}; allowed{' in [' + key + ']' if key else ''}: "
                                         f"{', '.join(allowed)}")
    for k in required:
        if k not in value:
            raise f.error(_join(key, k), f"missing (required{' in [' + key + ']' if key else ''}: "
                                         f"{', '.join(required)})")
    return value


def _show(value: Any) -> str:
    kind = {bool: "a boolean", str: "a string", list: "an array", dict: "a table", int: "an integer",
            float: "a number"}.get(type(value), type(value).__name__)
    text = repr(value)
    return f"{kind} ({text if len(text) <= 60 else text[:57] + '...'})"


def _number(f: _File, value: Any, key: str, scale: Callable[[float], float] | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise f.error(key, f"must be a number, got {_show(value)}")
    if not math.isfinite(value):
        raise f.error(key, f"must be a finite number, got {value!r}")
    return float(value) if scale is None else scale(float(value))


def _integer(f: _File, value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise f.error(key, f"must be an integer, got {_show(value)}")
    return value


def _string(f: _File, value: Any, key: str, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(value, str):
        raise f.error(key, f"must be a string, got {_show(value)}")
    if choices is not None and value not in choices:
        raise f.error(key, f"unknown value {value!r}; accepted: {', '.join(choices)}")
    return value


def _array(f: _File, value: Any, key: str, n: int | None = None, what: str = "entries") -> list:
    if not isinstance(value, list):
        raise f.error(key, f"must be an array of {'' if n is None else n} {what}".replace("  ", " ")
                      + f", got {_show(value)}")
    if n is not None and len(value) != n:
        raise f.error(key, f"must have {n} {what}, got {len(value)}")
    return value


def _point(f: _File, value: Any, key: str) -> tuple[float, float]:
    v = _array(f, value, key, 2, "numbers [x, y]")
    return tuple(_number(f, x, f"{key}[{i}]") for i, x in enumerate(v))


def _bound(f: _File, value: Any, key: str, scale=None, ends=("low", "high")):
    """A number (fixed) or ``[low, high]`` (a design variable)."""
    if isinstance(value, list):
        pair = _array(f, value, key, 2, f"numbers [{ends[0]}, {ends[1]}]")
        lo, hi = (_number(f, x, f"{key}[{i}]") for i, x in enumerate(pair))
        if lo > hi:
            raise f.error(key, f"{ends[0]} must not exceed {ends[1]}, got [{lo!r}, {hi!r}]")
        return (lo, hi) if scale is None else (scale(lo), scale(hi))
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise f.error(key, f"must be a number (fixed) or [low, high] (a design variable), got {_show(value)}")
    return _number(f, value, key, scale)


def _build(f: _File, fn: Callable[[], Any], names: dict[str, str], fallback: str):
    """``fn()``, its ValueError or TypeError turned into one naming the file, the key and its line:
    the key of the argument name (a key of ``names``) the message mentions first, else ``fallback``."""
    try:
        return fn()
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        hits = [(m.start(), -len(name), key) for name, key in names.items()
                if (m := re.search(rf"(?<![\w.\[]){re.escape(name)}(?![\w\[])", msg))]
        raise f.error(min(hits)[2] if hits else fallback, msg) from None


_TASKS = {
    "circle": (Circle, ("radius",)),
    "ellipse": (Ellipse, ("a", "b")),
    "rectangle": (Rectangle, ("width", "height")),
    "points": (Points, ("xy",)),
    "disc_region": (DiscRegion, ("radius",)),
    "annulus_region": (AnnulusRegion, ("inner", "outer")),
    "rectangle_region": (RectangleRegion, ("width", "height")),
    "polygon_region": (PolygonRegion, ("vertices",)),
    "polyline": (Polyline, ("vertices",)),
    "spline": (Spline, ("control_points",)),
}
# the optional keys of each kind (every other kind: center)
_OPTIONAL = {"points": ("weights",), "polyline": ("closed", "center"), "spline": ("closed", "center")}
_REGION_KINDS = ("disc_region", "annulus_region", "rectangle_region", "polygon_region")


def _points(f: _File, value: Any, key: str, one: str = "point") -> list:
    pts = _array(f, value, key, what=f"{'vertices' if one == 'vertex' else one + 's'} [x, y]")
    if not pts:
        raise f.error(key, f"must hold at least one {one} [x, y]")
    return [_point(f, p, f"{key}[{i}]") for i, p in enumerate(pts)]


def _task(f: _File, doc: dict):
    t = doc.get("task")
    if t is None:
        raise f.error("task", f"missing table [task] (the path: kind = {' | '.join(_TASKS)})")
    kind = _string(f, _table(f, t, "task", tuple(t) if isinstance(t, dict) else (), ("kind",))["kind"],
                   "task.kind", tuple(_TASKS))
    cls, sizes = _TASKS[kind]
    extra = _OPTIONAL.get(kind, ("center",)) + (("sampling",) if kind in _REGION_KINDS else ())
    _table(f, t, "task", ("kind",) + sizes + extra, ("kind",) + sizes)
    if kind == "points":
        args = {"xy": _points(f, t["xy"], "task.xy")}
        if "weights" in t:
            w = _array(f, t["weights"], "task.weights", what="numbers")
            args["weights"] = [_number(f, x, f"task.weights[{i}]") for i, x in enumerate(w)]
    elif "vertices" in sizes:
        args = {"vertices": _points(f, t["vertices"], "task.vertices", "vertex")}
    elif "control_points" in sizes:
        args = {"control_points": _points(f, t["control_points"], "task.control_points")}
    else:
        args = {k: _number(f, t[k], f"task.{k}") for k in sizes}
    if "center" in t:
        args["center"] = _point(f, t["center"], "task.center")
    if "sampling" in t:
        args["sampling"] = _string(f, t["sampling"], "task.sampling", SAMPLINGS)
    if "closed" in t:
        if not isinstance(t["closed"], bool):
            raise f.error("task.closed", f"must be true or false, got {_show(t['closed'])}")
        args["closed"] = t["closed"]
    return _build(f, lambda: cls(**args), {k: f"task.{k}" for k in args}, "task")


_ARM_KEYS = ("lengths", "base", "base_angle", "offsets", "limits", "limits_unit", "radius", "branch", "orientation",
             "orientation_offset", "rotation_length")


def _arm(f: _File, doc: dict) -> dict:
    """The keyword arguments of :class:`~jaxmorph.cell.ArmSpace` (without the scene)."""
    a = _table(f, doc.get("arm", {}), "arm", _ARM_KEYS)
    unit = _string(f, a.get("limits_unit", "rad"), "arm.limits_unit", ("rad", "deg"))
    angle = radians if unit == "deg" else None
    kw: dict[str, Any] = {}
    n = 2
    if "lengths" in a:
        n = len(_array(f, a["lengths"], "arm.lengths", what="entries (one per link), each a number or [low, high]"))
        if n < 2:
            raise f.error("arm.lengths", f"must have 2 or more entries (one per link), got {n}")
    for name, scale in (("lengths", None), ("base", None), ("offsets", angle)):
        if name in a:
            count = 2 if name == "base" else n
            what = "entries, each a number or [low, high]" + ("" if name == "base" else " (one per link)")
            entries = _array(f, a[name], f"arm.{name}", count, what)
            kw[name] = [_bound(f, e, f"arm.{name}[{i}]", scale) for i, e in enumerate(entries)]
    for i, length in enumerate(kw.get("lengths", ())):
        if min(np.atleast_1d(length)) < MIN_LENGTH or max(np.atleast_1d(length)) > MAX_LENGTH:
            raise f.error(f"arm.lengths[{i}]", f"a link length must lie in [{MIN_LENGTH:g}, {MAX_LENGTH:g}] m, "
                                               f"got {list(length) if isinstance(length, tuple) else length!r}")
    if "base_angle" in a:
        kw["base_angle"] = _bound(f, a["base_angle"], "arm.base_angle", angle)
    if "limits" in a:
        rows = _array(f, a["limits"], "arm.limits", n, 'entries (one per joint), each [q_min, q_max] or "free"')
        kw["limits"] = []
        for i, row in enumerate(rows):
            key = f"arm.limits[{i}]"
            if row == "free":
                kw["limits"].append(None)
                continue
            if not isinstance(row, list):
                raise f.error(key, f'must be [q_min, q_max] or "free", got {_show(row)}')
            lo, hi = _bound(f, row, key, angle, ("q_min", "q_max"))
            kw["limits"].append((lo, hi))
    if "radius" in a:
        kw["radius"] = _number(f, a["radius"], "arm.radius")
    if "branch" in a:
        kw["branch"] = _string(f, a["branch"], "arm.branch", BRANCHES)
    if "orientation" in a:
        o = a["orientation"]
        if isinstance(o, str):
            kw["orientation"] = _string(f, o, "arm.orientation", ("tangent",))
        elif isinstance(o, bool) or not isinstance(o, (int, float)):
            raise f.error("arm.orientation", f'must be a tool angle (a number) or "tangent", got {_show(o)}')
        else:
            kw["orientation"] = _number(f, o, "arm.orientation", angle)
    if "orientation_offset" in a:
        kw["orientation_offset"] = _number(f, a["orientation_offset"], "arm.orientation_offset", angle)
    if "rotation_length" in a:
        kw["rotation_length"] = _number(f, a["rotation_length"], "arm.rotation_length")
    return kw


_SHAPES = {"disc": (Disc, ("center", "radius")), "polygon": (Polygon, ("vertices",)),
           "halfplane": (HalfPlane, ("point", "normal"))}


def _scene(f: _File, doc: dict) -> Scene | None:
    if "scene" not in doc:
        return None
    s = _table(f, doc["scene"], "scene", ("clearance", "obstacle"))
    obstacles = []
    if "obstacle" in s:
        if not isinstance(s["obstacle"], list):
            raise f.error("scene.obstacle", f"must be an array of tables ([[scene.obstacle]] per obstacle), "
                                            f"got {_show(s['obstacle'])}")
        for i, o in enumerate(s["obstacle"]):
            key = f"scene.obstacle[{i}]"
            kind = _string(f, _table(f, o, key, tuple(o) if isinstance(o, dict) else (), ("kind",))["kind"],
                           f"{key}.kind", tuple(_SHAPES))
            cls, fields = _SHAPES[kind]
            _table(f, o, key, ("kind",) + fields, ("kind",) + fields)
            if kind == "polygon":
                vs = _array(f, o["vertices"], f"{key}.vertices", what="corners [x, y]")
                args = {"vertices": [_point(f, v, f"{key}.vertices[{j}]") for j, v in enumerate(vs)]}
            else:
                args = {k: (_number if k == "radius" else _point)(f, o[k], f"{key}.{k}") for k in fields}
            obstacles.append(_build(f, lambda cls=cls, args=args: cls(**args),
                                    {k: f"{key}.{k}" for k in fields}, key))
    clearance = _number(f, s["clearance"], "scene.clearance") if "clearance" in s else 0.0
    return _build(f, lambda: Scene(tuple(obstacles), clearance), {"clearance": "scene.clearance"}, "scene")


_WEIGHTS = ("unr", "inner", "outer", "length")


_CRITERION_KEYS = ("measure", "aggregate", "alpha", "temperature", "name")
_MASS_KEYS = ("density", "outer_radius", "inner_radius", "motor_mass", "payload", "gravity")


def _number_or_list(f: _File, value: Any, key: str):
    if isinstance(value, list):
        return [_number(f, x, f"{key}[{i}]") for i, x in enumerate(value)]
    return _number(f, value, key)


def _criteria(f: _File, doc: dict) -> tuple:
    tables = _array(f, doc.get("criteria", []), "criteria", what="tables [[criteria]]")
    out = []
    for i, t in enumerate(tables):
        key = f"criteria[{i}]"
        t = _table(f, t, key, _CRITERION_KEYS, ("measure",))
        kw = {k: _string(f, t[k], f"{key}.{k}") for k in ("measure", "aggregate", "name") if k in t}
        kw.update({k: _number(f, t[k], f"{key}.{k}") for k in ("alpha", "temperature") if k in t})
        out.append(_build(f, lambda: Criterion(**kw), {k: f"{key}.{k}" for k in _CRITERION_KEYS}, key))
    return tuple(out)


def _dynamics(f: _File, doc: dict):
    if "dynamics" not in doc:
        return None
    d = _table(f, doc["dynamics"], "dynamics", ("speed", "period", "torque_limit", "speed_limit", "mass"))
    kw = {k: _number(f, d[k], f"dynamics.{k}") for k in ("speed", "period") if k in d}
    kw.update({k: _number_or_list(f, d[k], f"dynamics.{k}") for k in ("torque_limit", "speed_limit") if k in d})
    m = _table(f, d.get("mass", {}), "dynamics.mass", _MASS_KEYS)
    values = {k: _number_or_list(f, m[k], f"dynamics.mass.{k}") for k in _MASS_KEYS if k in m}
    mass = _build(f, lambda: MassModel(**values), {f"model.{k}": f"dynamics.mass.{k}" for k in _MASS_KEYS},
                  "dynamics.mass")
    names = {k: f"dynamics.{k}" for k in ("speed", "period", "torque_limit", "speed_limit")}
    return _build(f, lambda: Dynamics(mass=mass, **kw), names, "dynamics")


def _parse(f: _File, doc: dict) -> Problem:
    _table(f, doc, "", ("name", "task", "arm", "scene", "criteria", "dynamics", "reward"))
    name = _string(f, doc["name"], "name") if "name" in doc else None
    task = _task(f, doc)
    arm = _arm(f, doc)
    scene = _scene(f, doc)
    names = {k: f"arm.{k}" for k in _ARM_KEYS}
    names.update({f"limits[{i}]": f"arm.limits[{i}]" for i in range(len(arm.get("limits", ())))})
    space = _build(f, lambda: ArmSpace(**arm, scene=scene), names, "arm")

    criteria = _criteria(f, doc)
    dynamics = _dynamics(f, doc)
    r = _table(f, doc.get("reward", {}), "reward", ("kind", "terms", "n_points", "temperature", "weights"))
    if "kind" in r and "terms" in r:
        raise f.error("reward.terms", "give either reward.kind or [reward.terms] (a composed reward), not both")
    if "terms" in r:
        t = _table(f, r["terms"], "reward.terms", tuple(r["terms"]) if isinstance(r["terms"], dict) else ())
        kind: Any = {k: _number(f, v, f"reward.terms.{k}") for k, v in t.items()}
    else:
        kind = _string(f, r.get("kind", "hybrid"), "reward.kind", REWARD_KINDS)
    kw: dict[str, Any] = {"kind": kind, "criteria": criteria, "dynamics": dynamics}
    if "n_points" in r:
        kw["n_points"] = _integer(f, r["n_points"], "reward.n_points")
        if isinstance(task, Points) and kw["n_points"] != task.n_points:
            raise f.error("reward.n_points", f"{kw['n_points']} does not match the {task.n_points} points of "
                                             "task.xy (leave n_points out to score every point)")
    if "temperature" in r:
        kw["temperature"] = _number(f, r["temperature"], "reward.temperature")
    if "weights" in r:
        w = _table(f, r["weights"], "reward.weights", _WEIGHTS)
        values = {k: _number(f, w[k], f"reward.weights.{k}") for k in _WEIGHTS if k in w}
        kw["weights"] = _build(f, lambda: Weights(**values), {f"weights.{k}": f"reward.weights.{k}" for k in _WEIGHTS},
                               "reward.weights")
    names = {"reward kind": "reward.kind", "kind=": "reward.kind", "n_points": "reward.n_points",
             "temperature": "reward.temperature", "criteria": "criteria", "dynamics": "dynamics"}
    if isinstance(kind, dict):
        names.update({f"term {k!r}": f"reward.terms.{k}" for k in kind})
        names.update({f"kind[{k!r}]": f"reward.terms.{k}" for k in kind})
    return _build(f, lambda: Problem(task, space, name=name, **kw), names, "reward")


def loads(text: str, source: str = "<string>") -> Problem:
    """The :class:`~jaxmorph.problem.Problem` a TOML ``text`` describes (the schema is in the module
    doc); ``source`` names it in error messages. A malformed text raises :class:`ValueError`
    ``"SOURCE:LINE: KEY: what is wrong"``."""
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column \d+\)|\(at end of document\)", str(exc))
        line = m.group(1) if m and m.group(1) else text.count("\n") + 1 if m else None
        where = source if line is None else f"{source}:{line}"
        raise ValueError(f"{where}: invalid TOML: {exc}") from None
    return _parse(_File(text, source), doc)


def load(path: str | Path) -> Problem:
    """The :class:`~jaxmorph.problem.Problem` of the TOML file at ``path`` (see :func:`loads`); the
    file is read, nothing is written. An unreadable file raises :class:`OSError`; one that is not
    UTF-8 text, or malformed, :class:`ValueError`."""
    path = Path(path)
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    return loads(text, str(path))
