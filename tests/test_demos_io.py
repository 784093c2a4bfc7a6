import json
import math

import numpy as np
import pytest

from hybrid_assembly.imitation import demos_io
from hybrid_assembly.imitation.demos_io import Demo, DemoFormatError, Problem

DT = 0.004  # 250 Hz, bilateral teleoperation


def _base(n: int = 101, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """An approach that ends seated: x 10 mm -> 0, z 30 mm -> 0, theta 0.3 rad -> 0."""
    t = dt * np.arange(n)
    s = np.linspace(1.0, 0.0, n)
    pose = np.zeros((n, 6))
    pose[:, 0], pose[:, 2], pose[:, 4] = 0.01 * s, 0.03 * s, 0.3 * s
    return t, pose


def _cells(time: np.ndarray, pose: np.ndarray) -> list[list[str]]:
    return [[repr(float(t))] + [repr(float(v)) for v in p] for t, p in zip(time, pose, strict=True)]


def _write(path, rows: list[list[str]], header=demos_io.COLUMNS, comments: tuple[str, ...] = ()):
    lines = [f"# {c}" for c in comments] + [",".join(header)] + [",".join(r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _found(problems: list[Problem]) -> set[tuple]:
    return {(p.row, p.column, p.check) for p in problems}


# ------------------------------------------------------------------------------------------
# Round trips
# ------------------------------------------------------------------------------------------


def test_csv_round_trip(tmp_path):
    t, pose = _base()
    pose[:, 1] = 1e-4 * np.sin(7 * t)  # digits that need the full repr
    meta = {"operator": "A", "trial": 3, "note": "250", "flag": "true", "gains": {"kp": [1.5, 2.0]}}
    demo = Demo(t, pose, source="bilateral", name="demo_01", meta=meta)
    path = tmp_path / "demo_01.csv"
    demos_io.save_csv(demo, path)
    lines = path.read_text().splitlines()
    assert lines[0] == "# format: hybrid-assembly-demo"
    assert "time,x,y,z,phi,theta,psi" in lines and all(ln.startswith("#") for ln in lines[:lines.index(
        "time,x,y,z,phi,theta,psi")])
    back = demos_io.load(path)
    np.testing.assert_array_equal(back.time, demo.time)
    np.testing.assert_array_equal(back.pose, demo.pose)
    assert back.time.dtype == np.float64 and back.pose.shape == (101, 6)
    assert back.source == "bilateral" and back.name == "demo_01"
    for k, v in meta.items():
        assert back.meta[k] == v, k  # "250" and "true" stay strings
    assert back.meta["rate_hz"] == pytest.approx(250.0)
    assert back.meta["units"] == {"position": "m", "angle": "rad", "time": "s"}
    assert back.meta["euler"] == "R = Rz(psi) Ry(theta) Rx(phi)"
    assert demos_io.validate(path) == []


def test_npz_round_trip_and_header(tmp_path):
    t, pose = _base(n=51, dt=0.01)
    demo = Demo(t, pose, source="ar_marker", name="m", meta={"operator": "B"})
    path = tmp_path / "demo_07.npz"
    demos_io.save_npz(demo, path, split="validation")
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == ["header", "pose", "time"]
        header = json.loads(z["header"].item())
    assert header["format"] == "hybrid-assembly-demo" and header["version"] == 1
    assert header["units"] == {"position": "m", "angle": "rad", "time": "s"}
    assert header["frame"] == "task frame (fixture G), seated goal at 0"
    assert header["euler"] == "R = Rz(psi) Ry(theta) Rx(phi)"
    assert header["rate_hz"] == pytest.approx(100.0) and header["source"] == "ar_marker"
    assert header["split"] == "validation" and header["operator"] == "B"
    back = demos_io.load(path)
    np.testing.assert_array_equal(back.time, t)
    np.testing.assert_array_equal(back.pose, pose)
    assert back.source == "ar_marker" and back.name == "demo_07" and back.meta == header


def test_csv_hand_written_metadata(tmp_path):
    t, pose = _base(n=11, dt=0.01)
    path = _write(tmp_path / "hand.csv", _cells(t, pose),
                  comments=("source: ar_marker", "rate_hz: 100", "operator: Alice Smith", "recorded in the lab"))
    d = demos_io.load(path)
    assert d.source == "ar_marker" and d.meta["rate_hz"] == 100 and d.meta["operator"] == "Alice Smith"
    assert d.meta["comments"] == ["recorded in the lab"]


def test_save_refuses_bad_suffix_and_meta(tmp_path):
    t, pose = _base(n=5)
    with pytest.raises(ValueError, match=r"\.csv"):
        demos_io.save_csv(Demo(t, pose), tmp_path / "d.txt")
    with pytest.raises(ValueError, match=r"\.npz"):
        demos_io.save_npz(Demo(t, pose), tmp_path / "d")
    with pytest.raises(TypeError, match="cannot be saved"):
        demos_io.save_csv(Demo(t, pose, meta={"obj": object()}), tmp_path / "d.csv")


def test_demo_checks_shapes_and_is_read_only():
    t, pose = _base(n=5)
    with pytest.raises(ValueError, match=r"\[T, 6\]"):
        Demo(t, pose[:, :5])
    with pytest.raises(ValueError, match="5 samples"):
        Demo(t, pose[:4])
    d = Demo(t, pose)
    with pytest.raises(ValueError):
        d.pose[0, 0] = 1.0
    assert d.rate_hz == pytest.approx(250.0) and d.duration == pytest.approx(0.016)


# ------------------------------------------------------------------------------------------
# Resampling
# ------------------------------------------------------------------------------------------


def test_resample_linear_is_exact():
    rng = np.random.default_rng(0)
    t = np.sort(np.concatenate([[0.1, 1.1], rng.uniform(0.1, 1.1, 40)]))  # irregular, t0 = 0.1, t_end = 1.1
    a, b = np.array([0.01, -0.02, 0.03, 0.1, -0.2, 0.05]), np.array([-0.01, 0.02, -0.03, 0.2, 0.3, -0.1])
    demo = Demo(t, a + b * t[:, None], source="generated", name="lin")
    out = demos_io.resample(demo, 0.05)
    np.testing.assert_allclose(out.time, 0.1 + 0.05 * np.arange(21), atol=1e-12)
    np.testing.assert_allclose(out.pose, a + b * out.time[:, None], atol=1e-12)
    assert out.name == "lin" and out.source == "generated" and out.meta["rate_hz"] == pytest.approx(20.0)
    assert out.rate_hz == pytest.approx(20.0)


def test_resample_unwraps_angles_and_covers_the_end():
    t = np.linspace(0.0, 0.33, 34)
    psi = 3.0 + 1.0 * t  # crosses pi: recorded wrapped into (-pi, pi]
    pose = np.zeros((34, 6))
    pose[:, 5] = np.arctan2(np.sin(psi), np.cos(psi))
    assert np.abs(np.diff(pose[:, 5])).max() > 6.0
    out = demos_io.resample(Demo(t, pose), 0.05)
    assert out.time[0] == 0.0 and out.time[-1] >= 0.33 and len(out.time) == 8
    np.testing.assert_allclose(out.pose[:-1, 5], 3.0 + out.time[:-1], atol=1e-12)
    assert out.pose[-1, 5] == pytest.approx(3.0 + 0.33)  # held at the final pose after t_end
    assert demos_io.validate_demo(out, require_goal=False) == []


def test_resample_rejects_bad_input():
    t, pose = _base(n=5)
    for dt in (0.0, -0.05, math.nan):
        with pytest.raises(ValueError, match="dt"):
            demos_io.resample(Demo(t, pose), dt)
    with pytest.raises(ValueError, match="do not increase"):
        demos_io.resample(Demo(t[::-1], pose), 0.05)
    with pytest.raises(ValueError, match="at least 2"):
        demos_io.resample(Demo(t[:1], pose[:1]), 0.05)


# ------------------------------------------------------------------------------------------
# Validation of crafted files
# ------------------------------------------------------------------------------------------


def test_valid_files_have_no_problems(tmp_path):
    t, pose = _base()
    _write(tmp_path / "plain.csv", _cells(t, pose))
    demos_io.save_npz(Demo(t, pose), tmp_path / "d.npz", split="train")
    assert demos_io.validate(tmp_path / "plain.csv") == []
    assert demos_io.validate(tmp_path / "d.npz") == []
    assert demos_io.validate(tmp_path) == []


def _set(rows, row, col, text):
    rows[row - 1][demos_io.COLUMNS.index(col)] = text


def _case_missing_column(rows):
    j = demos_io.COLUMNS.index("theta")
    header = [c for c in demos_io.COLUMNS if c != "theta"]
    return [r[:j] + r[j + 1:] for r in rows], header, {(None, "theta", "columns")}, "missing column 'theta'"


def _case_extra_column(rows):
    return [r + ["1.0"] for r in rows], list(demos_io.COLUMNS) + ["force"], {(None, "force", "columns")}, \
        "unexpected column 'force'"


def _case_nan(rows):
    _set(rows, 5, "y", "nan")
    _set(rows, 6, "z", "inf")
    return rows, None, {(5, "y", "non_finite"), (6, "z", "non_finite")}, "NaN value"


def _case_unparseable(rows):
    _set(rows, 7, "x", "abc")
    _set(rows, 8, "psi", "")
    return rows, None, {(7, "x", "parse"), (8, "psi", "parse")}, "cannot parse 'abc' as a number"


def _case_short_row(rows):
    rows[9] = rows[9][:6]
    return rows, None, {(10, None, "row_length")}, "row has 6 values but the header has 7 columns"


def _case_non_monotonic(rows):
    rows[9][0], rows[10][0] = rows[10][0], rows[9][0]  # swap the times of rows 10 and 11
    return rows, None, {(11, "time", "non_monotonic"), (10, "time", "irregular_step"),
                        (12, "time", "irregular_step")}, "does not increase"


def _case_irregular(rows):
    del rows[19]  # a dropped sample: row 20 comes 8 ms after row 19
    return rows, None, {(20, "time", "irregular_step")}, "irregular time step 8 ms"


def _case_millimetres(rows):
    for r in rows:
        r[1] = repr(1e3 * float(r[1]))
    return rows, None, {(1, "x", "millimetres")}, "looks like millimetres; convert to metres"


def _case_degrees(rows):
    for r in rows:
        r[5] = repr(math.degrees(float(r[5])))
    return rows, None, {(1, "theta", "degrees")}, "looks like degrees; convert to radians"


def _case_wrap(rows):
    for r in range(17, 21):
        _set(rows, r, "theta", repr(2 * math.pi - 0.05))  # -0.05 recorded in [0, 2 pi)
    return rows, None, {(17, "theta", "angle_wrap"), (21, "theta", "angle_wrap")}, "angle wraps by"


def _case_off_goal_position(rows):
    for r in rows:
        r[1] = repr(float(r[1]) + 0.006)
    return rows, None, {(101, None, "goal")}, "ends 6.00 mm from the goal"


def _case_off_goal_rotation(rows):
    for r in rows:
        r[5] = repr(float(r[5]) + 0.15)
    return rows, None, {(101, None, "goal")}, "ends 0.150 rad from the goal orientation"


def _case_one_sample(rows):
    return rows[-1:], None, {(None, None, "too_short")}, "only 1 sample; a demonstration needs at least 2"


CASES = {f.__name__[6:]: f for f in (_case_missing_column, _case_extra_column, _case_nan, _case_unparseable,
                                     _case_short_row, _case_non_monotonic, _case_irregular, _case_millimetres,
                                     _case_degrees, _case_wrap, _case_off_goal_position, _case_off_goal_rotation,
                                     _case_one_sample)}


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_problem_is_found_with_row_and_column(tmp_path, case):
    t, pose = _base()
    rows, header, expected, text = CASES[case](_cells(t, pose))
    path = _write(tmp_path / f"demo_{case}.csv", rows, header=header or demos_io.COLUMNS)
    problems = demos_io.validate(path)
    assert _found(problems) == expected, demos_io.format_problems(problems)
    assert all(p.file == str(path) for p in problems)
    assert any(text in p.message for p in problems), demos_io.format_problems(problems)


def test_wrap_report_line(tmp_path):
    t, pose = _base()
    pose[:16, 4] = 0.02
    pose[16:, 4] = 0.0
    pose[16, 4] = 0.02 + 6.20  # row 17
    path = _write(tmp_path / "demo_03.csv", _cells(t, pose))
    problems = demos_io.validate(path)
    lines = demos_io.format_problems(problems).splitlines()
    assert lines[0] == f"{path}: row 17, column theta: angle wraps by 6.20 rad between rows 16 and 17; unwrap it"
    assert lines[1].startswith(f"{path}: row 18, column theta: angle wraps by 6.22 rad")
    assert len(lines) == 2


def test_goal_tolerances_are_parameters(tmp_path):
    t, pose = _base()
    pose[:, 0] += 0.006
    path = _write(tmp_path / "off.csv", _cells(t, pose))
    assert _found(demos_io.validate(path)) == {(101, None, "goal")}
    assert demos_io.validate(path, require_goal=False) == []
    assert demos_io.validate(path, tol=demos_io.Tolerances(goal_position=0.01)) == []
    assert _found(demos_io.validate(path, tol=demos_io.Tolerances(goal_position=0.0061))) == set()
    assert _found(demos_io.validate(path, tol=demos_io.Tolerances(goal_position=0.0059))) == {(101, None, "goal")}
    with pytest.raises(ValueError, match="goal_position"):
        demos_io.Tolerances(goal_position=-1.0)


def test_header_units_and_rate_are_checked(tmp_path):
    t, pose = _base()
    path = _write(tmp_path / "h.csv", _cells(t, pose),
                  comments=('units: {"position": "mm", "angle": "rad", "time": "s"}', "rate_hz: 100"))
    problems = demos_io.validate(path)
    assert _found(problems) == {(None, None, "units"), (None, "time", "rate")}
    assert any("position unit 'mm'" in p.message for p in problems)


def test_many_problems_are_counted_not_dropped(tmp_path):
    t, pose = _base()
    rows = _cells(t, pose)
    for r in range(1, 31):
        _set(rows, r, "y", "nan")
    problems = demos_io.validate(_write(tmp_path / "n.csv", rows))
    assert len(problems) == 11 and [p.row for p in problems[:10]] == list(range(1, 11))
    assert problems[10].row is None and "20 more rows" in problems[10].message


def test_comment_below_header_is_reported(tmp_path):
    t, pose = _base()
    text = _write(tmp_path / "c.csv", _cells(t, pose)).read_text().splitlines()
    text.insert(5, "# stray note")
    (tmp_path / "c.csv").write_text("\n".join(text) + "\n")
    problems = demos_io.validate(tmp_path / "c.csv")
    assert _found(problems) == {(None, None, "comment")} and "line 6" in problems[0].message


def test_headerless_and_binary_files(tmp_path):
    t, pose = _base(n=5)
    (tmp_path / "nohdr.csv").write_text("\n".join(",".join(r) for r in _cells(t, pose)))
    assert "no header line" in demos_io.validate(tmp_path / "nohdr.csv")[0].message
    (tmp_path / "bin.npz").write_bytes(b"not a zip archive at all")
    assert "cannot read as NPZ" in demos_io.validate(tmp_path / "bin.npz")[0].message
    (tmp_path / "d.txt").write_text("x")
    assert "unsupported file type" in demos_io.validate(tmp_path / "d.txt")[0].message
    assert demos_io.validate(tmp_path / "nowhere.csv")[0].message == "no such file or folder"


def test_npz_problems(tmp_path):
    t, pose = _base()
    bad = pose.copy()
    bad[2, 3] = np.nan
    demos_io.save_npz(Demo(t, bad), tmp_path / "nan.npz")
    assert _found(demos_io.validate(tmp_path / "nan.npz")) == {(3, "phi", "non_finite")}
    np.savez(tmp_path / "shape.npz", time=t, pose=pose[:, :5], extra=t)
    msgs = [p.message for p in demos_io.validate(tmp_path / "shape.npz")]
    assert any("missing array 'header'" in m for m in msgs)
    assert any("unexpected array 'extra'" in m for m in msgs)
    assert any("shape [T, 6]" in m for m in msgs)


def test_validate_demo_in_memory():
    t, pose = _base()
    pose[40:, 5] = np.pi - 0.01
    pose[41:, 5] = -np.pi + 0.01
    problems = demos_io.validate_demo(Demo(t, pose, name="mem"), require_goal=False)
    assert _found(problems) == {(42, "psi", "angle_wrap")} and problems[0].file == "mem"
    assert _found(demos_io.validate_demo(Demo(t, pose), file="x")) == {(42, "psi", "angle_wrap"), (101, None, "goal")}


# ------------------------------------------------------------------------------------------
# Folders, the report, load errors
# ------------------------------------------------------------------------------------------


def _folder(tmp_path):
    t, pose = _base()
    demos_io.save_csv(Demo(t, pose, name="good"), tmp_path / "b_good.csv")
    wrapped = pose.copy()
    wrapped[50:90, 4] -= 2 * np.pi  # wraps at rows 51 and 91
    demos_io.save_csv(Demo(t, wrapped), tmp_path / "a_wrap.csv")
    nan = pose.copy()
    nan[3, 1] = np.nan
    demos_io.save_npz(Demo(t, nan), tmp_path / "c_nan.npz")
    (tmp_path / "notes.txt").write_text("ignored")
    return tmp_path


def test_folder_validation_names_each_file(tmp_path, capsys):
    folder = _folder(tmp_path)
    problems = demos_io.validate(folder)
    files = [p.file for p in problems]
    assert set(files) == {str(folder / "a_wrap.csv"), str(folder / "c_nan.npz")}
    assert files == sorted(files)  # name order
    assert (51, "theta", "angle_wrap") in _found(problems) and (4, "y", "non_finite") in _found(problems)
    assert demos_io.validate_main([str(folder)]) == 1
    out = capsys.readouterr().out
    assert "a_wrap.csv: row 51, column theta: angle wraps" in out
    assert "c_nan.npz: row 4, column y: NaN value" in out
    assert f"{len(problems)} problems in 2 of 3 files" in out


def test_validate_main_exit_codes(tmp_path, capsys):
    folder = _folder(tmp_path)
    assert demos_io.validate_main([str(folder / "b_good.csv")]) == 0
    assert "1 demonstration file valid" in capsys.readouterr().out
    assert demos_io.validate_main([str(folder / "b_good.csv"), str(folder / "a_wrap.csv")]) == 1
    assert demos_io.validate_main([str(folder / "missing.csv")]) == 1
    assert "no such file" in capsys.readouterr().out
    assert demos_io.validate_main([]) == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    assert demos_io.validate_main([str(empty)]) == 1
    assert "no .csv or .npz" in capsys.readouterr().out


def test_load_raises_with_row_and_column(tmp_path):
    t, pose = _base()
    rows = _cells(t, pose)
    _set(rows, 7, "x", "abc")
    path = _write(tmp_path / "bad.csv", rows)
    with pytest.raises(DemoFormatError, match=r"row 7, column x: cannot parse 'abc'") as e:
        demos_io.load(path)
    assert isinstance(e.value, ValueError) and _found(e.value.problems) == {(7, "x", "parse")}
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(DemoFormatError, match="unsupported file type"):
        demos_io.load(tmp_path / "x.json")
    with pytest.raises(DemoFormatError, match="no such file"):
        demos_io.load(tmp_path / "nowhere.npz")


def test_load_requires_goal_only_when_asked(tmp_path):
    t, pose = _base()
    pose[:, 2] += 0.02
    path = _write(tmp_path / "hover.csv", _cells(t, pose))
    assert demos_io.load(path).n_samples == 101
    with pytest.raises(DemoFormatError, match="row 101: trajectory ends 20.00 mm from the goal"):
        demos_io.load(path, require_goal=True)


def test_load_dir(tmp_path):
    folder = _folder(tmp_path)
    with pytest.raises(DemoFormatError) as e:
        demos_io.load_dir(folder)
    assert "a_wrap.csv" in str(e.value) and "c_nan.npz" in str(e.value)
    (folder / "a_wrap.csv").unlink()
    (folder / "c_nan.npz").unlink()
    t, pose = _base(n=51, dt=0.01)
    demos_io.save_npz(Demo(t, pose, source="ar_marker"), folder / "a_ar.npz", split="train")
    demos = demos_io.load_dir(folder)
    assert [d.name for d in demos] == ["a_ar", "b_good"]
    assert [d.source for d in demos] == ["ar_marker", "user"] and demos[0].meta["split"] == "train"
    with pytest.raises(NotADirectoryError):
        demos_io.load_dir(folder / "b_good.csv")


def test_format_problems():
    ps = [Problem("demo_03.csv", 17, "theta", "angle wraps by 6.20 rad between rows 16 and 17; unwrap it"),
          Problem("demo_03.csv", None, "theta", "missing column 'theta'"),
          Problem("d.npz", None, None, "no such file or folder")]
    assert demos_io.format_problems(ps).splitlines() == [
        "demo_03.csv: row 17, column theta: angle wraps by 6.20 rad between rows 16 and 17; unwrap it",
        "demo_03.csv: column theta: missing column 'theta'",
        "d.npz: no such file or folder"]
    assert demos_io.format_problems([]) == ""


def test_plot_demos_writes_png(tmp_path):
    demos = [Demo(*_base(n=101)), Demo(*_base(n=51, dt=0.01), source="ar_marker", name="ar")]
    path = tmp_path / "demos.png"
    demos_io.plot_demos(demos, path, "Demonstrations (Fig. 6b)")
    png = path.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    with pytest.raises(ValueError, match="no demos"):
        demos_io.plot_demos([], tmp_path / "e.png", "empty")
