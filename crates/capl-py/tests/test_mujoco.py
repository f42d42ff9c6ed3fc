"""Constraints learnt from wiping demonstrations recorded in MuJoCo, a simulator capl does not
know: no learnt row is an identity of the regressors, the height row's normal is the table's,
the tilt rows are recovered where the tool turns about its axis and reported as not
identifiable where it does not, and J2 does not jump between recordings of one table that
differ only in the contact's damping. CI installs the `mujoco` package."""

import math

import numpy as np
import pytest

import capl
from conftest import ROBOTS, load_chain

import mujoco_wiping as mw

URDF = str(ROBOTS / "kuka_lwr4plus.urdf")
Q0 = [0.0, 0.0, 0.0, math.pi / 2, 0.0, -math.pi / 2, 0.0]
#: Two tables: (roll, pitch) about the tool point at the start pose, and the seed of the turn.
TABLES = [((0.2, -0.15), 1), ((-0.25, 0.1), 2)]


def record(tilt, seed, turn_deg=0.0, damping_ratio=1.0):
    return mw.record_wiping(
        URDF, "lwr_link_0", "wiping_tool_tip", Q0, tilt, seconds=12.0,
        turn_deg=turn_deg, damping_ratio=damping_ratio, seed=seed,
    )


def surface_rows(n):
    return np.kron(np.eye(3), n[None, :])  # [n 0 0], [0 n 0], [0 0 n] over J_T


def random_response(j_t, w):
    """`√(w Q_a wᵀ / (‖w‖² tr Q_a))`, `Q_a = mean J_T J_Tᵀ`: a row's response to arbitrary motion."""
    q_a = np.einsum("tik,tjk->ij", j_t, j_t) / len(j_t)
    return math.sqrt(w @ q_a @ w / (w @ w) / np.trace(q_a))


def span_distance(w_a, rows):
    """Each unit row's distance from the row space of `w_a`."""
    basis, _ = np.linalg.qr(w_a.T)
    out = []
    for r in rows:
        r = r / np.linalg.norm(r)
        out.append(np.linalg.norm(r - basis @ (basis.T @ r)))
    return np.array(out)


def angle_deg(a, b):
    c = abs(float(np.dot(a, b))) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, c)))


@pytest.mark.parametrize("tilt,seed", TABLES)
@pytest.mark.parametrize("turn", [0.0, 30.0])
def test_mujoco_demonstrations_give_constraints_that_constrain(tilt, seed, turn):
    chain = load_chain("lwr4")
    q, u, n, force = record(tilt, seed, turn_deg=turn)
    # The recording is a wiping one: the pad pressed on the table most of the time.
    assert np.median(force) > 5.0
    c = capl.learn_constraint(q, u, regressor="planar_surface", chain=chain, s=3)
    diag = c.diagnosis
    j_t, _ = chain.tool_features(q)
    truth = min(random_response(j_t, w) for w in surface_rows(n))
    for i, w in enumerate(c.w_a):
        r = random_response(j_t, w)
        assert r >= 0.1 * truth, f"row {i} responds {r:.2e} to arbitrary motion, the true rows {truth:.2e}: {diag['text']}"
        assert abs(diag["strengths"][i]["random"] - r) <= 1e-6 + 1e-3 * r
    planar = diag["planar"]
    assert angle_deg(planar["position_normal"], n) < 1.0, diag["text"]
    dist = span_distance(c.w_a, surface_rows(n))
    if turn > 0:
        assert planar["tilt_identified"], diag["text"]
        assert dist.max() < 0.1, f"{dist}: {diag['text']}"
    elif not planar["tilt_identified"]:
        assert "not identifiable" in diag["text"]
    assert "add regressors" not in diag["text"]


@pytest.mark.parametrize("tilt,seed", TABLES[:1])
def test_j2_does_not_jump_with_the_contact_damping(tilt, seed):
    chain = load_chain("lwr4")
    j2 = []
    for damping in (0.7, 1.0, 1.5):
        q, u, _, _ = record(tilt, seed, damping_ratio=damping)
        t = np.arange(len(q)) * 0.01
        demo = capl.Demonstration("table", chain.joint_names, t, q, u)
        model = capl.learn(chain, [demo])
        j2.append(model.training[0]["J2"])
        # The model file keeps each learnt row's strength and the rows the data support.
        assert len(model.training[0]["row_strengths"]) >= 1
        assert model.training[0]["supported_constraints"] is not None
    assert max(j2) / min(j2) < 1.2, j2
