"""The pieces the filters share: text with byte spans, the orientation conventions, the
arm posture and the vendors' configuration data."""

from __future__ import annotations

import numpy as np
import pytest
from program_helpers import EXAMPLES

import dbbcal
from dbbcal.compensation.programs import poses
from dbbcal.compensation.programs.arm import arm_posture
from dbbcal.compensation.programs.configurations import abb_sets, epson_sets, j6_flag, kuka_sets
from dbbcal.compensation.programs.core import (
    Edit,
    Refusals,
    SourceFile,
    apply_edits,
    format_fixed,
    mask_code,
)
from dbbcal.errors import InputError


def test_any_bytes_decode_and_encode_back(tmp_path):
    raw = b"MODULE M\r\n  ! caf\xe9 \xff\xfe\r\n\tx := 1;\rEND\n"
    src = SourceFile(tmp_path / "m.mod", raw)
    assert src.encode(src.text) == raw
    assert [src.line_at(src.text.index(w)) for w in ("MODULE", "caf", "x :=", "END")] == \
        [1, 2, 3, 4]


def test_edits_change_only_their_spans():
    text = "a = [1.0, 2.0]  ! keep 3.0\r\n"
    out = apply_edits(text, [Edit(5, 8, "1.5"), Edit(10, 13, "-2.25")])
    assert out == "a = [1.5, -2.25]  ! keep 3.0\r\n"
    with pytest.raises(ValueError):
        apply_edits(text, [Edit(5, 8, "x"), Edit(7, 9, "y")])


def test_masks_keep_positions():
    text = 'MoveL p1, v10; ! p2 "x"\r\nTPWrite "p3 ! not a comment";'
    m = mask_code(text, "!")
    assert len(m) == len(text) and "p2" not in m and "p3" not in m and "TPWrite" in m
    spel = mask_code("Go P1 ' P2\nRem Go P3\nPrint \"P4\"\n", "'", comment_word="Rem")
    assert "P1" in spel and all(p not in spel for p in ("P2", "P3", "P4"))


def test_numbers_keep_their_text_when_the_correction_is_below_their_precision():
    assert format_fixed(90.0000001, 6, "90") == "90"
    assert format_fixed(90.0000012, 6, "90") == "90.000001"
    assert format_fixed(-0.0000001, 6, None) == "0.000000"


@pytest.mark.parametrize("abc", [[10.0, 20.0, 30.0], [170.0, -30.0, -175.0],
                                 [-90.0, 89.99, 45.0], [0.0, 90.0, 0.0]])
def test_euler_zyx_is_rz_ry_rx_and_written_nearest(abc):
    from scipy.spatial.transform import Rotation

    r = poses.from_euler_zyx_deg(abc)
    a, b, c = np.radians(abc)
    rz = Rotation.from_rotvec([0, 0, a]).as_matrix()
    ry = Rotation.from_rotvec([0, b, 0]).as_matrix()
    rx = Rotation.from_rotvec([c, 0, 0]).as_matrix()
    np.testing.assert_allclose(r, rz @ ry @ rx, atol=1e-15)
    back = poses.euler_zyx_deg(r, near=abc)
    np.testing.assert_allclose(poses.from_euler_zyx_deg(back), r, atol=1e-12)
    assert np.max(np.abs(back - abc)) < 1e-6


def test_quaternion_is_w_first_with_the_sign_read():
    q = np.array([0.0, 0.0, 0.0, 1.0])            # half a turn about z
    np.testing.assert_allclose(poses.from_quaternion(q), np.diag([-1.0, -1.0, 1.0]),
                               atol=1e-15)
    np.testing.assert_allclose(poses.quaternion(poses.from_quaternion(-q), near=-q), -q)


@pytest.mark.parametrize("rv", [[0.0, 3.14159, 0.0], [0.0, -3.1415, 0.001],
                                [-2.005982, -2.005982, 0.399015], [0.0, 0.0, 0.0]])
def test_rotation_vector_written_nearest(rv):
    back = poses.rotvec(poses.from_rotvec(rv), near=rv)
    np.testing.assert_allclose(back, rv, atol=1e-9)


def test_j6_flag_ranges():
    assert [j6_flag(v) for v in (0, 180, 180.001, 360, 360.001, -179.9, -180, -359.9,
                                 -360)] == [0, 0, 1, 1, 2, 0, 1, 1, 2]


def _one(sets):
    return tuple(sorted(s)[0] if len(s) == 1 else tuple(sorted(s)) for s in sets)


def test_kuka_status_and_turn_of_known_postures():
    """HOME with A5 > 0 is S 2 (in front of A1 and of the lower arm); A5 < 0 adds 4; the
    arm folded back over its shoulder is behind both (S 1); T lists the negative axes."""
    m = dbbcal.load_robot(EXAMPLES / "kuka-kr6-r900.toml")

    def st(c):
        return _one(kuka_sets(arm_posture(m, m.controller.to_model(np.radians(c))[None]))[0])

    assert st([5, -90, 90, 10, 30, 5]) == (2, 2)
    assert st([5, -90, 90, 10, -30, 5]) == (6, 2 + 16)
    assert st([-5, -90, -30, -10, 30, -5]) == (1, 1 + 2 + 4 + 8 + 32)


def test_abb_robconf_of_known_postures():
    m = dbbcal.load_robot(EXAMPLES / "abb-irb120.toml")

    def conf(c):
        return _one(abb_sets(arm_posture(m, np.radians(c)[None]))[0])

    assert conf([10, 10, 10, 10, 30, 10]) == (0, 0, 0, 0)
    assert conf([100, 10, 10, -100, -30, 190]) == (1, -2, 2, 1)
    assert conf([10, 10, -100, 10, 30, 10]) == (0, 0, 0, 6)      # folded back: behind


def test_epson_flags_of_known_postures():
    m = dbbcal.load_robot("epson-c4-a901")

    def flags(c):
        return _one(epson_sets(arm_posture(m, np.radians(c)[None]))[0])

    assert flags([0, -25, 26, 10, 39, 86]) == ("R", "A", "NF", 0, 0)
    assert flags([0, -25, 26, 190, -39, 200]) == ("R", "A", "F", 1, 1)
    # J3 folded back: the wrist centre (y -58.6 mm, the arm reaches along +y) is behind J1
    # and behind the line J2 (y 100, z 320) - J3 (y 269, z 682.5)
    assert flags([0, -25, -170, 10, 39, 86]) == ("L", "B", "NF", 0, 0)


def test_refusals_of_one_line_are_listed_in_one_order(tmp_path):
    """Two refusals of the same line read the same whatever order they were found in (a
    set's order once made KRL's TOOL_DATA/BASE_DATA messages differ between runs)."""
    src = SourceFile(tmp_path / "m.src", b"PTP P1\n")
    messages = []
    for texts in (("TOOL_DATA[1] undefined", "BASE_DATA[2] undefined"),
                  ("BASE_DATA[2] undefined", "TOOL_DATA[1] undefined")):
        ref = Refusals()
        for text in texts:
            ref.add(src, 1, text, is_line=True)
        with pytest.raises(InputError) as err:
            ref.raise_if_any()
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert messages[0].index("BASE_DATA") < messages[0].index("TOOL_DATA")
