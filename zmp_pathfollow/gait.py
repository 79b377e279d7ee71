"""Gait files (`zmp-pathfollow-gait/1` and `/2`, docs/gait_format.md): the joint path q_d(s), the ZMP
path l_d(s) and, in version 2, an optional foot-rotation phase.

q_d(s) is a polynomial per role, coefficients highest power first (seed eq. 33 for degree 4);
l_d(s) = start + (end - start) s. With a foot rotation from s_r on (`FootRotation`), l_d runs from
start at s = 0 to the toe at s = s_r and stays there, and the stance foot's pitch follows
θ_d(s) = Σ b_k (s - s_r)^k (k >= 2) after s_r. Evaluation is vectorised over s.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .description import ROLES, RobotDescription
from .errors import GaitError

FORMAT = "zmp-pathfollow-gait/1"
#: Version 2 adds the optional `foot_rotation` key (docs/gait_format.md); version-1 files stay version 1.
FORMAT_V2 = "zmp-pathfollow-gait/2"
FORMATS = (FORMAT, FORMAT_V2)
#: The gait the package ships (designed by `scripts.design_gait`; its record is in the file).
DEFAULT_GAIT = Path(__file__).resolve().parent / "data" / "default_gait.json"

_TOP_KEYS = {"format", "description", "joint_path", "zmp_path"}
_TOP_KEYS_V2 = _TOP_KEYS | {"foot_rotation"}
_REQUIRED_TOP = {"format", "joint_path", "zmp_path"}


def _poly_derivative(coeffs: np.ndarray) -> np.ndarray:
    """Row-wise derivative of highest-power-first coefficient rows, keeping the column count."""
    deg = coeffs.shape[1] - 1
    powers = np.arange(deg, 0, -1, dtype=float)
    out = np.zeros_like(coeffs)
    out[:, 1:] = coeffs[:, :-1] * powers
    return out


@dataclass(frozen=True)
class FootRotation:
    """The rotation phase of a version-2 gait: from s_r = `start` in (0, 1) the stance foot turns about
    its toe edge with pitch θ_d(s) = Σ b_k σ^k, σ = s - s_r, `coefficients` = (b_n, ..., b_2) highest
    power first down to σ² (θ_d and θ_d' vanish at s_r, so the foot leaves the ground with zero angle and
    rate); θ_d = 0 for s <= s_r. Pitch about +y [rad]: positive lifts the heel about the toe."""

    start: float
    coefficients: tuple[float, ...]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start) and 0.0 < self.start < 1.0):
            raise GaitError(f"foot_rotation.start = {self.start} must lie in (0, 1)", key="foot_rotation.start")
        coeffs = tuple(float(v) for v in self.coefficients)
        if not coeffs or not all(math.isfinite(v) for v in coeffs):
            raise GaitError("foot_rotation.coefficients must be a non-empty list of finite numbers",
                            key="foot_rotation.coefficients")
        object.__setattr__(self, "coefficients", coeffs)

    def pitch(self, s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ_d(s), θ_d'(s), θ_d''(s) [rad, rad, rad]: zero before s_r, the rotation phase's from s_r on
        (θ_d'' jumps there, from 0 to 2 b₂)."""
        s = np.asarray(s, dtype=float)
        sigma = s - self.start
        full = np.array(self.coefficients + (0.0, 0.0))  # the σ¹ and σ⁰ terms are zero
        d1 = np.polyder(full)
        d2 = np.polyder(d1)
        flat = sigma < 0.0
        return tuple(np.where(flat, 0.0, np.polyval(c, sigma)) for c in (full, d1, d2))

    def to_dict(self) -> dict:
        """The `foot_rotation` object of a version-2 file."""
        return {"start": float(self.start), "coefficients": [float(v) for v in self.coefficients]}


