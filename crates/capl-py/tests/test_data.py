"""Datasets and ROS 2 recordings as numpy arrays."""

import numpy as np
import pytest

import capl

from conftest import DEMOS, RECORDINGS, load_chain


def test_read_dataset_gives_read_only_arrays_without_copies():
    ds = capl.read_dataset(str(DEMOS / "lwr4_wiping_3_tables.mcap"))
    assert len(ds) == 3 and ds.robot and ds.urdf_sha256
    d = ds[0]
    assert d.q.shape == (len(d), 7) and d.u.shape == (len(d), 7) and d.t.shape == (len(d),)
    assert d.q.dtype == np.float64 and d.q.flags.c_contiguous
    assert d.q is d.q  # the same array each time: no copy per access
    with pytest.raises(ValueError):
        d.q[0, 0] = 1.0
    assert d.t[0] == 0.0 and np.all(np.diff(d.t) > 0)
    assert ds[-1].name == ds.demonstrations[2].name
    with pytest.raises(IndexError):
        ds[3]


def test_demonstration_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.015, 0.025, size=300))  # 50 Hz with jitter
    t -= t[0]
    q = np.cumsum(rng.normal(scale=1e-3, size=(300, 3)), axis=0)
    u = rng.normal(size=(300, 3))
    w = rng.normal(size=(300, 6))
    d = capl.Demonstration("stage", ["x", "y", "z"], t, np.asfortranarray(q), u, wrench=w, metadata={"rig": "b"})
    path = tmp_path / "out.mcap"
    capl.write_dataset(str(path), [d], robot="stage")
    back = capl.read_dataset(str(path))[0]
    assert back.name == "stage" and back.joint_names == ["x", "y", "z"]
    np.testing.assert_array_equal(back.q, q)
    np.testing.assert_array_equal(back.u, u)
    np.testing.assert_array_equal(back.wrench, w)
    np.testing.assert_allclose(back.t, t, atol=1e-9)
    assert back.metadata["rig"] == "b"
    # Without u the positions are differentiated.
    v = capl.Demonstration("d", ["x", "y", "z"], t, q)
    assert v.velocity_source.startswith("differentiated")
    mid = slice(5, -5)
    np.testing.assert_allclose(v.u[mid], np.gradient(q, t, axis=0)[mid], rtol=0.5, atol=1e-2)


def test_bad_demonstrations_raise():
    t = np.arange(10) * 0.01
    q = np.zeros((10, 2))
    with pytest.raises(capl.InputError, match="columns"):
        capl.Demonstration("a", ["j1", "j2", "j3"], t, q, q)
    with pytest.raises(capl.InputError, match="rows"):
        capl.Demonstration("a", ["j1", "j2"], t[:-1], q, q)
    bad = t.copy()
    bad[4] = bad[3]
    with pytest.raises(ValueError):
        capl.Demonstration("a", ["j1", "j2"], bad, q, q)
    nan = q.copy()
    nan[2, 1] = np.nan
    with pytest.raises(capl.InputError, match=r"q\[2, 1\]"):
        capl.Demonstration("a", ["j1", "j2"], t, nan, q)


def test_import_ros2_recording_with_the_chain():
    chain = load_chain("lwr4")
    d, report = capl.import_ros2(str(RECORDINGS / "lwr4_wiping_session.mcap"), chain=chain)
    assert d.joint_names == chain.joint_names
    assert report["joint_messages"] == 3600 and len(d) <= 3600
    assert d.velocity_source == "measured"
    d2, _ = capl.import_ros2(str(RECORDINGS / "lwr4_wiping_session.mcap"), chain=chain, velocity="savgol")
    assert d2.velocity_source.startswith("differentiated")


def test_damaged_and_foreign_files_raise_data_errors(tmp_path):
    src = (RECORDINGS / "lwr4_wiping_session.mcap").read_bytes()
    flipped = bytearray(src)
    flipped[len(src) // 2] ^= 0xFF
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    (tmp_path / "text.mcap").write_text("not a recording")
    with pytest.raises(capl.DataError):
        capl.import_ros2(str(tmp_path / "flipped.mcap"))
    with pytest.raises(capl.DataError):
        capl.read_dataset(str(tmp_path / "text.mcap"))
    with pytest.raises(capl.DataError):
        capl.read_dataset(str(tmp_path / "missing.mcap"))
    with pytest.raises(capl.InputError, match="velocity"):
        capl.import_ros2(str(RECORDINGS / "lwr4_wiping_session.mcap"), velocity="guess")
