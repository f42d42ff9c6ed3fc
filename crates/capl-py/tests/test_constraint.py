"""Constraint learning from numpy arrays: the null-space identities at learnt constraints, the
regressor forms agreeing, memory orders, and errors."""

import numpy as np
import pytest

import capl

from conftest import DEMOS, SEEDS, load_chain, random_configurations


def constant_data(rng, n, s, samples=400, noise=0.0, with_task=False):
    """Actions satisfying A u = b for a random s x n A (b = 0 unless with_task)."""
    a = rng.normal(size=(s, n))
    b = rng.normal(size=s) if with_task else np.zeros(s)
    x = rng.normal(size=(samples, n))
    z = rng.normal(size=(samples, n))
    ap = np.linalg.pinv(a)
    proj = np.eye(n) - ap @ a
    u = (ap @ b)[None, :] + z @ proj.T + noise * rng.normal(size=(samples, n))
    return x, u, a, b


def assert_projector(n_mat, a_mat, atol=1e-9):
    np.testing.assert_allclose(n_mat @ n_mat, n_mat, atol=atol)  # N² = N
    np.testing.assert_allclose(n_mat, n_mat.T, atol=atol)  # orthogonal projector
    np.testing.assert_allclose(a_mat @ n_mat, 0, atol=atol)  # A N = 0
    np.testing.assert_allclose(n_mat @ np.linalg.pinv(a_mat), 0, atol=atol)  # N A⁺ = 0


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("n,s", [(2, 1), (3, 1), (3, 2), (7, 3), (6, 2)])
def test_constant_constraint_identities_and_recovery(seed, n, s):
    rng = np.random.default_rng(seed)
    x, u, a, _ = constant_data(rng, n, s, noise=1e-6)
    c = capl.learn_constraint(x, u, s=s)
    assert c.s == s and c.n == n
    assert c.diagnosis["reading"] == "consistent"
    a_hat = c.A(x[0])
    # The learnt rows span the true constraint's rows.
    np.testing.assert_allclose(a_hat @ np.linalg.pinv(a_hat) @ a, a, atol=1e-4)
    for xk in x[:5]:
        assert_projector(c.N(xk), c.A(xk))
    ts, ns = c.split(x, u)
    np.testing.assert_allclose(ts + ns, u, atol=1e-12)
    np.testing.assert_allclose(ns, np.einsum("tij,tj->ti", c.N(x), u), atol=1e-12)
    assert c.j1(x, u) < 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_gap_picks_the_constraint_count(seed):
    rng = np.random.default_rng(100 + seed)
    x, u, _, _ = constant_data(rng, 5, 2, noise=1e-8)
    c = capl.learn_constraint(x, u)
    assert c.s == 2 and c.diagnosis["suggested_s"] == 2 and not c.diagnosis["s_given"]
    assert len(c.eigenvalues) == 5 and c.eigenvalues == sorted(c.eigenvalues)
    assert "smallest eigenvalues" in c.diagnosis["text"]


@pytest.mark.parametrize("seed", SEEDS)
def test_task_constraint_recovers_b(seed):
    rng = np.random.default_rng(200 + seed)
    x, u, a, b = constant_data(rng, 4, 2, with_task=True)
    c = capl.learn_constraint(x, u, s=2, with_task=True)
    # A u = b on every sample, with the learnt A and b.
    np.testing.assert_allclose(np.einsum("ij,tj->ti", c.A(x[0]), u), np.broadcast_to(c.b(x[0]), (len(u), 2)), atol=1e-8)


