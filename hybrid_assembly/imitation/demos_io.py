"""Demonstration trajectories of the L insertion: file formats, loader, resampler, validator.

A demonstration is a time series of object poses ``p = (x, y, z, phi, theta, psi)`` in the
task frame (fixture G): positions in metres, Euler angles in radians with
``R = Rz(psi) Ry(theta) Rx(phi)`` (the convention of :mod:`hybrid_assembly.robot.spatial`), time in
seconds. The seated goal pose is ``p_h = 0``. The paper records every 4 ms (bilateral
teleoperation, 250 Hz) or every 10 ms (AR markers, 100 Hz).

Two open formats hold one demonstration each; both carry the same header fields.

CSV (``.csv``)::

    # format: hybrid-assembly-demo
    # version: 1
    # units: {"position": "m", "angle": "rad", "time": "s"}
    # frame: task frame (fixture G), seated goal at 0
    # euler: R = Rz(psi) Ry(theta) Rx(phi)
    # rate_hz: 250.0
    # source: bilateral
    time,x,y,z,phi,theta,psi
    0.0,0.012,0.0,0.035,0.0,0.30,0.0
    ...

  The ``# key: value`` comment lines are optional and may only come before the header line.
  A value that parses as JSON is read as JSON (numbers, dicts, quoted strings), anything else
  as the plain string. The header line must hold exactly the columns
  ``time,x,y,z,phi,theta,psi`` (any order is read, this order is written). Row 1 is the first
  data row below the header line; blank lines are skipped and not counted.

NPZ (``.npz``): arrays ``time`` ``[T]``, ``pose`` ``[T, 6]`` (columns as in the CSV) and
``header``, a string array holding one JSON object: ``{"format": "hybrid-assembly-demo",
"version": 1, "units": {...}, "frame": ..., "euler": ..., "rate_hz": ..., "source": ...,
"split": "train" | "validation" | ...}`` plus any user metadata. Row ``i`` is ``pose[i - 1]``.

:func:`load` and :func:`load_dir` validate what they read and raise :class:`DemoFormatError`
listing every problem (file, row, column) rather than dropping or repairing data;
:func:`validate` returns the same problems as a list, :func:`validate_main` prints them.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import pathlib
import zipfile
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

FORMAT = "hybrid-assembly-demo"
"""Value of the ``format`` header field."""
VERSION = 1
"""Current format version (``version`` header field)."""
COLUMNS: tuple[str, ...] = ("time", "x", "y", "z", "phi", "theta", "psi")
"""CSV columns, in the order written."""
POSE_COLUMNS: tuple[str, ...] = COLUMNS[1:]
"""Names of the six pose components (columns of ``Demo.pose``)."""
UNITS: dict[str, str] = {"position": "m", "angle": "rad", "time": "s"}
FRAME = "task frame (fixture G), seated goal at 0"
EULER = "R = Rz(psi) Ry(theta) Rx(phi)"
SUFFIXES: tuple[str, ...] = (".csv", ".npz")
"""File suffixes holding demonstrations."""
RATES_HZ: dict[str, float] = {"bilateral": 250.0, "ar_marker": 100.0}
"""Recording rates in the paper: every 4 ms (bilateral teleoperation) or 10 ms (AR markers)."""

_STANDARD_KEYS = ("format", "version", "units", "frame", "euler", "rate_hz", "source")
_NPZ_ARRAYS = ("time", "pose", "header")


# ---------------------------------------------------------------------------------------------
# Data types
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Demo:
    """One demonstration: object poses in the task frame against time.

    The arrays are copied to float64 and made read-only on construction. Construction checks
    shapes only; use :func:`validate_demo` for the content checks.

    Attributes:
        time: ``[T]`` timestamps in seconds.
        pose: ``[T, 6]`` poses ``(x, y, z, phi, theta, psi)``; metres and radians.
        source: Where the demo comes from: ``"bilateral"``, ``"ar_marker"``, ``"generated"``,
            ``"user"``, ...
        name: Identifier; :func:`load` uses the file name without its suffix.
        meta: Header fields and free-form metadata (JSON-serialisable values to be saved).
    """

    time: np.ndarray
    pose: np.ndarray
    source: str = "user"
    name: str = ""
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        time = np.array(self.time, dtype=np.float64)
        pose = np.array(self.pose, dtype=np.float64)
        if time.ndim != 1:
            raise ValueError(f"Demo {self.name!r}: time must have shape [T], got {time.shape}")
        if pose.ndim != 2 or pose.shape[1] != 6:
            raise ValueError(f"Demo {self.name!r}: pose must have shape [T, 6] (x, y, z, phi, theta, psi), "
                             f"got {pose.shape}")
        if pose.shape[0] != time.shape[0]:
            raise ValueError(f"Demo {self.name!r}: time has {time.shape[0]} samples but pose has {pose.shape[0]}")
        if not isinstance(self.source, str) or not isinstance(self.name, str):
            raise TypeError(f"Demo: source and name must be str, got {type(self.source).__name__} and "
                            f"{type(self.name).__name__}")
        time.setflags(write=False)
        pose.setflags(write=False)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "meta", dict(self.meta))

    @property
    def n_samples(self) -> int:
        """Number of samples ``T``."""
        return int(self.time.shape[0])

    @property
    def duration(self) -> float:
        """``t_end - t0`` in seconds (0 for fewer than 2 samples)."""
        return float(self.time[-1] - self.time[0]) if self.n_samples >= 2 else 0.0

    @property
    def rate_hz(self) -> float | None:
        """Sample rate from the median time step, or None where it is undefined."""
        return _rate_hz(self.time)

    def __repr__(self) -> str:
        return (f"Demo(name={self.name!r}, source={self.source!r}, samples={self.n_samples}, "
                f"duration={self.duration:.3f} s, rate_hz={self.rate_hz})")


@dataclasses.dataclass(frozen=True)
class Problem:
    """One problem found in a demonstration file.

    Attributes:
        file: The file (or folder) as given to the validator.
        row: 1-based data row (row 1 is the first sample), or None for the whole file.
        column: Column name (``time``, ``x``, ..., ``psi``), or None.
        message: What is wrong and, where known, how to fix it.
        check: Short machine-readable name of the check, e.g. ``"angle_wrap"``.
    """

    file: str
    row: int | None
    column: str | None
    message: str
    check: str = ""

    def __str__(self) -> str:
        where = []
        if self.row is not None:
            where.append(f"row {self.row}")
        if self.column is not None:
            where.append(f"column {self.column}")
        return f"{self.file}: {', '.join(where)}: {self.message}" if where else f"{self.file}: {self.message}"


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Thresholds of the validator.

    Attributes:
        goal_position: Largest distance [m] of the final position from ``p_h = 0``.
        goal_rotation: Largest norm [rad] of the final (wrapped) Euler angles.
        max_position: Largest ``|x|, |y|, |z|`` [m] before the column looks like millimetres.
        max_angle: Largest ``|phi|, |theta|, |psi|`` [rad] before the column looks like degrees.
        max_angle_step: Largest change [rad] of an angle between consecutive rows before it
            counts as a wrap.
        step_deviation: Largest relative deviation of a time step from the median step.
        max_reports: Most problems of one check and column reported one by one; the rest are
            counted in one summary problem.
    """

    goal_position: float = 0.005
    goal_rotation: float = 0.1
    max_position: float = 1.0
    max_angle: float = 2.0 * math.pi
    max_angle_step: float = math.pi
    step_deviation: float = 0.25
    max_reports: int = 10

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Tolerances.{f.name} must be a positive finite number, got {v!r}")


