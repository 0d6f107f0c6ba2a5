"""rotation_log: scipy's arithmetic bit for bit, without its per-call overhead."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dbbcal.kinematics.transforms import rotation_log


def _rotations(kind: str, n: int, rng) -> np.ndarray:
    """(n, 3, 3) rotations of one size class (each branch of the conversion)."""
    if kind == "uniform":
        return Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    if kind == "near pi":   # the trace is smallest: a diagonal entry leads
        axes = rng.normal(size=(n, 3))
        axes /= np.linalg.norm(axes, axis=1)[:, None]
        angles = np.pi - np.abs(rng.normal(scale=1e-4, size=(n, 1)))
        return Rotation.from_rotvec(axes * angles).as_matrix()
    scale = {"ik step": 1e-3, "below 1e-3": 1e-5, "tiny": 1e-12}[kind]  # the Taylor branch
    return Rotation.from_rotvec(rng.normal(scale=scale, size=(n, 3))).as_matrix()


@pytest.mark.parametrize("kind", ["uniform", "near pi", "ik step", "below 1e-3", "tiny"])
def test_rotation_log_is_scipys_rotvec_bit_for_bit(kind):
    rng = np.random.default_rng(11)
    r = _rotations(kind, 20_000, rng)
    r = r @ _rotations("ik step", 20_000, rng).transpose(0, 2, 1)   # products, as in the IK
    ref = Rotation.from_matrix(r).as_rotvec()
    np.testing.assert_array_equal(rotation_log(r), ref)              # the batch path
    small = np.concatenate([rotation_log(r[i:i + 7]) for i in range(0, 700, 7)])
    np.testing.assert_array_equal(small, ref[:700])                  # the small-batch path
    np.testing.assert_array_equal(rotation_log(r[3]), ref[3])        # one (3, 3) matrix


def test_rotation_log_shapes_and_what_it_leaves_to_scipy():
    assert rotation_log(np.eye(3)).shape == (3,)
    assert rotation_log(np.zeros((0, 3, 3))).shape == (0, 3)
    assert rotation_log(np.tile(np.eye(3), (2, 5, 1, 1))).shape == (2, 5, 3)
    # not orthonormal: scipy orthogonalises it, and so the result is scipy's
    skew = np.eye(3) + 1e-6 * np.arange(9.0).reshape(3, 3)
    for batch in (skew[None], np.repeat(skew[None], 40, axis=0)):
        np.testing.assert_array_equal(rotation_log(batch),
                                      Rotation.from_matrix(batch).as_rotvec())
    # left-handed: whatever scipy does (recent versions raise ValueError)
    for batch in (np.diag([1.0, 1.0, -1.0])[None], np.repeat(np.diag([1.0, 1.0, -1.0])[None],
                                                                40, axis=0)):
        try:
            ref = Rotation.from_matrix(batch).as_rotvec()
        except ValueError:
            with pytest.raises(ValueError):
                rotation_log(batch)
        else:
            np.testing.assert_array_equal(rotation_log(batch), ref)
