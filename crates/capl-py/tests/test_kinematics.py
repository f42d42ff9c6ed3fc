"""Forward kinematics and Jacobians against finite differences of `fk`, on every shipped chain."""

import numpy as np
import pytest

import capl

from conftest import SEEDS, random_configurations


def rotation_rate(r_plus, r_minus, h):
    """The angular velocity ω with dR/dq = [ω]ₓ R, from central differences."""
    dr = (r_plus - r_minus) / (2 * h)
    w = dr @ ((r_plus + r_minus) / 2).T
    return np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]]) / 2


@pytest.mark.parametrize("seed", SEEDS)
def test_jacobian_is_the_derivative_of_fk(chain, seed):
    rng = np.random.default_rng(seed)
    h = 1e-6
    for q in random_configurations(chain, rng, 5):
        j = chain.jacobian(q)
        assert j.shape == (6, chain.dof)
        for i in range(chain.dof):
            dq = np.zeros(chain.dof)
            dq[i] = h
            tp, tm = chain.fk(q + dq), chain.fk(q - dq)
            v = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
            w = rotation_rate(tp[:3, :3], tm[:3, :3], h)
            np.testing.assert_allclose(j[:3, i], v, atol=1e-6)
            np.testing.assert_allclose(j[3:, i], w, atol=1e-6)


def test_fk_is_a_rigid_transform(chain):
    q = random_configurations(chain, np.random.default_rng(7), 20)
    t = chain.fk(q)
    assert t.shape == (20, 4, 4)
    r = t[:, :3, :3]
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(t[:, 3], np.broadcast_to([0, 0, 0, 1], (20, 4)))


def test_batched_equals_single_and_memory_order_does_not_matter(chain):
    q = random_configurations(chain, np.random.default_rng(3), 8)
    batch = chain.jacobian(q)
    fortran = chain.jacobian(np.asfortranarray(q))
    strided = chain.jacobian(np.repeat(q, 2, axis=0)[::2])
    for k in range(len(q)):
        np.testing.assert_array_equal(batch[k], chain.jacobian(q[k]))
    np.testing.assert_array_equal(batch, fortran)
    np.testing.assert_array_equal(batch, strided)
    # Lists and integer arrays are converted to float64.
    np.testing.assert_array_equal(chain.fk([0] * chain.dof), chain.fk(np.zeros(chain.dof)))


def test_tool_features_match_fk_and_jacobian(chain):
    q = random_configurations(chain, np.random.default_rng(5), 6)
    jt, phi_b = chain.tool_features(q)
    t, j = chain.fk(q), chain.jacobian(q)
    assert jt.shape == (6, 9, chain.dof) and phi_b.shape == (6, 10)
    np.testing.assert_allclose(phi_b[:, :3], t[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(phi_b[:, 3:6], t[:, :3, 0], atol=1e-12)
    np.testing.assert_allclose(phi_b[:, 6:9], t[:, :3, 1], atol=1e-12)
    np.testing.assert_array_equal(phi_b[:, 9], 1.0)
    np.testing.assert_allclose(jt[:, :3], j[:, :3], atol=1e-12)
    # d x_T / dq_i = ω_i × x_T.
    for k in range(len(q)):
        wx = np.cross(j[k, 3:].T, t[k, :3, 0]).T
        np.testing.assert_allclose(jt[k, 3:6], wx, atol=1e-12)


def test_bad_configurations_raise_input_errors(lwr4):
    with pytest.raises(capl.InputError, match="7 joints"):
        lwr4.fk(np.zeros(6))
    with pytest.raises(ValueError, match=r"q\[3\] is NaN"):
        q = np.zeros(7)
        q[3] = np.nan
        lwr4.jacobian(q)
    with pytest.raises(capl.InputError, match="shape"):
        lwr4.fk(np.zeros((2, 3, 7)))
    with pytest.raises(capl.InputError, match="real numbers"):
        lwr4.fk(["a"] * 7)
    with pytest.raises(capl.DataError):
        capl.Chain.from_urdf("/nonexistent.urdf", "a", "b")
    with pytest.raises(capl.InputError, match="link"):
        capl.Chain.from_urdf(str(__import__("conftest").ROBOTS / "kuka_lwr4plus.urdf"), "lwr_link_0", "no_such_link")