DEFAULT_TOLERANCES = Tolerances()


class DemoFormatError(ValueError):
    """A demonstration file is invalid; ``problems`` lists why, ``str()`` one line each."""

    def __init__(self, problems: Sequence[Problem]):
        self.problems: tuple[Problem, ...] = tuple(problems)
        n = len(self.problems)
        super().__init__(f"invalid demonstration data ({n} problem{'s' if n != 1 else ''}):\n"
                         + format_problems(self.problems))


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------


def _jsonable(value: Any, where: str) -> Any:
    """``value`` with numpy scalars/arrays turned into Python; TypeError if not JSON-able."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _jsonable(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, where) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"metadata {where} = {value!r} ({type(value).__name__}) cannot be saved; "
                    "use JSON values (str, number, bool, None, list, dict)")


def _header(demo: Demo, split: str | None = None) -> dict[str, Any]:
    """The header fields of ``demo``: standard fields first, then the rest of ``demo.meta``."""
    hdr: dict[str, Any] = {"format": FORMAT, "version": VERSION, "units": dict(UNITS), "frame": FRAME,
                           "euler": EULER, "rate_hz": demo.rate_hz, "source": demo.source}
    for k, v in demo.meta.items():
        if not isinstance(k, str) or not k.strip() or k != k.strip() or ":" in k or "\n" in k:
            raise ValueError(f"Demo {demo.name!r}: metadata key {k!r} cannot be saved; keys must be non-empty "
                             "strings without ':', newlines or surrounding spaces")
        if k not in _STANDARD_KEYS:
            hdr[k] = _jsonable(v, k)
    if split is not None:
        if not isinstance(split, str):
            raise TypeError(f"split must be a str such as 'train' or 'validation', got {split!r}")
        hdr["split"] = split
    return hdr


def _check_suffix(path: pathlib.Path, suffix: str, fn: str) -> None:
    if path.suffix.lower() != suffix:
        raise ValueError(f"{fn} writes {suffix} files; got {str(path)!r} (load() picks the format by suffix)")


def _meta_text(value: Any) -> str:
    """How a header value is written after ``# key:`` so that :func:`_parse_meta_value` reads it back."""
    if isinstance(value, str):
        try:
            json.loads(value)
            parses = True
        except ValueError:
            parses = False
        if not parses and value == value.strip() and "\n" not in value and "\r" not in value:
            return value
    return json.dumps(value)


