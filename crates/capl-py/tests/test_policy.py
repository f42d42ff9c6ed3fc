"""Policies from numpy arrays, their costs (J = J1 + J2, Lemma 1) and metrics, and model files
shared with the CLI."""

import json

import numpy as np
import pytest

import capl

from conftest import DEMOS, RECORDINGS, SEEDS, load_chain, run_cli


def circles(rng, normals, samples=300):
    """Unit circles about the origin in the planes of `normals`, the particle of §6.1."""
    out = []
    for n in normals:
        n = np.asarray(n, float) / np.linalg.norm(n)
        e1 = np.cross(n, rng.normal(size=3))
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        th = np.linspace(0, 2 * np.pi, samples, endpoint=False) + rng.uniform(0, 2 * np.pi)
        x = np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2)
        u = np.outer(-np.sin(th), e1) + np.outer(np.cos(th), e2)
        out.append((x, u))
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_one_policy_common_to_differently_constrained_demonstrations(seed):
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(3, 3))
    demos = circles(rng, normals)
    cs = [capl.learn_constraint(x, u, s=1) for x, u in demos]
    p = capl.fit_policy([x for x, _ in demos], [u for _, u in demos], cs, bias=False)
    assert p.kind == "linear" and p.state_dim == 3 and p.n == 3
    # The circular field u = ω × x is linear in x: recovered exactly up to its normal parts.
    for (x, u), c in zip(demos, cs):
        costs = p.costs(x, u, c)
        assert costs["J"] == pytest.approx(costs["J1"] + costs["J2"], abs=1e-12)  # Lemma 1
        assert costs["J"] < 1e-12
        pi = p.evaluate(x)
        np.testing.assert_allclose(np.einsum("tij,tj->ti", c.N(x), pi), u, atol=1e-6)
        assert capl.ncpe(x, u, c, pi) < 1e-10
        assert capl.nppe(x, u, c, pi, pi) == 0.0
    assert capl.nupe(pi, pi) == 0.0


def test_locally_weighted_policy_and_errors():
    rng = np.random.default_rng(9)
    demos = circles(rng, [[0, 0, 1], [1, 0, 1], [0, 1, 1]])
    cs = [capl.learn_constraint(x, u, s=1) for x, u in demos]
    xs, us = [x for x, _ in demos], [u for _, u in demos]
    p = capl.fit_policy(xs, us, cs, local_models=4)
    assert p.kind == "locally_weighted"
    for (x, u), c in zip(demos, cs):
        costs = p.costs(x, u, c)
        assert costs["J"] == pytest.approx(costs["J1"] + costs["J2"], abs=1e-12)
        assert costs["J2"] < 0.05 * np.mean(np.sum(u**2, axis=1))
    with pytest.raises(capl.InputError, match="constraints for 3"):
        capl.fit_policy(xs, us, cs[:2])
    with pytest.raises(capl.InputError, match="ridge"):
        capl.fit_policy(xs, us, cs, ridge=-1.0)
    with pytest.raises(capl.InputError, match="length 3"):
        p.evaluate(np.zeros(2))


def test_constraint_equals_the_cli_and_models_go_both_ways(tmp_path, capl_bin):
    dataset = DEMOS / "lwr4_wiping_3_tables.mcap"
    chain = load_chain("lwr4")
    demos = capl.read_dataset(str(dataset)).demonstrations

    # The CLI's model, loaded here: its constraint is the first demonstration's, which
    # learn_constraint finds from the same arrays.
    run_cli(capl_bin, "learn", dataset, "-o", tmp_path / "cli.json", cwd=tmp_path)
    cli = capl.load_model(str(tmp_path / "cli.json"))
    mine = capl.learn_constraint(demos[0].q, demos[0].u, regressor="planar_surface", chain=chain, s=3)
    np.testing.assert_allclose(cli.constraint(chain).w_a, mine.w_a, rtol=1e-9, atol=1e-12)

    # Learnt here, saved, and scored by the CLI: the same costs as Model.evaluate.
    model = capl.learn(chain, demos)
    model.save(str(tmp_path / "py.json"))
    out = json.loads(run_cli(capl_bin, "evaluate", tmp_path / "py.json", dataset, "--json", cwd=tmp_path))
    here = model.evaluate(chain, demos)
    for row, ours in zip(out["demonstrations"], here):
        assert row["name"] == ours["name"]
        assert row["j"] == pytest.approx(ours["J"], rel=1e-9)
        assert row["ncpe"] == pytest.approx(ours["NCPE"], rel=1e-9)
    # Saving again gives the same file as the CLI would read it; loading gives the same costs.
    again = capl.load_model(str(tmp_path / "py.json"))
    assert [r["J"] for r in again.training] == [r["J"] for r in model.training]
    for r in model.training:
        assert r["J"] == pytest.approx(r["J1"] + r["J2"], rel=1e-9)

    # The constant task on the same arm, both ways.
    run_cli(capl_bin, "learn", dataset, "--task", "constant", "--constraints", "2", "-o", tmp_path / "c.json", cwd=tmp_path)
    cli_c = capl.load_model(str(tmp_path / "c.json"))
    mine_c = capl.learn_constraint(demos[0].q, demos[0].u, s=2)
    np.testing.assert_allclose(cli_c.constraint(chain).N(demos[0].q[:3]), mine_c.N(demos[0].q[:3]), atol=1e-9)
    p = cli_c.policy(chain)
    assert p.evaluate(demos[0].q).shape == demos[0].q.shape