def test_callable_and_precomputed_regressors_equal_the_constant_one():
    rng = np.random.default_rng(11)
    x, u, _, _ = constant_data(rng, 3, 1)
    builtin = capl.learn_constraint(x, u, s=1)
    calls = []

    def identity(xk):
        calls.append(1)
        return np.eye(3)

    user = capl.learn_constraint(x, u, regressor=identity, s=1)
    assert len(calls) >= len(x)
    table = capl.learn_constraint(None, u, phi_a=np.broadcast_to(np.eye(3), (len(u), 3, 3)), s=1)
    np.testing.assert_allclose(user.w_a, builtin.w_a, atol=1e-12)
    np.testing.assert_allclose(table.w_a, builtin.w_a, atol=1e-12)
    np.testing.assert_allclose(user.N(x[:4]), builtin.N(x[:4]), atol=1e-12)
    np.testing.assert_allclose(table.N(phi_a=np.broadcast_to(np.eye(3), (4, 3, 3))), builtin.N(x[:4]), atol=1e-12)
    assert table.j1(None, u, phi_a=np.broadcast_to(np.eye(3), (len(u), 3, 3))) < 1e-20
    with pytest.raises(capl.InputError, match="phi_a"):
        table.N(x[:4])


def test_state_dependent_callable_regressor():
    """A = [x_1, 1] (the constraint tilts with the state): Φ_A = [[x_1, 0], [0, 1]]-style."""
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, size=(500, 2))
    a = np.stack([x[:, 0], np.ones(len(x))], axis=1)  # A(x) = [x_1, 1]
    z = rng.normal(size=(len(x), 2))
    u = z - (np.einsum("ti,ti->t", a, z) / np.einsum("ti,ti->t", a, a))[:, None] * a

    def phi(xk):
        return np.array([[xk[0], 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, xk[0]]])

    c = capl.learn_constraint(x, u, regressor=phi, s=1)
    assert c.j1(x, u) < 1e-12
    for k in range(5):
        assert_projector(c.N(x[k]), c.A(x[k]))
        np.testing.assert_allclose(c.A(x[k]) @ u[k], 0, atol=1e-9)


def test_callable_errors_surface_as_python_exceptions():
    rng = np.random.default_rng(1)
    x, u, _, _ = constant_data(rng, 3, 1)
    state = {"calls": 0}

    def flaky(xk):
        state["calls"] += 1
        if state["calls"] > 10:
            raise KeyError("boom from the user's regressor")
        return np.eye(3)

    with pytest.raises(KeyError, match="boom"):
        capl.learn_constraint(x, u, regressor=flaky, s=1)
    with pytest.raises(capl.InputError, match="columns"):
        capl.learn_constraint(x, u, regressor=lambda xk: np.eye(2), s=1)


def test_memory_order_and_lists_of_demonstrations():
    rng = np.random.default_rng(2)
    x, u, _, _ = constant_data(rng, 4, 2)
    c = capl.learn_constraint(x, u, s=2)
    f = capl.learn_constraint(np.asfortranarray(x), np.asfortranarray(u), s=2)
    strided = capl.learn_constraint(np.repeat(x, 2, axis=0)[::2], np.repeat(u, 2, axis=0)[::2], s=2)
    np.testing.assert_array_equal(c.w_a, f.w_a)
    np.testing.assert_array_equal(c.w_a, strided.w_a)
    pooled = capl.learn_constraint([x[:200], x[200:]], [u[:200], u[200:]], s=2)
    # With b = 0 and no noise, both rows have zero eigenvalues: the basis of the row space is
    # free, the projector is not.
    np.testing.assert_allclose(pooled.N(x[:5]), c.N(x[:5]), atol=1e-10)
    np.testing.assert_allclose(c.N(x[:3].astype(np.float32)), c.N(x[:3].astype(np.float32).astype(np.float64)))


