"""The controller and capl-sim's world from Python: a closed loop stepped here equals
`capl.simulate`, and a learnt wiping policy wipes a loop on a surface it never saw."""

import numpy as np
import pytest

import capl

from conftest import DEMOS, load_chain


@pytest.fixture(scope="module")
def wiping():
    chain = load_chain("lwr4")
    demos = capl.read_dataset(str(DEMOS / "lwr4_wiping_3_tables.mcap")).demonstrations
    return chain, capl.learn(chain, demos)


def test_stepping_in_python_equals_simulate(wiping):
    chain, model = wiping
    q0 = np.array(model.start_pose)
    surface = capl.Surface.panel_below(chain, q0)
    seconds = 3.0
    run = capl.simulate(model, chain, surface, seconds=seconds, seed=3)

    world = capl.World(chain, surface, q0, seed=3)
    # The controller as simulate configured it for its robot (the report says how).
    ctl = capl.Controller(model, chain, **run["controller"])
    modes = []
    for k in range(int(round(seconds / 1e-3))):
        cmd = ctl.step(world.q, world.reading, 1e-3)
        world.step(cmd["u"], 1e-3)
        if k % 10 == 0:
            np.testing.assert_array_equal(world.q, run["q"][k // 10])
            modes.append(cmd["mode"])
    assert modes == run["mode"]
    assert "wipe" in modes and world.in_contact


def test_the_learnt_policy_wipes_a_loop_on_a_new_surface(wiping):
    chain, model = wiping
    run = capl.simulate(model, chain, capl.Surface.sphere([0.45, 0.0, -0.22], 0.65), seconds=8.0)
    assert run["approach_s"] < 2.0
    assert run["loop"] is not None and run["loop"]["radius"] > 0.02
    assert run["force_rmse"] < 3.0 and run["contact_fraction"] > 0.9
    assert run["tool"].shape == (len(run["t"]), 3)


def test_simulate_takes_controller_settings_as_keywords(wiping):
    chain, model = wiping
    q0 = np.array(model.start_pose)
    surface = capl.Surface.panel_below(chain, q0)
    default = capl.simulate(model, chain, surface, seconds=2.0, seed=3)
    soft = capl.simulate(model, chain, surface, seconds=2.0, seed=3, k_torque=2.0, kd_torque=0.02)
    # The same run as stepping a Controller built with those settings.
    world = capl.World(chain, surface, q0, seed=3)
    ctl = capl.Controller(model, chain, **dict(soft["controller"], k_torque=2.0, kd_torque=0.02))
    for k in range(2000):
        cmd = ctl.step(world.q, world.reading, 1e-3)
        world.step(cmd["u"], 1e-3)
        if k % 10 == 0:
            np.testing.assert_array_equal(world.q, soft["q"][k // 10])
    assert not np.array_equal(default["q"], soft["q"])
    with pytest.raises(capl.InputError, match="not a controller parameter"):
        capl.simulate(model, chain, surface, seconds=1.0, k_tourque=2.0)


def test_controller_inputs_are_checked(wiping):
    chain, model = wiping
    ctl = capl.Controller(model, chain, f_c=5.0)
    with pytest.raises(capl.InputError, match="7 entries"):
        ctl.step(np.zeros(6), np.zeros(6), 1e-3)
    with pytest.raises(capl.InputError, match="not a controller parameter"):
        capl.Controller(model, chain, gain=1.0)
    with pytest.raises(capl.InputError, match="geometric"):
        capl.Controller(model, chain, task="geometric")
    # A NaN joint state faults the controller to a zero command (it never raises mid-loop).
    q = np.array(model.start_pose)
    q[2] = np.nan
    cmd = ctl.step(q, np.zeros(6), 1e-3)
    assert cmd["mode"] == "fault" and np.all(cmd["u"] == 0)
    ctl.reset()
    assert ctl.mode == "approach"


def test_a_python_policy_runs_as_its_model_twin():
    """A joint-space policy written in Python gives the controller's commands of the model it
    reproduces, step for step in closed loop; its exceptions are raised from step()."""
    chain = load_chain("lwr4")
    demos = capl.read_dataset(str(DEMOS / "lwr4_wiping_3_tables.mcap")).demonstrations
    model = capl.learn(chain, demos, task="constant", constraints=3)
    pi = model.policy(chain)
    q0 = np.array(model.start_pose)
    surface = capl.Surface.panel_below(chain, q0)
    world = capl.World(chain, surface, q0, seed=2)
    twin = capl.Controller(model, chain)
    mine = capl.Controller(None, chain, policy=lambda q: pi.evaluate(q))
    modes = set()
    for _ in range(1500):
        a = twin.step(world.q, world.reading, 1e-3)
        b = mine.step(world.q, world.reading, 1e-3)
        np.testing.assert_array_equal(a["u"], b["u"])
        modes.add(b["mode"])
        world.step(b["u"], 1e-3)
    assert "wipe" in modes

    def broken(q):
        raise RuntimeError("policy failed")

    ctl = capl.Controller(None, chain, policy=broken)
    with pytest.raises(RuntimeError, match="policy failed"):
        for _ in range(3000):  # raises once wiping starts and the policy is evaluated
            world.step(ctl.step(world.q, world.reading, 1e-3)["u"], 1e-3)
    assert ctl.mode == "fault"
    with pytest.raises(capl.InputError, match="7 entries"):
        bad = capl.Controller(None, chain, policy=lambda q: np.zeros(3))
        for _ in range(3000):
            world.step(bad.step(world.q, world.reading, 1e-3)["u"], 1e-3)
    with pytest.raises(capl.InputError, match="model"):
        capl.Controller(None, chain)


def test_simulate_takes_the_robot_and_reports_margins(wiping):
    chain, model = wiping
    q0 = np.array(model.start_pose)
    surface = capl.Surface.panel_below(chain, q0)
    default = capl.simulate(model, chain, surface, seconds=2.0, seed=3)
    late = capl.simulate(model, chain, surface, seconds=2.0, seed=3, robot={"latency": 0.03})
    ideal = capl.simulate(model, chain, surface, seconds=2.0, seed=3, servo="ideal")
    # Gains follow the robot: more latency, lower gains and a slower loop, the margin kept.
    assert late["controller"]["k_torque"] < default["controller"]["k_torque"]
    assert late["margins"]["torque"]["crossover_hz"] < default["margins"]["torque"]["crossover_hz"]
    for run in (default, late, ideal):
        assert run["margins"]["force"]["phase_margin_deg"] >= 50.0 - 1e-6
        assert run["final_mode"] == "wipe" and run["max_command_step"] > 0
        assert run["peak_force"] < 2 * run["controller"]["f_c"]
    assert ideal["controller"]["latency"] == pytest.approx(1e-3)
    with pytest.raises(capl.InputError, match="not a robot setting"):
        capl.simulate(model, chain, surface, seconds=1.0, robot={"latencee": 0.01})
    with pytest.raises(capl.InputError, match="does not apply"):
        capl.simulate(model, chain, surface, seconds=1.0, servo="velocity", robot={"kp": 10.0})
    with pytest.raises(capl.InputError, match="k_torque"):
        capl.simulate(model, chain, surface, seconds=1.0, robot={"latency": 0.05}, k_torque=200.0)
