"""Shared fixtures: the repository, the `capl` CLI binary, the shipped robots and datasets."""

import os
import pathlib
import subprocess

import numpy as np
import pytest

import capl

ROOT = pathlib.Path(__file__).resolve().parents[3]
ROBOTS = ROOT / "datasets" / "robots"
DEMOS = ROOT / "datasets" / "demos"
RECORDINGS = ROOT / "datasets" / "recordings"

#: (URDF, base, tip) of every shipped chain: two 7-DoF arms, a 6-DoF arm and a 3-joint
#: prismatic tracker.
CHAINS = {
    "iiwa7": ("kuka_iiwa7_r800.urdf", "iiwa_link_0", "wiping_tool_tip"),
    "lwr4": ("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip"),
    "ur5_like": ("ur5_like.urdf", None, None),
    "tracker": ("tracker_xyz.urdf", "world", "fingertip"),
}


def urdf_ends(path):
    """The base (first link) and tip (last link) of a serial URDF's chain."""
    import xml.etree.ElementTree as ET

    joints = ET.parse(path).getroot().findall("joint")
    parents = {j.find("parent").get("link") for j in joints}
    children = {j.find("child").get("link") for j in joints}
    base = (parents - children).pop()
    tip = (children - parents).pop()
    return base, tip


def load_chain(name):
    urdf, base, tip = CHAINS[name]
    path = ROBOTS / urdf
    if base is None:
        base, tip = urdf_ends(path)
    return capl.Chain.from_urdf(str(path), base, tip)


@pytest.fixture(params=sorted(CHAINS))
def chain(request):
    return load_chain(request.param)


@pytest.fixture(scope="session")
def lwr4():
    return load_chain("lwr4")


@pytest.fixture(scope="session")
def capl_bin():
    """The CLI: $CAPL_BIN, or the workspace's debug build (built here when missing)."""
    exe = os.environ.get("CAPL_BIN")
    if exe:
        return exe
    exe = ROOT / "target" / "debug" / "capl"
    if not exe.exists():
        subprocess.run(["cargo", "build", "-q", "-p", "capl-cli"], cwd=ROOT, check=True)
    return str(exe)


def run_cli(capl_bin, *args, cwd=None):
    r = subprocess.run([capl_bin, *map(str, args)], cwd=cwd, capture_output=True, text=True)
    assert r.returncode == 0, f"capl {' '.join(map(str, args))} failed:\n{r.stdout}\n{r.stderr}"
    return r.stdout


def random_configurations(chain, rng, count):
    """Configurations inside the joint limits (within ±π where a joint is unlimited)."""
    lower, upper, _ = chain.limits()
    lower = np.maximum(lower, -np.pi)
    upper = np.minimum(upper, np.pi)
    return lower + (upper - lower) * rng.random((count, chain.dof))


SEEDS = [0, 1, 2, 3, 4]