@pytest.mark.parametrize("name", ["lwr4", "iiwa7"])
def test_planar_surface_identities_on_the_shipped_demonstrations(name):
    ds = capl.read_dataset(str(DEMOS / ("lwr4_wiping_3_tables.mcap" if name == "lwr4" else "iiwa7_wiping.mcap")))
    chain = load_chain(name)
    for d in ds.demonstrations[:2]:
        c = capl.learn_constraint(d.q, d.u, regressor="planar_surface", chain=chain, s=3)
        assert c.regressor.startswith("planar-surface") and c.w_a.shape == (3, 9)
        for q in d.q[:: len(d) // 4]:
            assert_projector(c.N(q), c.A(q), atol=1e-8)
        # The learnt constraint explains this table's actions far better than a random one's.
        assert c.j1(d.q, d.u) < 1e-2 * np.mean(np.sum(d.u**2, axis=1))


def test_planar_diagnosis_reports_identities_strengths_and_normals():
    ds = capl.read_dataset(str(DEMOS / "lwr4_wiping_3_tables.mcap"))
    chain = load_chain("lwr4")
    for d in ds.demonstrations:
        c = capl.learn_constraint(d.q, d.u, regressor="planar_surface", chain=chain, s=3)
        diag = c.diagnosis
        # The tool barely turns about its axis: two combinations of J_T respond to almost no
        # motion and are left out, not counted as constraints.
        assert diag["identities"] == 2 and len(diag["identity_response"]) == 2
        assert max(diag["identity_response"]) < 0.01
        strengths = diag["strengths"]
        assert len(strengths) >= 3
        for r in strengths[:3]:
            # No returned row is an identity: arbitrary motion violates each of them clearly.
            assert r["random"] > 0.05 and 0 <= r["ratio"] < 0.5
        planar = diag["planar"]
        normal = np.array(planar["position_normal"])
        assert abs(np.linalg.norm(normal) - 1) < 1e-9
        assert planar["position_distance"] < 0.02
        assert isinstance(planar["tilt_identified"], bool)
        assert "identities of the regressors" in diag["text"]
    # Other regressors have no surface normals.
    rng = np.random.default_rng(3)
    x, u, _, _ = constant_data(rng, 4, 1)
    assert capl.learn_constraint(x, u, s=1).diagnosis["planar"] is None


def test_s_must_leave_a_null_space():
    rng = np.random.default_rng(1)
    x, u, _, _ = constant_data(rng, 3, 1)
    for s in (0, 3, 4):
        with pytest.raises(capl.InputError, match="null space"):
            capl.learn_constraint(x, u, s=s)
    assert capl.learn_constraint(x, u, s=2).s == 2


def test_bad_inputs_raise():
    rng = np.random.default_rng(0)
    x, u, _, _ = constant_data(rng, 3, 1)
    bad = x.copy()
    bad[17, 1] = np.inf
    with pytest.raises(capl.InputError, match=r"x\[17, 1\] is inf"):
        capl.learn_constraint(bad, u, s=1)
    with pytest.raises(capl.InputError, match="rows"):
        capl.learn_constraint(x[:-1], u, s=1)
    with pytest.raises(capl.InputError, match=r"\(T, n\)"):
        capl.learn_constraint(x, u[:, 0], s=1)
    with pytest.raises(capl.InputError, match="planar"):
        capl.learn_constraint(x, u, regressor="planar_surface", s=1)
    with pytest.raises(capl.InputError, match="not 'constant'"):
        capl.learn_constraint(x, u, regressor="spline", s=1)
    with pytest.raises(capl.Error):
        capl.learn_constraint(x, np.zeros_like(u), s=1)  # the robot never moved
    with pytest.raises(ValueError):
        capl.learn_constraint(x, u, s=5)
    c = capl.learn_constraint(x, u, s=1)
    with pytest.raises(capl.InputError, match="shape"):
        c.N(np.zeros((2, 2, 3)))


def test_empty_inputs_raise_instead_of_crashing():
    with pytest.raises(capl.InputError, match="empty"):
        capl.learn_constraint((), ())
    with pytest.raises(capl.InputError, match="empty"):
        capl.fit_policy([], [], [])
    with pytest.raises(capl.InputError, match="no samples"):
        capl.learn_constraint(np.zeros((0, 3)), np.zeros((0, 3)), regressor=lambda x: np.eye(3))