@dataclass(frozen=True)
class Gait:
    """One step of a periodic gait: q_d(s) in role order and l_d(s), for s in [0, 1].

    `coefficients` is 6 x (d+1), highest power first, every row padded with leading zeros to the
    largest degree d; `degrees` keeps each role's own degree so that saving writes what was read.
    `foot_rotation` (version 2) adds the rotation phase; `zmp_end` is then the toe's x, which l_d
    reaches at its start. `version` is the file format's (1 or 2), which saving keeps.
    """

    coefficients: np.ndarray
    zmp_start: float
    zmp_end: float
    description: str = ""
    degrees: tuple[int, ...] = ()
    source: str | None = None
    foot_rotation: FootRotation | None = None
    version: int = 1
    _stack: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = np.array(self.coefficients, dtype=float)
        if c.ndim != 2 or c.shape[0] != len(ROLES) or c.shape[1] < 2:
            raise GaitError(f"coefficients must be a 6 x (degree+1) array, got shape {c.shape}",
                            path=self.source, key="joint_path.coefficients")
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)
        if self.foot_rotation is not None and self.version < 2:
            object.__setattr__(self, "version", 2)
        if not self.degrees:
            object.__setattr__(self, "degrees", (c.shape[1] - 1,) * len(ROLES))
        d1 = _poly_derivative(c)
        stack = np.vstack((c, d1, _poly_derivative(d1)))
        stack.setflags(write=False)
        object.__setattr__(self, "_stack", stack)

    @property
    def derivative_stack(self) -> np.ndarray:
        """Rows of q_d, q_d', q_d'' coefficients (18 x (d+1), highest power first, read-only)."""
        return self._stack

    @property
    def degree(self) -> int:
        """Largest polynomial degree among the roles."""
        return self.coefficients.shape[1] - 1

    def path(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d(s), q_d'(s), q_d''(s) at a scalar s (one matrix-vector product)."""
        powers = s ** np.arange(self.degree, -1, -1, dtype=float)
        out = self._stack @ powers
        return out[:6], out[6:12], out[12:]

    def path_grid(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d, q_d', q_d'' on an array of s, each of shape (len(s), 6)."""
        s = np.asarray(s, dtype=float)
        powers = s[:, None] ** np.arange(self.degree, -1, -1, dtype=float)[None, :]
        out = powers @ self._stack.T
        return out[:, :6], out[:, 6:12], out[:, 12:]

    def zmp(self, s: float | np.ndarray) -> float | np.ndarray:
        """l_d(s) = start + (end - start) s [m]; with a foot rotation, start + (toe - start) s / s_r up
        to s_r and the toe after it."""
        if self.foot_rotation is None:
            return self.zmp_start + self.zmp_slope * s
        return self.zmp_start + self.zmp_slope * np.minimum(s, self.foot_rotation.start)

    def path_sdot(self, dq: np.ndarray, s: float = 0.0) -> float:
        """ṡ minimising |q̇ - q_d'(s) ṡ|² (eq. 32): q_d'(s)ᵀ q̇ / |q_d'(s)|²."""
        tangent = self.path(s)[1]
        return float(tangent @ dq) / float(tangent @ tangent)

    @property
    def zmp_slope(self) -> float:
        """dl_d/ds [m] (of the flat-foot phase, with a foot rotation)."""
        if self.foot_rotation is None:
            return self.zmp_end - self.zmp_start
        return (self.zmp_end - self.zmp_start) / self.foot_rotation.start

    def require_flat_foot(self, what: str) -> None:
        """`GaitError` naming `what` when the gait has a foot-rotation phase, which `what` cannot take."""
        if self.foot_rotation is not None:
            raise GaitError(f"the gait has a foot-rotation phase from s = {self.foot_rotation.start:g}, which "
                            f"{what} does not take yet (flat-foot gaits only)", path=self.source, key="foot_rotation")

    def check_zmp_on_sole(self, robot: RobotDescription) -> None:
        """Raise `GaitError` if l_d(s) leaves [heel_x, toe_x] of the robot's sole (it is linear in s)."""
        for key, value in (("zmp_path.start", self.zmp_start), ("zmp_path.end", self.zmp_end)):
            if not robot.heel_x <= value <= robot.toe_x:
                raise GaitError(f"{key} = {value} m leaves the sole [{robot.heel_x}, {robot.toe_x}] m",
                                path=self.source, key=key)

    def to_dict(self) -> dict:
        """The gait as a JSON object of its own format version (a rotation gait is version 2)."""
        coeffs = {role: [float(v) for v in row[len(row) - 1 - deg:]]
                  for role, row, deg in zip(ROLES, self.coefficients, self.degrees, strict=True)}
        out = {
            "format": FORMAT if self.version == 1 else FORMAT_V2,
            "description": self.description,
            "joint_path": {"basis": "monomial", "coefficients": coeffs},
            "zmp_path": {"start": float(self.zmp_start), "end": float(self.zmp_end)},
        }
        if self.foot_rotation is not None:
            out["zmp_path"] = {"start": float(self.zmp_start)}
            out["foot_rotation"] = self.foot_rotation.to_dict()
        return out


def _number(value: object, key: str, path: str | None) -> float:
    try:  # JSON integers are unbounded: one beyond a float's range is as bad as an infinity
        number = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        shown = f"an integer of {len(str(value))} digits" if isinstance(value, int) else repr(value)
        raise GaitError(f"{key} must be a finite number, got {shown}", path=path, key=key)
    return number


def _check_keys(obj: object, allowed: set[str], required: set[str], where: str, path: str | None) -> dict:
    if not isinstance(obj, dict):
        raise GaitError(f"{where or 'gait file'} must be a JSON object, got {type(obj).__name__}",
                        path=path, key=where or None)
    for key in obj:
        if key not in allowed:
            name = f"{where}.{key}" if where else key
            raise GaitError(f"unknown key '{name}' (allowed: {', '.join(sorted(allowed))})", path=path, key=name)
    for key in sorted(required):
        if key not in obj:
            name = f"{where}.{key}" if where else key
            raise GaitError(f"missing key '{name}'", path=path, key=name)
    return obj


def gait_from_dict(obj: object, source: str | None = None,
                   robot: RobotDescription | None = None) -> Gait:
    """Validate a `zmp-pathfollow-gait/1` or `/2` object and build the `Gait`; errors name the key."""
    fmt = obj.get("format") if isinstance(obj, dict) else None
    version = FORMATS.index(fmt) + 1 if fmt in FORMATS else None
    top = _check_keys(obj, _TOP_KEYS_V2 if version == 2 else _TOP_KEYS, _REQUIRED_TOP, "", source)
    if version is None:
        raise GaitError(f"format is {top['format']!r}, expected {FORMAT!r} or {FORMAT_V2!r}", path=source,
                        key="format")
    description = top.get("description", "")
    if not isinstance(description, str):
        raise GaitError("description must be a string", path=source, key="description")
    jp = _check_keys(top["joint_path"], {"basis", "coefficients"}, {"basis", "coefficients"},
                     "joint_path", source)
    if jp["basis"] != "monomial":
        raise GaitError(f"joint_path.basis is {jp['basis']!r}, only 'monomial' is defined",
                        path=source, key="joint_path.basis")
    coeffs = _check_keys(jp["coefficients"], set(ROLES), set(ROLES), "joint_path.coefficients", source)
    rows = []
    for role in ROLES:
        key = f"joint_path.coefficients.{role}"
        values = coeffs[role]
        if not isinstance(values, list) or not values:
            raise GaitError(f"{key} must be a non-empty list of numbers", path=source, key=key)
        rows.append([_number(v, f"{key}[{i}]", source) for i, v in enumerate(values)])
    degrees = tuple(len(r) - 1 for r in rows)
    if min(degrees) < 1:
        role = ROLES[degrees.index(min(degrees))]
        raise GaitError(f"joint_path.coefficients.{role} has degree 0; a joint path needs degree >= 1",
                        path=source, key=f"joint_path.coefficients.{role}")
    width = max(degrees) + 1
    matrix = np.array([[0.0] * (width - len(r)) + r for r in rows])
    robot = robot or RobotDescription()
    rotation = None
    if "foot_rotation" in top:
        fr = _check_keys(top["foot_rotation"], {"start", "coefficients"}, {"start", "coefficients"},
                         "foot_rotation", source)
        values = fr["coefficients"]
        if not isinstance(values, list) or not values:
            raise GaitError("foot_rotation.coefficients must be a non-empty list of numbers (highest power first, "
                            "down to the sigma^2 term)", path=source, key="foot_rotation.coefficients")
        start = _number(fr["start"], "foot_rotation.start", source)
        try:
            rotation = FootRotation(start, tuple(_number(v, f"foot_rotation.coefficients[{i}]", source)
                                                 for i, v in enumerate(values)))
        except GaitError as exc:  # FootRotation's own check, with the file's name
            raise GaitError(str(exc), path=source, key=exc.key) from None
        # with a rotation the ZMP path ends at the toe at s_r: its end is the robot's, not the file's
        zp = _check_keys(top["zmp_path"], {"start"}, {"start"}, "zmp_path", source)
        end = robot.toe_x
    else:
        zp = _check_keys(top["zmp_path"], {"start", "end"}, {"start", "end"}, "zmp_path", source)
        end = _number(zp["end"], "zmp_path.end", source)
    gait = Gait(coefficients=matrix, zmp_start=_number(zp["start"], "zmp_path.start", source), zmp_end=end,
                description=description, degrees=degrees, source=source, foot_rotation=rotation, version=version)
    gait.check_zmp_on_sole(robot)
    return gait


class _DuplicateKey(ValueError):
    def __init__(self, key: str):
        self.key = key
        super().__init__(key)


def _unique_keys(pairs: list[tuple[str, object]]) -> dict:
    """A JSON object's dict, refusing a key given twice (`json.loads` would keep the last silently)."""
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def load_gait(path: str | Path = DEFAULT_GAIT, robot: RobotDescription | None = None) -> Gait:
    """Read and validate a gait file; `GaitError` names the file and the offending key."""
    spath = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise GaitError("gait file not found", path=spath) from None
    except OSError as exc:
        raise GaitError(f"cannot read gait file ({exc.strerror})", path=spath) from None
    except UnicodeDecodeError as exc:
        raise GaitError(f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}), "
                        "so not a gait file", path=spath) from None
    try:
        obj = json.loads(text, object_pairs_hook=_unique_keys)
    except RecursionError:
        raise GaitError("JSON nested too deeply to be a gait file", path=spath) from None
    except _DuplicateKey as exc:
        raise GaitError(f"key '{exc.key}' appears twice in one object (a later value would silently win)",
                        path=spath, key=exc.key) from None
    except json.JSONDecodeError as exc:
        raise GaitError(f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})",
                        path=spath) from None
    return gait_from_dict(obj, source=spath, robot=robot)


def save_gait(gait: Gait, path: str | Path) -> None:
    """Write a gait file in its format version (`zmp-pathfollow-gait/1`, or `/2` with a foot rotation)."""
    Path(path).write_text(json.dumps(gait.to_dict(), indent=2) + "\n")