def _parse_meta_value(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text


def save_csv(demo: Demo, path: str | os.PathLike) -> None:
    """Write ``demo`` as CSV: ``# key: value`` header lines, then ``time,x,y,z,phi,theta,psi``.

    Numbers are written with Python's shortest round-trip repr, so :func:`load` gives back the
    same float64 values.

    Args:
        demo: The demonstration.
        path: Target file; must end in ``.csv``.

    Raises:
        ValueError: If the suffix is not ``.csv`` or a metadata key cannot be written.
        TypeError: If a metadata value is not JSON-serialisable.
    """
    path = pathlib.Path(path)
    _check_suffix(path, ".csv", "save_csv")
    hdr = _header(demo)
    buf = io.StringIO()
    for k, v in hdr.items():
        buf.write(f"# {k}: {_meta_text(v)}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for t, p in zip(demo.time, demo.pose, strict=True):
        w.writerow([repr(float(t))] + [repr(float(v)) for v in p])
    path.write_text(buf.getvalue(), encoding="utf-8")


def save_npz(demo: Demo, path: str | os.PathLike, split: str | None = None) -> None:
    """Write ``demo`` as NPZ with arrays ``time``, ``pose`` and the JSON string ``header``.

    Args:
        demo: The demonstration.
        path: Target file; must end in ``.npz``.
        split: Dataset split stored in the header (``"train"``, ``"validation"``, ...); None
            keeps ``demo.meta["split"]`` if there is one.

    Raises:
        ValueError: If the suffix is not ``.npz`` or a metadata key cannot be written.
        TypeError: If a metadata value is not JSON-serialisable.
    """
    path = pathlib.Path(path)
    _check_suffix(path, ".npz", "save_npz")
    header = json.dumps(_header(demo, split))
    with open(path, "wb") as f:  # a file object: np.savez would append ".npz" to a bare name
        np.savez_compressed(f, time=demo.time, pose=demo.pose, header=np.array(header))


# ---------------------------------------------------------------------------------------------
# Reading (raw, before the checks)
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Raw:
    """What a reader got out of a file before the content checks."""

    file: str
    time: np.ndarray  # [T]; NaN where absent or unparseable
    pose: np.ndarray  # [T, 6]
    known: np.ndarray  # [T, 7] bool: False where a cell is absent or unparseable (already reported)
    meta: dict[str, Any]
    problems: tuple[Problem, ...]
    readable: bool  # False where the structure is too broken for the content checks


def _unreadable(file: str, message: str, check: str = "read") -> _Raw:
    return _Raw(file, np.zeros(0), np.zeros((0, 6)), np.zeros((0, 7), bool), {}, (Problem(file, None, None,
                                                                                       message, check),), False)


def _read_csv(path: pathlib.Path, file: str) -> _Raw:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        return _unreadable(file, f"not a UTF-8 text file ({e.reason} at byte {e.start}); is this a CSV file?")
    except OSError as e:
        return _unreadable(file, f"cannot read file: {e.strerror or e}")
    lines = text.splitlines()
    problems: list[Problem] = []
    meta: dict[str, Any] = {}
    i = 0
    while i < len(lines) and (not lines[i].strip() or lines[i].lstrip().startswith("#")):
        body = lines[i].lstrip()[1:].strip()
        if body:
            if ":" in body:
                key, _, value = body.partition(":")
                meta[key.strip()] = _parse_meta_value(value.strip())
            else:
                meta.setdefault("comments", []).append(body)
        i += 1
    if i == len(lines):
        return _unreadable(file, f"no header line; the first line after the '#' comments must be {','.join(COLUMNS)}",
                           "columns")
    header = [h.strip() for h in next(csv.reader([lines[i]]))]
    header_line = i + 1
    if all(_is_number(h) for h in header):
        return _unreadable(file, f"line {header_line}: no header line (found numbers); insert the header "
                                 f"{','.join(COLUMNS)} above the data", "columns")
    col_of: dict[str, int] = {}
    for j, h in enumerate(header):
        if h in col_of:
            problems.append(Problem(file, None, h, f"column {h!r} appears more than once in the header", "columns"))
        elif h not in COLUMNS:
            problems.append(Problem(file, None, h or f"#{j + 1}", f"unexpected column {h!r}; the header must be "
                                    f"exactly {','.join(COLUMNS)}", "columns"))
        else:
            col_of[h] = j
    for c in COLUMNS:
        if c not in col_of:
            problems.append(Problem(file, None, c, f"missing column {c!r}; the header must be exactly "
                                    f"{','.join(COLUMNS)}", "columns"))

    values: list[list[float]] = []
    known: list[list[bool]] = []
    row = 0
    for lineno in range(i + 1, len(lines)):
        line = lines[lineno]
        if not line.strip():
            continue
        if line.lstrip().startswith("#"):
            problems.append(Problem(file, None, None, f"line {lineno + 1}: comment line below the header; '#' lines "
                                    "are only allowed before the header line", "comment"))
            continue
        row += 1
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            problems.append(Problem(file, row, None, f"row has {len(cells)} values but the header has {len(header)} "
                                    "columns", "row_length"))
        vals, ok = [], []
        for c in COLUMNS:
            j = col_of.get(c)
            if j is None or j >= len(cells):
                vals.append(math.nan)
                ok.append(False)
                continue
            cell = cells[j].strip()
            try:
                vals.append(float(cell))
                ok.append(True)
            except ValueError:
                msg = "missing value" if not cell else f"cannot parse {cell!r} as a number"
                problems.append(Problem(file, row, c, msg, "parse"))
                vals.append(math.nan)
                ok.append(False)
        values.append(vals)
        known.append(ok)
    arr = np.array(values, dtype=np.float64).reshape(-1, 7)
    return _Raw(file, arr[:, 0], arr[:, 1:], np.array(known, dtype=bool).reshape(-1, 7), meta, tuple(problems),
                True)


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _read_npz(path: pathlib.Path, file: str) -> _Raw:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        return _unreadable(file, f"cannot read as NPZ ({type(e).__name__}: {e}); is this an .npz file?")
    problems: list[Problem] = []
    for k in _NPZ_ARRAYS:
        if k not in arrays:
            problems.append(Problem(file, None, None, f"missing array {k!r}; an NPZ demo holds arrays "
                                    f"{', '.join(_NPZ_ARRAYS)}", "columns"))
    for k in sorted(set(arrays) - set(_NPZ_ARRAYS)):
        problems.append(Problem(file, None, None, f"unexpected array {k!r}; an NPZ demo holds exactly the arrays "
                                f"{', '.join(_NPZ_ARRAYS)}", "columns"))
    meta: dict[str, Any] = {}
    if "header" in arrays:
        h = arrays["header"]
        if h.dtype.kind not in "US" or h.size != 1:
            problems.append(Problem(file, None, None, f"array 'header' must be one JSON string, got dtype {h.dtype} "
                                    f"shape {h.shape}", "header"))
        else:
            s = h.reshape(()).item()
            s = s.decode("utf-8", "replace") if isinstance(s, bytes) else s
            try:
                parsed = json.loads(s)
            except ValueError as e:
                parsed = None
                problems.append(Problem(file, None, None, f"array 'header' is not valid JSON ({e})", "header"))
            if parsed is not None and not isinstance(parsed, dict):
                problems.append(Problem(file, None, None, "array 'header' must hold a JSON object {...}", "header"))
            elif isinstance(parsed, dict):
                meta = parsed
    time = arrays.get("time")
    pose = arrays.get("pose")
    readable = time is not None and pose is not None
    if readable:
        if time.dtype.kind not in "fiub" or pose.dtype.kind not in "fiub":
            problems.append(Problem(file, None, None, f"arrays 'time' and 'pose' must be numeric, got {time.dtype} "
                                    f"and {pose.dtype}", "columns"))
            readable = False
        elif time.ndim != 1:
            problems.append(Problem(file, None, "time", f"array 'time' must have shape [T], got {time.shape}",
                                    "columns"))
            readable = False
        elif pose.ndim != 2 or pose.shape[1] != 6:
            problems.append(Problem(file, None, None, f"array 'pose' must have shape [T, 6] with columns "
                                    f"{', '.join(POSE_COLUMNS)}, got {pose.shape}", "columns"))
            readable = False
        elif pose.shape[0] != time.shape[0]:
            problems.append(Problem(file, None, None, f"'time' has {time.shape[0]} samples but 'pose' has "
                                    f"{pose.shape[0]}", "columns"))
            readable = False
    if not readable:
        return _Raw(file, np.zeros(0), np.zeros((0, 6)), np.zeros((0, 7), bool), meta, tuple(problems), False)
    time = time.astype(np.float64)
    pose = pose.astype(np.float64)
    return _Raw(file, time, pose, np.ones((time.shape[0], 7), bool), meta, tuple(problems), True)


def _read(path: pathlib.Path, file: str) -> _Raw:
    if not path.exists():
        return _unreadable(file, "no such file or folder", "missing")
    if not path.is_file():
        return _unreadable(file, "not a regular file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return _read_csv(path, file)
    if suffix == ".npz":
        return _read_npz(path, file)
    return _unreadable(file, f"unsupported file type {path.suffix!r}; demonstrations are .csv or .npz files",
                       "suffix")


# ---------------------------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------------------------


def _capped(found: list[Problem], tol: Tolerances, what: str) -> list[Problem]:
    """The first ``tol.max_reports`` problems and one summary problem counting the rest."""
    if len(found) <= tol.max_reports:
        return found
    rest = found[tol.max_reports:]
    first = found[0]
    col = first.column if all(p.column == first.column for p in rest) else None
    return found[:tol.max_reports] + [Problem(first.file, None, col, f"... and {len(rest)} more rows with {what} "
                                              f"(first {tol.max_reports} listed above)", first.check)]


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def _rate_hz(time: np.ndarray) -> float | None:
    if time.shape[0] < 2:
        return None
    dt = np.diff(time)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    if dt.size == 0:
        return None
    return float(round(1.0 / float(np.median(dt)), 6))


def _check_header(file: str, meta: dict[str, Any], time: np.ndarray, tol: Tolerances) -> list[Problem]:
    out: list[Problem] = []
    fmt = meta.get("format")
    if fmt is not None and fmt != FORMAT:
        out.append(Problem(file, None, None, f"header format is {fmt!r}; expected {FORMAT!r}", "header"))
    ver = meta.get("version")
    if ver is not None and ver != VERSION:
        out.append(Problem(file, None, None, f"header version {ver!r} is not supported (this reader knows "
                           f"version {VERSION})", "header"))
    units = meta.get("units")
    if isinstance(units, dict):
        fixes = {"position": "metres", "angle": "radians", "time": "seconds"}
        for k, want in UNITS.items():
            got = units.get(k, want)
            if got != want:
                out.append(Problem(file, None, None, f"header declares {k} unit {got!r}; the format stores {want!r}; "
                                   f"convert the data to {fixes[k]} and fix the header", "units"))
    rate = meta.get("rate_hz")
    actual = _rate_hz(time)
    if isinstance(rate, (int, float)) and not isinstance(rate, bool) and rate > 0 and actual is not None:
        if abs(actual - rate) > tol.step_deviation * rate:
            out.append(Problem(file, None, "time", f"header rate_hz {rate:g} does not match the timestamps (median "
                               f"step {1e3 / actual:.3g} ms = {actual:.4g} Hz)", "rate"))
    return out


def _check_arrays(file: str, time: np.ndarray, pose: np.ndarray, known: np.ndarray, require_goal: bool,
                  tol: Tolerances) -> list[Problem]:
    """The content checks on ``[T]`` times and ``[T, 6]`` poses; ``known`` masks reported cells."""
    out: list[Problem] = []
    n = time.shape[0]
    data = np.concatenate([time[:, None], pose], axis=1)
    if n < 2:
        out.append(Problem(file, None, None, f"only {n} sample{'s' if n != 1 else ''}; a demonstration needs at "
                           "least 2", "too_short"))

    # NaN / inf, cell by cell.
    bad = known & ~np.isfinite(data)
    for j, c in enumerate(COLUMNS):
        rows = np.flatnonzero(bad[:, j])
        found = [Problem(file, int(r) + 1, c, f"{'NaN' if np.isnan(data[r, j]) else 'infinite'} value",
                         "non_finite") for r in rows]
        out += _capped(found, tol, "NaN or infinite values")
    usable = known & np.isfinite(data)

    # Timestamps: strictly increasing, then regular.
    t_ok = usable[:, 0]
    pair = t_ok[1:] & t_ok[:-1]
    dt = np.diff(time)
    found = [Problem(file, int(i) + 2, "time", f"timestamp {time[i + 1]:.6g} s does not increase (row {i + 1} has "
                     f"{time[i]:.6g} s); sort the rows or fix the clock", "non_monotonic")
             for i in np.flatnonzero(pair & ~(dt > 0))]
    out += _capped(found, tol, "non-increasing timestamps")
    pos_steps = pair & (dt > 0)
    if np.any(pos_steps):
        med = float(np.median(dt[pos_steps]))
        irregular = pos_steps & (np.abs(dt - med) > tol.step_deviation * med)
        found = [Problem(file, int(i) + 2, "time", f"irregular time step {1e3 * dt[i]:.4g} ms after row {i + 1} "
                         f"(median step {1e3 * med:.4g} ms, allowed +-{100 * tol.step_deviation:.0f}%); "
                         "resample or fill the gap", "irregular_step") for i in np.flatnonzero(irregular)]
        out += _capped(found, tol, "irregular time steps")

    # Units: millimetres for metres, degrees for radians.
    unit_flag = np.zeros(6, bool)
    for k, c in enumerate(POSE_COLUMNS):
        vals = np.where(usable[:, k + 1], np.abs(pose[:, k]), -1.0)
        if n == 0 or vals.max() < 0:
            continue
        r = int(np.argmax(vals))
        limit = tol.max_position if k < 3 else tol.max_angle
        if vals[r] > limit:
            unit_flag[k] = True
            if k < 3:
                msg = (f"|{c}| reaches {vals[r]:.6g} m (more than {limit:g} m); looks like millimetres; convert to "
                       "metres")
            else:
                msg = (f"|{c}| reaches {vals[r]:.6g} rad (more than {limit:.4g} rad); looks like degrees; convert "
                       "to radians")
            out.append(Problem(file, r + 1, c, msg, "millimetres" if k < 3 else "degrees"))

    # Euler angles that wrap between consecutive rows.
    for k in range(3, 6):
        if unit_flag[k]:
            continue
        c = POSE_COLUMNS[k]
        ok = usable[1:, k + 1] & usable[:-1, k + 1]
        d = np.diff(pose[:, k])
        found = []
        for i in np.flatnonzero(ok & (np.abs(d) > tol.max_angle_step)):
            turns = round(d[i] / (2 * math.pi))
            if turns != 0 and abs(d[i] - 2 * math.pi * turns) < tol.max_angle_step / 2:
                msg = f"angle wraps by {abs(d[i]):.2f} rad between rows {i + 1} and {i + 2}; unwrap it"
            else:
                msg = (f"angle jumps by {abs(d[i]):.2f} rad between rows {i + 1} and {i + 2} (more than "
                       f"{tol.max_angle_step:.4g} rad in one step); check the recording")
            found.append(Problem(file, int(i) + 2, c, msg, "angle_wrap"))
        out += _capped(found, tol, "angle wraps")

    # The demonstration must end seated at p_h = 0.
    if require_goal and n >= 1:
        last = n - 1
        if not unit_flag[:3].any() and usable[last, 1:4].all():
            err = float(np.linalg.norm(pose[last, :3]))
            if err > tol.goal_position:
                out.append(Problem(file, n, None, f"trajectory ends {1e3 * err:.2f} mm from the goal p_h = 0 "
                                   f"(tolerance {1e3 * tol.goal_position:.2f} mm)", "goal"))
        if not unit_flag[3:].any() and usable[last, 4:7].all():
            err = float(np.linalg.norm(_wrap(pose[last, 3:])))
            if err > tol.goal_rotation:
                out.append(Problem(file, n, None, f"trajectory ends {err:.3f} rad from the goal orientation p_h = 0 "
                                   f"(tolerance {tol.goal_rotation:.3f} rad)", "goal"))
    return out


def _check_raw(raw: _Raw, require_goal: bool, tol: Tolerances) -> list[Problem]:
    out = list(raw.problems)
    if raw.readable:
        out += _check_header(raw.file, raw.meta, raw.time, tol)
        out += _check_arrays(raw.file, raw.time, raw.pose, raw.known, require_goal, tol)
    return out


def validate_demo(demo: Demo, file: str | None = None, *, require_goal: bool = True,
                  tol: Tolerances = DEFAULT_TOLERANCES) -> list[Problem]:
    """Check a demonstration in memory.

    Args:
        demo: The demonstration.
        file: Name used in the problems; defaults to ``demo.name`` (or ``"<demo>"``).
        require_goal: Also require the final pose to be within ``tol`` of ``p_h = 0``.
        tol: Thresholds.

    Returns:
        The problems found (empty when valid); rows are 1-based sample indices.
    """
    file = file if file is not None else (demo.name or "<demo>")
    known = np.ones((demo.n_samples, 7), bool)
    return _check_header(file, demo.meta, demo.time, tol) + _check_arrays(file, demo.time, demo.pose, known,
                                                                            require_goal, tol)


def _demo_files(folder: pathlib.Path) -> list[pathlib.Path]:
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in SUFFIXES]
    return sorted(files, key=lambda p: (p.stem, p.name))


def _validate_path(path: str | os.PathLike, require_goal: bool, tol: Tolerances) -> tuple[int, list[Problem]]:
    """(number of demo files looked at, problems) for a file or a folder."""
    p = pathlib.Path(path)
    if p.is_dir():
        files = _demo_files(p)
        if not files:
            return 0, [Problem(str(path), None, None, "no .csv or .npz demonstration files in this folder", "empty")]
        out: list[Problem] = []
        for f in files:
            out += _check_raw(_read(f, str(f)), require_goal, tol)
        return len(files), out
    return 1, _check_raw(_read(p, str(path)), require_goal, tol)


def validate(path: str | os.PathLike, *, require_goal: bool = True,
             tol: Tolerances = DEFAULT_TOLERANCES) -> list[Problem]:
    """Check a demonstration file, or every ``.csv`` / ``.npz`` file of a folder (not recursive).

    Args:
        path: A file or a folder.
        require_goal: Also require each trajectory to end within ``tol`` of ``p_h = 0``.
        tol: Thresholds.

    Returns:
        The problems found, file by file in name order (empty when everything is valid). A
        missing path, an unsupported suffix or an empty folder is a problem, not an exception.
    """
    return _validate_path(path, require_goal, tol)[1]


def format_problems(problems: Iterable[Problem]) -> str:
    """One line per problem, e.g. ``demo_03.csv: row 17, column theta: angle wraps by 6.20 rad ...``.

    Args:
        problems: Problems from :func:`validate` or :func:`validate_demo`.

    Returns:
        The lines joined by newlines (empty string for no problems).
    """
    return "\n".join(str(p) for p in problems)


def validate_main(paths: list[str]) -> int:
    """Validate files and folders and print a report (``hybrid-assembly demos validate PATH...``).

    Args:
        paths: Files and folders to check (the end-near-goal check is on).

    Returns:
        0 when every file is valid, 1 otherwise (also for no paths, a missing path or an empty
        folder).
    """
    if not paths:
        print("demos validate: no paths given; pass demonstration files (.csv, .npz) or folders")
        return 1
    n_files, problems = 0, []
    for p in paths:
        n, found = _validate_path(p, True, DEFAULT_TOLERANCES)
        n_files += n
        problems += found
    if problems:
        print(format_problems(problems))
        n_bad = len({q.file for q in problems})
        print(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in {n_bad} of "
              f"{max(n_files, n_bad)} file{'s' if max(n_files, n_bad) != 1 else ''}")
        return 1
    print(f"{n_files} demonstration file{'s' if n_files != 1 else ''} valid")
    return 0


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------


def _demo_from_raw(raw: _Raw, path: pathlib.Path) -> Demo:
    source = raw.meta.get("source", "user")
    return Demo(raw.time, raw.pose, source=str(source), name=path.stem, meta=raw.meta)


def load(path: str | os.PathLike, *, require_goal: bool = False, tol: Tolerances = DEFAULT_TOLERANCES) -> Demo:
    """Read and validate one demonstration (``.csv`` or ``.npz``, by suffix).

    Args:
        path: The file.
        require_goal: Also require the trajectory to end within ``tol`` of ``p_h = 0``.
        tol: Thresholds of the checks.

    Returns:
        The demo: ``name`` is the file name without suffix, ``source`` the header's (default
        ``"user"``), ``meta`` all header fields.

    Raises:
        DemoFormatError: If the file is missing, of another type or fails any check; the message
            lists every problem with its row and column.
    """
    p = pathlib.Path(path)
    raw = _read(p, str(path))
    problems = _check_raw(raw, require_goal, tol)
    if problems:
        raise DemoFormatError(problems)
    return _demo_from_raw(raw, p)


def load_dir(path: str | os.PathLike, *, require_goal: bool = False,
             tol: Tolerances = DEFAULT_TOLERANCES) -> list[Demo]:
    """Read and validate every ``.csv`` and ``.npz`` file of a folder (not recursive).

    Args:
        path: The folder.
        require_goal: Also require each trajectory to end within ``tol`` of ``p_h = 0``.
        tol: Thresholds of the checks.

    Returns:
        The demos sorted by name.

    Raises:
        NotADirectoryError: If ``path`` is not a folder.
        DemoFormatError: If the folder holds no demo file or any file is invalid (all problems of
            all files are listed; no file is skipped).
    """
    folder = pathlib.Path(path)
    if not folder.is_dir():
        raise NotADirectoryError(f"load_dir: {str(path)!r} is not a folder")
    files = _demo_files(folder)
    if not files:
        raise DemoFormatError([Problem(str(path), None, None, "no .csv or .npz demonstration files in this folder",
                                       "empty")])
    demos, problems = [], []
    for f in files:
        raw = _read(f, str(f))
        found = _check_raw(raw, require_goal, tol)
        problems += found
        if not found:
            demos.append(_demo_from_raw(raw, f))
    if problems:
        raise DemoFormatError(problems)
    return sorted(demos, key=lambda d: d.name)


# ---------------------------------------------------------------------------------------------
# Resampling and plotting
# ---------------------------------------------------------------------------------------------


def resample(demo: Demo, dt: float) -> Demo:
    """Resample to a uniform step by linear interpolation of positions and unwrapped angles.

    The new times are ``t0 + k dt`` for ``k = 0 .. ceil((t_end - t0) / dt)``, so they cover
    ``[t0, t_end]``; where ``t_end - t0`` is not a multiple of ``dt`` the last sample lies
    less than ``dt`` after ``t_end`` and holds the final pose. Angles come back unwrapped
    (continuous), not folded to ``(-pi, pi]``.

    Args:
        demo: A demo with at least 2 samples, strictly increasing times and finite values.
        dt: New time step in seconds, e.g. 0.05 (20 Hz policy) or 0.002 (500 Hz controller).

    Returns:
        A new demo with the same name and source; ``meta`` gains ``rate_hz = 1 / dt`` and
        ``resampled_from_hz``.

    Raises:
        ValueError: If ``dt`` is not positive and finite or the demo cannot be interpolated.
    """
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"resample: dt must be a positive finite number of seconds, got {dt!r}")
    t, pose = demo.time, demo.pose
    if demo.n_samples < 2:
        raise ValueError(f"resample: demo {demo.name!r} has {demo.n_samples} sample(s); need at least 2")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pose))):
        raise ValueError(f"resample: demo {demo.name!r} has NaN or infinite values; see validate_demo()")
    if not np.all(np.diff(t) > 0):
        raise ValueError(f"resample: demo {demo.name!r} has timestamps that do not increase; see validate_demo()")
    n = int(math.ceil((t[-1] - t[0]) / dt - 1e-6)) + 1
    t_new = t[0] + dt * np.arange(n)
    src = np.concatenate([pose[:, :3], np.unwrap(pose[:, 3:], axis=0)], axis=1)
    new = np.stack([np.interp(t_new, t, src[:, k]) for k in range(6)], axis=1)
    meta = dict(demo.meta, rate_hz=float(round(1.0 / dt, 6)), resampled_from_hz=demo.rate_hz)
    return Demo(t_new, new, source=demo.source, name=demo.name, meta=meta)


def plot_demos(demos: Sequence[Demo], path: str | os.PathLike, title: str) -> None:
    """Plot x, z and theta against time (from each demo's start), three stacked panels (Fig. 6b).

    Args:
        demos: The demonstrations (at least one).
        path: PNG file to write.
        title: Figure title.

    Raises:
        ValueError: If ``demos`` is empty.
    """
    if not demos:
        raise ValueError("plot_demos: no demos to plot")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    panels = ((0, 1e3, "x [mm]"), (2, 1e3, "z [mm]"), (4, 180.0 / math.pi, "theta [deg]"))
    for d in demos:
        t = d.time - d.time[0] if d.n_samples else d.time
        for a, (k, scale, _) in zip(ax, panels, strict=True):
            a.plot(t, scale * d.pose[:, k], lw=1.2, label=d.name or d.source)
    for a, (_, _, label) in zip(ax, panels, strict=True):
        a.axhline(0.0, color="k", lw=0.6, ls="--")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[-1].set_xlabel("time [s]")
    if len(demos) <= 12:
        ax[0].legend(loc="upper right", fontsize=8, ncol=min(len(demos), 4))
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