def test_a_model_refuses_another_robot(tmp_path):
    chain = load_chain("lwr4")
    demos = capl.read_dataset(str(DEMOS / "lwr4_wiping_3_tables.mcap")).demonstrations
    model = capl.learn(chain, demos)
    with pytest.raises(capl.InputError):
        model.policy(load_chain("iiwa7"))
    with pytest.raises(capl.InputError, match="joints"):
        capl.learn(load_chain("iiwa7"), demos)
    (tmp_path / "bad.json").write_text('{"format": "something else"}')
    with pytest.raises(capl.DataError):
        capl.load_model(str(tmp_path / "bad.json"))


@pytest.mark.parametrize(
    "chain_name, recording, task",
    [
        ("tracker", "tracker_wiping.mcap", "planar_surface"),
        ("tracker", "tracker_curved.mcap", "constant"),
        ("lwr4", "lwr4_wiping_session.mcap", "generic"),
    ],
)
def test_learn_recordings_streams_to_the_imported_model(tmp_path, chain_name, recording, task):
    chain = load_chain(chain_name)
    path = RECORDINGS / recording
    constraints = 1 if task == "constant" else None
    streamed, reports = capl.learn_recordings(chain, [str(path)], task=task, constraints=constraints)
    demo, report = capl.import_ros2(str(path), chain=chain)
    imported = capl.learn(chain, [demo], task=task, constraints=constraints)
    assert reports[0]["samples"] == len(demo.t) and reports[0]["dropped"] == report["dropped"]
    assert reports[0]["passes"] >= 1
    for a, b in zip(streamed.training, imported.training):
        assert a["samples"] == b["samples"]
        for key in ("J", "J1", "J2"):
            assert a[key] == pytest.approx(b[key], rel=1e-8)
    # Scored on the imported data, the two models agree too.
    for a, b in zip(streamed.evaluate(chain, [demo]), imported.evaluate(chain, [demo])):
        assert a["J"] == pytest.approx(b["J"], rel=1e-8)
    streamed.save(str(tmp_path / "streamed.json"))
    assert capl.load_model(str(tmp_path / "streamed.json")).training == streamed.training
    assert reports[0]["name"] == path.stem
    with pytest.raises(capl.InputError, match="no recordings"):
        capl.learn_recordings(chain, [])
    with pytest.raises(capl.InputError, match="outliers"):
        capl.learn_recordings(chain, [str(path)], outliers="maybe")


@pytest.mark.parametrize(
    "task, local_models, rounds",
    [("constant", 0, 1), ("generic", 0, 2), ("generic", 3, 3)],
)
def test_statistics_rounds_merge_to_the_streamed_model(tmp_path, task, local_models, rounds):
    """A map over recordings one job per file (threads here, as a Ray or Dask worker pool would
    run them; the GIL is released), round after round, then the merge: the model
    `learn_recordings` learns from the recordings, to the byte."""
    from concurrent.futures import ThreadPoolExecutor
    from pathlib import Path

    chain = load_chain("tracker")
    paths = [str(RECORDINGS / r) for r in ("tracker_wiping.mcap", "tracker_curved.mcap", "tracker_session.mcap")]
    opts = dict(task=task, constraints=1, local_models=local_models)
    direct, reports = capl.learn_recordings(chain, paths, **opts)
    assert reports[0]["passes"] == rounds
    files = []
    for r in range(1, rounds + 1):
        earlier = list(files)

        def job(p, r=r, earlier=earlier):
            out = str(tmp_path / f"r{r}_{Path(p).stem}.capl-stats")
            return out, capl.recording_stats(chain, [p], out, after=earlier or None, **opts)

        with ThreadPoolExecutor(max_workers=2) as pool:
            done = list(pool.map(job, paths))
        for (out, got), p, rep in zip(done, paths, reports):
            assert got["round"] == r and got["recordings"] == [(Path(p).stem, rep["samples"])]
            assert len(got["reports"]) == (1 if r == 1 else 0)
            files.append(out)
        if r < rounds:
            with pytest.raises(capl.RoundNeeded, match=f"takes {rounds} rounds"):
                capl.learn_from_stats(chain, files, **opts)
    merged = capl.learn_from_stats(chain, files, **opts)
    direct.save(str(tmp_path / "direct.json"))
    merged.save(str(tmp_path / "merged.json"))
    assert (tmp_path / "direct.json").read_bytes() == (tmp_path / "merged.json").read_bytes()
    # The first round's files merged into one, the later rounds made after it: the same model.
    one = str(tmp_path / "round1.capl-stats")
    assert capl.merge_stats(files[:3], one) == [(Path(p).stem, r["samples"]) for p, r in zip(paths, reports)]
    compact = [one]
    for r in range(2, rounds + 1):
        earlier = list(compact)
        compact += [
            capl.recording_stats(chain, [p], str(tmp_path / f"c{r}_{Path(p).stem}.capl-stats"), after=earlier, **opts)["path"]
            for p in paths
        ]
    capl.learn_from_stats(chain, compact, **opts).save(str(tmp_path / "compact.json"))
    assert (tmp_path / "compact.json").read_bytes() == (tmp_path / "direct.json").read_bytes()
    # Later rounds made after other options do not merge.
    if rounds > 1:
        with pytest.raises(capl.InputError, match="made after other"):
            capl.learn_from_stats(chain, files, **dict(opts, constraints=2))


