"""Wiping in MuJoCo, a simulator capl does not know (examples/python/mujoco_wiping.py).
Learning: no learnt row is an identity of the regressors, the height row's normal is the
table's, the tilt rows are recovered where the tool turns about its axis and reported as not
identifiable where it does not, and J2 does not jump between recordings of one table that
differ only in the contact's damping. Closed loop: the learnt policy runs on MuJoCo's
position-servo arm with capl's controller at the gains it chooses for that robot, on a training
tilt, an unseen tilt and a sphere, without a stop. CI installs the `mujoco` package."""

import math
import sys

import numpy as np
import pytest

import capl
from conftest import ROBOTS, ROOT, load_chain

sys.path.insert(0, str(ROOT / "examples" / "python"))
import mujoco_wiping as mw  # noqa: E402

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
    if turn > 0 or diag["supported"] >= 1:
        assert angle_deg(planar["position_normal"], n) < 1.0, diag["text"]
    else:
        # Without the tool turning, a soft pad's changing give blurs the height row into the
        # rotations the demonstration kept: the fit says so rather than passing it off.
        assert "not identifiable" in diag["text"], diag["text"]
        assert angle_deg(planar["position_normal"], n) < 5.0, diag["text"]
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


ARMS = {"lwr4": ("kuka_lwr4plus.urdf", "lwr_link_0"), "iiwa7": ("kuka_iiwa7_r800.urdf", "iiwa_link_0")}


@pytest.fixture(scope="module", params=sorted(ARMS))
def mujoco_model(request):
    """A model learnt from three MuJoCo tables wiped with the tool turning, on each shipped
    arm, and the demonstrated circles' mean radius."""
    name = request.param
    urdf, base = str(ROBOTS / ARMS[name][0]), ARMS[name][1]
    chain = load_chain(name)
    demos, radii = [], []
    for i, (tilt, seed) in enumerate(TABLES + [((0.1, 0.25), 3)]):
        q, u, n, _ = mw.record_wiping(urdf, base, "wiping_tool_tip", Q0, tilt, seconds=12.0, turn_deg=30.0, seed=seed)
        radii.append(mw.fit_circle(chain.fk(q)[:, :3, 3], n)[1])
        demos.append(capl.Demonstration(f"table {i}", chain.joint_names, np.arange(len(q)) * 0.01, q, u))
    return name, urdf, base, chain, capl.learn(chain, demos), float(np.mean(radii))


@pytest.mark.parametrize(
    "surface",
    [("plane", TABLES[0][0]), ("plane", (0.0, 0.3)), ("sphere", 0.65)],
    ids=["training-tilt", "unseen-tilt", "sphere"],
)
def test_the_policy_wipes_in_mujoco_with_the_gains_chosen_for_its_servos(mujoco_model, surface):
    name, urdf, base, chain, model, demonstrated = mujoco_model
    stiffness = mw.contact_stiffness(urdf, base, "wiping_tool_tip", Q0)
    # What a user measures of the pad: 4 mm of give at 10 N.
    assert 2000.0 < stiffness < 3000.0, stiffness
    f_c = 10.0
    flat = surface[0] == "plane"
    for seed in (1, 2, 3):
        r = mw.run_policy(
            model, chain, urdf, base, "wiping_tool_tip", Q0, surface,
            seconds=20.0, f_c=f_c, seed=seed, stiffness=stiffness,
        )
        summary = {k: v for k, v in r.items() if k not in ("t", "force", "misalignment", "mode", "sensed")}
        assert r["modes"] <= {"wipe", "approach"} and r["final_mode"] == "wipe", summary
        assert r["contact_fraction"] >= 0.98, summary
        assert r["force_rmse"] <= (0.5 if flat else 1.0), summary
        assert r["peak_force"] <= 2 * f_c, summary
        assert r["misalignment_rms_deg"] <= 2.0, summary
        assert abs(r["loop_radius"] - demonstrated) <= 0.1 * demonstrated, (demonstrated, summary)
        # No command jumps: within what the acceleration limits allow in one period.
        assert r["max_command_step"] <= 0.05, summary
        # capl-sim, given the same robot settings, predicts the run: the loop, and the force
        # at the loop's bandwidth (MuJoCo's stiff contacts add chatter above 50 Hz that
        # capl-sim's sponge does not have).
        s = mw.predict_in_capl(
            model, chain, urdf, base, "wiping_tool_tip", Q0, surface,
            seconds=20.0, f_c=f_c, seed=seed, stiffness=stiffness,
        )
        assert s["final_mode"] == "wipe", s["final_mode"]
        assert abs(s["force_rmse"] - r["force_rmse_20ms"]) <= 0.3, (s["force_rmse"], summary)
        assert abs(s["loop"]["radius"] - r["loop_radius"]) <= 0.05 * r["loop_radius"], (s["loop"], summary)


def test_gains_too_high_for_the_servos_are_refused(mujoco_model):
    _, _, _, chain, model, _ = mujoco_model
    with pytest.raises(capl.InputError, match="k_torque"):
        capl.Controller(model, chain, task="force", servo_bandwidth_hz=1.6, latency=0.05, k_torque=200.0)
    # The same gains are accepted for an arm that follows at once.
    capl.Controller(model, chain, task="force", servo_bandwidth_hz=float("inf"), latency=0.0, k_torque=200.0)
