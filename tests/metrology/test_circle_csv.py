"""Circle CSV: round trip and validation messages (file, line, column, fix)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.metrology import (
    CircleData,
    CircleMeta,
    OpenArcWarning,
    arc_coverage_deg,
    read_circle_csv,
    write_circle_csv,
)


def make_data(n=360, joints=True, xyz=True):
    rng = np.random.default_rng(0)
    a = np.linspace(0, 360, n, endpoint=False)
    return CircleData(
        angle_deg=a,
        deviation_mm=rng.normal(0, 0.01, n),
        time_s=np.arange(n) / 1000.0,
        joints_deg=rng.uniform(-90, 90, (n, 6)) if joints else None,
        xyz_mm=rng.normal(0, 100, (n, 3)) if xyz else None,
        meta=CircleMeta("P01", np.array([35.0, 571.0, 120.0]), 150.0, "xy", "cw"),
    )


def write(tmp_path, text, name="c.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_round_trip_is_exact(tmp_path):
    d = make_data()
    p = write_circle_csv(tmp_path / "c.csv", d)
    back = read_circle_csv(p)
    for name in ("angle_deg", "deviation_mm", "time_s", "joints_deg", "xyz_mm"):
        np.testing.assert_array_equal(getattr(back, name), getattr(d, name))
    assert back.meta.name == "P01" and back.meta.direction == "cw"
    np.testing.assert_array_equal(back.meta.centre_mm, [35.0, 571.0, 120.0])
    assert back.meta.nominal_length_mm == 150.0
    assert back.source == str(p)


def test_write_refuses_to_overwrite_without_force(tmp_path):
    p = tmp_path / "c.csv"
    write_circle_csv(p, make_data())
    with pytest.raises(InputError, match=r"already exists.*--force"):
        write_circle_csv(p, make_data())
    write_circle_csv(p, make_data(joints=False), force=True)
    assert read_circle_csv(p).joints_deg is None


def test_minimal_file_and_profile(tmp_path):
    p = write(tmp_path, "angle_deg,deviation_mm\n0,0.01\n120,-0.02\n240,0.005\n")
    d = read_circle_csv(p)
    assert d.time_s is None and d.joints_deg is None and d.xyz_mm is None and d.meta is None
    t, r = d.profile(150.0)
    np.testing.assert_allclose(t, np.radians([0, 120, 240]))
    np.testing.assert_allclose(r, [150.01, 149.98, 150.005])
    with pytest.raises(InputError, match="--length"):
        d.profile()


def test_position_profile_about_centre(tmp_path):
    c = np.array([35.0, 571.0, 120.0])
    a = np.radians([0.0, 90.0, 180.0, 270.0])
    pts = c + np.column_stack([150 * np.cos(a), 150.2 * np.sin(a), 0 * a])
    body = "\n".join(
        ",".join(repr(float(v)) for v in (np.degrees(x), *p)) for x, p in zip(a, pts, strict=True)
    )
    path = write(tmp_path, "angle_deg,x_mm,y_mm,z_mm\n" + body + "\n")
    d = read_circle_csv(path)
    t, r = d.profile(centre_mm=c)
    np.testing.assert_allclose(r, [150, 150.2, 150, 150.2], atol=1e-9)
    np.testing.assert_allclose(np.mod(t, 2 * np.pi), a, atol=1e-12)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "angle_deg,deviaton_mm\n0,0\n1,0\n2,0\n",
            r"line 1, column 2: unknown column 'deviaton_mm'\. Did you mean 'deviation_mm'\?",
        ),
        (
            "angle,deviation_mm\n0,0\n1,0\n2,0\n",
            r"unknown column 'angle'\. Did you mean 'angle_deg'",
        ),
        ("angle_deg,time_s\n0,0\n1,1\n2,2\n", r"'deviation_mm' is missing"),
        (
            "angle_deg,deviation_mm\n0,0\n1,nan\n2,0\n",
            r"line 3, column 'deviation_mm': 'nan' is not a finite number",
        ),
        ("angle_deg,deviation_mm\n0,0\n1,abc\n2,0\n", r"line 3, column 'deviation_mm': 'abc'"),
        ("angle_deg,deviation_mm\n0,0\n1\n2,0\n", r"line 3: 1 values for 2 columns"),
        (
            "# a comment\ntime_s,angle_deg,deviation_mm\n0,0,0\n0.1,1,0\n0.1,2,0\n",
            r"line 5, column 'time_s'.*strictly increasing",
        ),
        (
            "angle_deg,deviation_mm\n0,0\n1,1.5\n2,0\n",
            r"line 3, column 'deviation_mm'.*outside the instrument range \+-1 mm",
        ),
        ("angle_deg;deviation_mm\n0;0\n", r"comma separated"),
        ("angle_deg,deviation_mm\n0,0\n", r"1 data row"),
        ("angle_deg,deviation_mm,q1,q3\n0,0,1,1\n1,0,1,1\n2,0,1,1\n", r"'q2' is missing"),
        ("angle_deg,x_mm\n0,0\n1,0\n2,0\n", r"'y_mm' is missing"),
        (
            "# centre_mm: 1, 2\nangle_deg,deviation_mm\n0,0\n1,0\n2,0\n",
            r"line 1, metadata 'centre_mm': needs 3 numbers",
        ),
        (
            "# centr_mm: 1, 2, 3\nangle_deg,deviation_mm\n0,0\n1,0\n2,0\n",
            r"did you mean 'centre_mm'",
        ),
        ("# direction: up\nangle_deg,deviation_mm\n0,0\n1,0\n2,0\n", r"'cw' or 'ccw'"),
        ("", r"no header row"),
    ],
)
def test_validation_messages_name_file_line_and_fix(tmp_path, text, match):
    p = write(tmp_path, text)
    with pytest.raises(InputError, match=match) as exc:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OpenArcWarning)
            read_circle_csv(p)
    assert str(p) in str(exc.value)
    assert exc.value.exit_code == 2


def test_range_check_can_be_widened_or_disabled(tmp_path):
    p = write(tmp_path, "angle_deg,deviation_mm\n0,0\n120,1.5\n240,0\n")
    assert read_circle_csv(p, range_mm=2.0).deviation_mm[1] == 1.5
    assert read_circle_csv(p, range_mm=None).deviation_mm[1] == 1.5


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_circle_csv(tmp_path / "nope.csv")


def test_open_arc_warns_with_its_coverage(tmp_path):
    a = np.linspace(0, 270, 271)
    body = "\n".join(f"{x},0" for x in a)
    p = write(tmp_path, "angle_deg,deviation_mm\n" + body + "\n")
    with pytest.warns(OpenArcWarning, match=r"cover 270\.0 deg of 360"):
        read_circle_csv(p)
    assert arc_coverage_deg(a) == pytest.approx(270.0)


def test_closed_circle_does_not_warn(tmp_path):
    write_circle_csv(tmp_path / "c.csv", make_data())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_circle_csv(tmp_path / "c.csv")


def test_unknown_unrelated_column_is_ignored_with_a_warning(tmp_path):
    p = write(tmp_path, "angle_deg,deviation_mm,operator\n0,0,1\n120,0,1\n240,0,1\n")
    with pytest.warns(UserWarning, match="'operator' is not a circle-CSV column"):
        d = read_circle_csv(p)
    assert d.n_samples == 3


def test_circledata_checks_shapes():
    with pytest.raises(InputError, match="deviation_mm has shape"):
        CircleData(angle_deg=np.zeros(3), deviation_mm=np.zeros(4))
    with pytest.raises(InputError, match="neither deviation_mm nor xyz_mm"):
        CircleData(angle_deg=np.zeros(3))


def test_direction_and_plane_helpers():
    from dbbcal.metrology import bar_angle_deg, infer_direction, plane_axes

    assert infer_direction([0, 90, 180, 270, 359]) == "ccw"
    assert infer_direction([10, 0, 350, 300]) == "cw"  # through 0/360
    assert plane_axes("xy") == (0, 1, 2) and plane_axes("yz") == (1, 2, 0)
    with pytest.raises(InputError, match="plane 'xz'"):
        plane_axes("xz")
    c = np.array([1.0, 2.0, 3.0])
    p = c + np.array([[0, 1.0, 0], [0, 0, 1.0], [1.0, 0, 0]])
    np.testing.assert_allclose(bar_angle_deg(p, c, "xy"), [90, 0, 0])
    np.testing.assert_allclose(bar_angle_deg(p, c, "yz"), [0, 90, 0])
    np.testing.assert_allclose(bar_angle_deg(p, c, "zx"), [0, 0, 90])


def test_condition_keys_round_trip_and_validation(tmp_path):
    """The optional test-condition header keys: read into meta.conditions (numbers as
    floats), written back exactly; a bad number names the line and the key."""
    from dbbcal.errors import InputError
    from dbbcal.metrology.circle_io import read_circle_csv

    p = tmp_path / "c.csv"
    p.write_text("# name: P01\n# date: 2026-12-16T10:30\n# instrument: QC20-W s/n 1\n"
                 "# feed_mm_s: 100\n# temperature_air_c: 20.5\nangle_deg,deviation_mm\n"
                 "0,0.01\n120,0.02\n240,0.0\n")
    d = read_circle_csv(p)
    assert d.meta.conditions == {"date": "2026-12-16T10:30", "instrument": "QC20-W s/n 1",
                                 "feed_mm_s": 100.0, "temperature_air_c": 20.5}
    q = write_circle_csv(tmp_path / "back.csv", d)
    assert read_circle_csv(q).meta.conditions == d.meta.conditions
    p.write_text("# temperature_air_c: warm\nangle_deg,deviation_mm\n0,0\n120,0\n240,0\n")
    with pytest.raises(InputError, match="line 1, metadata 'temperature_air_c'"):
        read_circle_csv(p)
    with pytest.raises(InputError, match="unknown condition"):
        CircleMeta(conditions={"humidity": "50 %"})