@pytest.mark.parametrize("kappa, passes", [(None, 4), ("cubic", 3)])
def test_planar_passes_until_the_merge_stops_asking(tmp_path, kappa, passes):
    """The planar-surface task from statistics files: map every recording after the files so
    far until `learn_from_stats` stops raising `RoundNeeded`; the model `learn_recordings`
    learns, to the byte, in as many passes."""
    from pathlib import Path

    chain = load_chain("tracker")
    paths = [str(RECORDINGS / r) for r in ("tracker_wiping.mcap", "tracker_curved.mcap")]
    opts = dict(task="planar_surface", kappa=kappa)
    direct, reports = capl.learn_recordings(chain, paths, **opts)
    assert reports[0]["passes"] == passes
    files, k = [], 0
    while True:
        k += 1
        assert k <= passes
        files += [
            capl.recording_stats(chain, [p], str(tmp_path / f"{k}_{Path(p).stem}.capl-stats"), after=files or None, **opts)["path"]
            for p in paths
        ]
        try:
            merged = capl.learn_from_stats(chain, files, **opts)
            break
        except capl.RoundNeeded as e:
            assert f"pass {k + 1} (" in str(e)
    assert k == passes
    direct.save(str(tmp_path / "direct.json"))
    merged.save(str(tmp_path / "merged.json"))
    assert (tmp_path / "direct.json").read_bytes() == (tmp_path / "merged.json").read_bytes()


@pytest.mark.parametrize("task", ["generic", "planar_surface"])
def test_learn_recordings_streams_a_dataset_to_its_in_memory_model(task):
    """A capl dataset among the paths is streamed one demonstration at a time: the model
    `learn` gives on the demonstrations `read_dataset` returns."""
    chain = load_chain("lwr4")
    path = DEMOS / "lwr4_wiping_3_tables.mcap"
    ds = capl.read_dataset(str(path))
    streamed, reports = capl.learn_recordings(chain, [str(path)], task=task)
    memory = capl.learn(chain, ds.demonstrations, task=task)
    assert [r["name"] for r in reports] == [d.name for d in ds.demonstrations]
    assert [r["samples"] for r in reports] == [len(d.t) for d in ds.demonstrations]
    assert all(r["dropped"] == 0 for r in reports)
    for a, b in zip(streamed.training, memory.training):
        assert a["samples"] == b["samples"]
        for key in ("J", "J1", "J2"):
            assert a[key] == pytest.approx(b[key], rel=1e-8)


def test_statistics_of_a_dataset_merge_to_its_streamed_model(tmp_path):
    """A capl dataset's statistics, round by round: the model `learn_recordings` streams from
    it, to the byte, each demonstration named as in the dataset."""
    chain = load_chain("lwr4")
    path = str(DEMOS / "lwr4_wiping_3_tables.mcap")
    names = [d.name for d in capl.read_dataset(path).demonstrations]
    opts = dict(task="generic")
    direct, _ = capl.learn_recordings(chain, [path], **opts)
    files = []
    for r in (1, 2):
        out = str(tmp_path / f"r{r}.capl-stats")
        got = capl.recording_stats(chain, [path], out, after=list(files) or None, **opts)
        assert got["round"] == r and [n for n, _ in got["recordings"]] == names
        files.append(out)
    capl.learn_from_stats(chain, files, **opts).save(str(tmp_path / "merged.json"))
    direct.save(str(tmp_path / "direct.json"))
    assert (tmp_path / "direct.json").read_bytes() == (tmp_path / "merged.json").read_bytes()
