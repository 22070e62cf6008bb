"""Demonstration datasets: collection, Minari storage, loaders, checksums and errors."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import minari
import numpy as np
import pytest

from basis_bench.demos import (
    EPISODES_PER_STREAM,
    DatasetError,
    DatasetExistsError,
    DatasetIntegrityError,
    DatasetNotFoundError,
    DatasetTooSmallError,
    DemonstrationInfo,
    Demonstrations,
    collect_episodes,
    data_sha256,
    default_dataset_id,
    describe_dataset,
    episode_seed,
    episode_seeds,
    list_datasets,
    load_demonstrations,
    load_evaluation_data,
    write_dataset,
)

FRUIT = "BasisFruit-v1"
HORIZON = 256  # BasisFruit-v1's episode length
EXPERT = {"kind": "random", "temperature": "greedy"}


def random_policy(obs, rng):
    return int(rng.integers(4))


class TurnAndPick:
    """A scripted policy object (``.act``): pick when possible, else mostly move forward."""

    def act(self, obs, rng):
        return int(rng.choice(4, p=[0.1, 0.1, 0.5, 0.3]))


@pytest.fixture(scope="module")
def episodes():
    return collect_episodes(FRUIT, "test", random_policy, episodes=3, seed=0, progress=False)


@pytest.fixture
def written(episodes, tmp_path):
    """``(root, dataset_id)`` of the 3 fruit episodes written under a fresh root."""
    dataset_id = write_dataset(
        episodes, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root=tmp_path
    )
    return tmp_path, dataset_id


def data_file(root: Path, dataset_id: str) -> Path:
    return root / dataset_id / "data" / "main_data.hdf5"


def edit_metadata(root: Path, dataset_id: str, edit) -> None:
    path = root / dataset_id / "data" / "metadata.json"
    metadata = json.loads(path.read_text())
    edit(metadata["basis_bench"])
    path.write_text(json.dumps(metadata))


# ---------------------------------------------------------------------- collection
def test_episodes_are_whole_and_consistent(episodes):
    for i, episode in enumerate(episodes):
        assert len(episode) == HORIZON
        assert episode.observations.shape == (HORIZON + 1, 8, 8, 3)
        assert episode.observations.dtype == np.uint8
        assert episode.actions.dtype == np.int64
        assert episode.reward_features.shape == (HORIZON, 3)
        assert not episode.terminations.any()
        assert episode.truncations.tolist() == [False] * (HORIZON - 1) + [True]
        assert episode.seed == episode_seed("demo", 0, i)
        np.testing.assert_allclose(episode.rewards, episode.reward_features @ [0.65, 0.35, 0.0])
        assert not episode.actions.flags.writeable


def test_transitions_collects_whole_episodes_until_enough():
    got = collect_episodes(
        FRUIT, "test", TurnAndPick(), transitions=HORIZON + 1, seed=1, progress=False
    )
    assert [len(e) for e in got] == [HORIZON, HORIZON]


def test_collection_is_deterministic_and_a_prefix(episodes):
    again = collect_episodes(FRUIT, "test", random_policy, episodes=2, seed=0, progress=False)
    assert data_sha256(again) == data_sha256(episodes[:2])  # episode i depends on its seed only
    other = collect_episodes(FRUIT, "test", random_policy, episodes=2, seed=1, progress=False)
    assert data_sha256(other) != data_sha256(episodes[:2])


def test_seed_streams_never_overlap():
    demo = {s for seed in range(4) for s in episode_seeds("demo", seed, 1000)}
    evaluation = {s for seed in range(4) for s in episode_seeds("eval", seed, 1000)}
    assert len(demo) == len(evaluation) == 4000 and not demo & evaluation
    # the extremes of neighbouring seeds' blocks
    assert episode_seed("demo", 1, EPISODES_PER_STREAM - 1) < episode_seed("eval", 1, 0)
    assert episode_seed("eval", 1, EPISODES_PER_STREAM - 1) < episode_seed("demo", 2, 0)
    evals = collect_episodes(
        FRUIT, "test", random_policy, episodes=1, seed=0, kind="eval", progress=False
    )
    assert evals[0].seed == episode_seed("eval", 0, 0) == EPISODES_PER_STREAM


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: episode_seed("train", 0, 0), "unknown seed stream 'train'; valid: demo, eval"),
        (lambda: episode_seed("demo", -1, 0), "non-negative integer"),
        (lambda: episode_seed("demo", 0, EPISODES_PER_STREAM), "out of range"),
        (
            lambda: collect_episodes(FRUIT, "nope", random_policy, episodes=1, seed=0),
            "unknown task 'nope' for BasisFruit-v1; valid task names: train/0",
        ),
        (
            lambda: collect_episodes("Nope-v0", "test", random_policy, episodes=1, seed=0),
            "unknown environment",
        ),
        (lambda: collect_episodes(FRUIT, "test", random_policy, seed=0), "exactly one of"),
        (
            lambda: collect_episodes(
                FRUIT, "test", random_policy, episodes=1, transitions=5, seed=0
            ),
            "exactly one of",
        ),
        (
            lambda: collect_episodes(FRUIT, "test", random_policy, episodes=0, seed=0),
            "positive integer",
        ),
        (
            lambda: collect_episodes(
                FRUIT, "test", lambda o, r: 7, episodes=1, seed=0, progress=False
            ),
            r"action 7; expected an integer in \[0, 3\]",
        ),
        (lambda: collect_episodes(FRUIT, "test", 42, episodes=1, seed=0), "must be a callable"),
    ],
)
def test_collection_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ---------------------------------------------------------------------- round trip
def test_round_trip_with_our_loaders_and_minari(episodes, written, monkeypatch):
    root, dataset_id = written
    assert dataset_id == "basis-bench/fruit-test-random-greedy-s0-v1"
    assert list_datasets(root) == [dataset_id]

    demos = load_demonstrations(
        dataset_id, root=root, env_id=FRUIT, observation_shape=(8, 8, 3), trajectories=3
    )
    obs = np.concatenate([e.observations[:-1] for e in episodes])
    assert demos.observations.dtype == np.uint8 and demos.actions.dtype == np.int64
    np.testing.assert_array_equal(demos.observations, obs)
    np.testing.assert_array_equal(
        demos.next_observations, np.concatenate([e.observations[1:] for e in episodes])
    )
    np.testing.assert_array_equal(demos.actions, np.concatenate([e.actions for e in episodes]))
    np.testing.assert_array_equal(
        demos.truncations, np.concatenate([e.truncations for e in episodes])
    )
    assert demos.info.episode_seeds == (0, 1, 2)
    assert not demos.observations.flags.writeable

    truth = load_evaluation_data(dataset_id, root=root)
    assert truth.task.weights == {"red": 0.65, "orange": 0.35, "green": 0.0}
    np.testing.assert_array_equal(truth.rewards, np.concatenate([e.rewards for e in episodes]))
    np.testing.assert_array_equal(
        truth.reward_features, np.concatenate([e.reward_features for e in episodes])
    )
    np.testing.assert_allclose(truth.episode_returns, [e.total_return for e in episodes])

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    stored = minari.load_dataset(dataset_id)
    assert stored.total_episodes == 3 and stored.total_steps == 3 * HORIZON
    for mine, theirs in zip(episodes, stored.iterate_episodes(), strict=True):
        np.testing.assert_array_equal(theirs.observations, mine.observations)
        np.testing.assert_array_equal(theirs.actions, mine.actions)
        np.testing.assert_array_equal(theirs.rewards, mine.rewards)
        np.testing.assert_array_equal(theirs.infos["reward_features"], mine.reward_features)
        np.testing.assert_array_equal(theirs.terminations, mine.terminations)
        np.testing.assert_array_equal(theirs.truncations, mine.truncations)
    assert stored.recover_environment().unwrapped.task.name == "test"
    assert dataset_id in minari.list_local_datasets()
    # the loader's default root is MINARI_DATASETS_PATH
    assert len(load_demonstrations(dataset_id, transitions=10)) == 10


def test_driving_round_trip(tmp_path, monkeypatch):
    env_id = "BasisRoundabout-v0"
    idle = collect_episodes(
        env_id, "train/3", lambda obs, rng: 1, episodes=1, seed=2, progress=False
    )
    assert len(idle[0]) == 20 and idle[0].observations.dtype == np.float32
    dataset_id = write_dataset(
        idle, env_id=env_id, task="train/3", expert={"kind": "idle"}, seed=2, root=tmp_path
    )
    assert dataset_id == "basis-bench/roundabout-train3-idle-s2-v1"
    demos = load_demonstrations(
        dataset_id, root=tmp_path, env_id=env_id, observation_shape=(5, 5), trajectories=1
    )
    np.testing.assert_array_equal(demos.observations, idle[0].observations[:-1])
    np.testing.assert_array_equal(demos.next_observations, idle[0].observations[1:])
    truth = load_evaluation_data(dataset_id, root=tmp_path)
    np.testing.assert_array_equal(truth.reward_features, idle[0].reward_features)
    assert truth.task.params["target_speed"] == 8
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    theirs = next(minari.load_dataset(dataset_id).iterate_episodes())
    np.testing.assert_array_equal(theirs.observations, idle[0].observations)


# ---------------------------------------------------------------------- subsampling
def test_first_n_transitions_cut_the_last_episode(episodes, written):
    root, dataset_id = written
    n = HORIZON + 44
    demos = load_demonstrations(dataset_id, root=root, transitions=n)
    assert len(demos) == n and demos.n_episodes == 2
    assert np.flatnonzero(demos.episode_starts).tolist() == [0, HORIZON]
    assert demos.episode_index.tolist() == [0] * HORIZON + [1] * 44
    # the true horizon and the cut are both marked as truncations
    assert np.flatnonzero(demos.truncations).tolist() == [HORIZON - 1, n - 1]
    np.testing.assert_array_equal(demos.observations[HORIZON:], episodes[1].observations[:44])
    np.testing.assert_array_equal(demos.next_observations[-1], episodes[1].observations[44])
    truth = load_evaluation_data(dataset_id, root=root, transitions=n)
    np.testing.assert_array_equal(
        truth.rewards, np.concatenate([episodes[0].rewards, episodes[1].rewards[:44]])
    )
    assert truth.episode_returns.shape == (2,)

    whole = load_demonstrations(dataset_id, root=root, transitions=HORIZON)
    assert whole.n_episodes == 1 and np.flatnonzero(whole.truncations).tolist() == [HORIZON - 1]
    one = load_demonstrations(dataset_id, root=root, transitions=1)
    assert len(one) == 1 and one.truncations.tolist() == [True]
    assert len(load_demonstrations(dataset_id, root=root, transitions=3 * HORIZON)) == 3 * HORIZON


def test_first_n_trajectories(episodes, written):
    root, dataset_id = written
    demos = load_demonstrations(dataset_id, root=root, trajectories=2)
    assert len(demos) == 2 * HORIZON and demos.n_episodes == 2
    assert demos.info.selection == "trajectories=2" and demos.info.episode_seeds == (0, 1)
    np.testing.assert_array_equal(demos.actions, np.concatenate([e.actions for e in episodes[:2]]))
    assert len(load_evaluation_data(dataset_id, root=root, trajectories=2)) == 2 * HORIZON


# ---------------------------------------------------------------------- what agents see
def test_the_agent_loader_reveals_no_reward():
    assert {f.name for f in dataclasses.fields(Demonstrations)} == {
        "observations",
        "actions",
        "next_observations",
        "terminations",
        "truncations",
        "episode_starts",
        "episode_index",
        "info",
    }
    revealing = ("reward", "feature", "task", "weight", "return", "param", "expert_temp")
    for field in dataclasses.fields(DemonstrationInfo):
        assert not any(word in field.name for word in revealing), field.name


def test_the_agent_info_holds_no_task_values(written):
    root, dataset_id = written
    info = dataclasses.asdict(load_demonstrations(dataset_id, root=root, trajectories=1).info)
    assert "test" not in json.dumps(info).replace(dataset_id, "")  # nor the task's name


# ---------------------------------------------------------------------- determinism, metadata
def test_same_seed_gives_same_dataset_sha256(episodes, tmp_path):
    again = collect_episodes(FRUIT, "test", random_policy, episodes=3, seed=0, progress=False)
    first = write_dataset(
        episodes, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root=tmp_path / "a"
    )
    second = write_dataset(
        again, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root=tmp_path / "b"
    )
    a, b = describe_dataset(first, tmp_path / "a"), describe_dataset(second, tmp_path / "b")
    assert a["checksum"]["data_sha256"] == b["checksum"]["data_sha256"] == data_sha256(episodes)


def test_a_relative_root_works(episodes, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the README's main job stores datasets under results/datasets
    dataset_id = write_dataset(
        episodes, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root="results/datasets"
    )
    demos = load_demonstrations(dataset_id, root="results/datasets", transitions=10)
    assert len(demos) == 10 and (tmp_path / "results" / "datasets").is_dir()


def test_describe_dataset(written):
    root, dataset_id = written
    description = describe_dataset(dataset_id, root)
    assert description["checksum"]["verified"] and description["checksum"]["problem"] is None
    assert description["episodes"] == 3 and description["transitions"] == 3 * HORIZON
    assert description["observation_space"] == {"shape": [8, 8, 3], "dtype": "uint8"}
    assert description["action_space"] == {"n": 4}
    assert description["task"]["name"] == "test" and description["expert"] == EXPERT
    assert description["seed_stream"] == "demo" and description["episode_seeds"] == [0, 1, 2]
    assert set(description["versions"]) >= {"basis-bench", "gymnasium", "minari", "numpy"}
    assert set(description["returns"]) == {"mean", "std", "min", "max"}
    json.dumps(description)  # ready for --json

    data_file(root, dataset_id).write_bytes(data_file(root, dataset_id).read_bytes()[:1000])
    broken = describe_dataset(dataset_id, root)
    assert not broken["checksum"]["verified"] and "truncated" in broken["checksum"]["problem"]


def test_default_ids():
    assert default_dataset_id(FRUIT, "train/2", {"kind": "dqn", "temperature": 0.5}, 3) == (
        "basis-bench/fruit-train2-dqn-t0p5-s3-v1"
    )
    custom = default_dataset_id(FRUIT, {"weights": [1, 1, 0]}, {"kind": "planner"}, 0)
    assert custom.startswith("basis-bench/fruit-custom-") and custom.endswith("-planner-s0-v1")
    renamed = default_dataset_id(FRUIT, {"name": "test", "weights": [1, 1, 0]}, EXPERT, 0)
    assert renamed != default_dataset_id(FRUIT, "test", EXPERT, 0)  # same name, other weights


# ---------------------------------------------------------------------- bad datasets
def test_byte_flipped_data_file(written):
    root, dataset_id = written
    path = data_file(root, dataset_id)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetIntegrityError, match="checksum mismatch.*main_data.hdf5.*--force"):
        load_demonstrations(dataset_id, root=root, trajectories=1)


def test_truncated_data_file(written):
    root, dataset_id = written
    path = data_file(root, dataset_id)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DatasetIntegrityError, match="is truncated: .*main_data.hdf5 is"):
        load_demonstrations(dataset_id, root=root, trajectories=1)


def test_unreadable_data_file_with_matching_file_checksum(written):
    """A damaged file whose recorded size and hash were updated too fails to read."""
    root, dataset_id = written
    path = data_file(root, dataset_id)
    path.write_bytes(b"not an hdf5 file")

    def fake_entry(record):
        import hashlib

        record["checksum"]["files"]["data/main_data.hdf5"] = {
            "bytes": path.stat().st_size,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        }

    edit_metadata(root, dataset_id, fake_entry)
    with pytest.raises(DatasetIntegrityError, match="cannot read the data in .*corrupted"):
        load_evaluation_data(dataset_id, root=root)


def test_data_checksum_mismatch(written):
    root, dataset_id = written
    edit_metadata(root, dataset_id, lambda r: r["checksum"].update(data_sha256="0" * 64))
    with pytest.raises(DatasetIntegrityError, match="arrays read from .* have sha256"):
        load_demonstrations(dataset_id, root=root, trajectories=1)


def test_edited_record(written):
    root, dataset_id = written
    edit_metadata(root, dataset_id, lambda r: r["task"]["weights"].update(green=1.0))
    with pytest.raises(DatasetIntegrityError, match="record in .*metadata.json.*edited"):
        load_evaluation_data(dataset_id, root=root)


def test_corrupted_metadata_file(written):
    root, dataset_id = written
    path = root / dataset_id / "data" / "metadata.json"
    path.write_text(path.read_text()[:50])
    with pytest.raises(DatasetIntegrityError, match="cannot parse .*metadata.json"):
        load_demonstrations(dataset_id, root=root, trajectories=1)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (
            {"env_id": "BasisHighway-v0", "trajectories": 1},
            DatasetError,
            "holds demonstrations of BasisFruit-v1, not of BasisHighway-v0",
        ),
        (
            {"observation_shape": (5, 5), "trajectories": 1},
            DatasetError,
            r"observations of shape \(8, 8, 3\), not \(5, 5\)",
        ),
        (
            {"transitions": 3 * HORIZON + 1},
            DatasetTooSmallError,
            r"transitions=769 asked for, but .* holds 768 transitions in 3 trajectories",
        ),
        (
            {"trajectories": 4},
            DatasetTooSmallError,
            "trajectories=4 asked for, but .* 3 trajectories",
        ),
        ({}, DatasetError, "give how much to load: transitions=N .* or trajectories=N"),
        ({"transitions": 5, "trajectories": 1}, DatasetError, "not both"),
        ({"transitions": 0}, DatasetError, "transitions must be a positive integer, got 0"),
        ({"trajectories": 1.5}, DatasetError, "trajectories must be a positive integer"),
    ],
)
def test_bad_requests(written, kwargs, error, match):
    root, dataset_id = written
    with pytest.raises(error, match=match) as raised:
        load_demonstrations(dataset_id, root=root, **kwargs)
    assert type(raised.value) is error  # too small is told apart from a bad request by type


def test_unknown_and_malformed_ids(written, tmp_path):
    root, dataset_id = written
    with pytest.raises(DatasetNotFoundError, match=f"no dataset 'basis-bench/x-v1' .*{dataset_id}"):
        load_demonstrations("basis-bench/x-v1", root=root, trajectories=1)
    with pytest.raises(DatasetNotFoundError, match="does not exist"):
        describe_dataset("basis-bench/x-v1", root=tmp_path / "nowhere")
    for bad in ("../etc-v0", "basis-bench/no-version", "a//b-v0"):
        with pytest.raises(DatasetError, match="malformed dataset id"):
            load_demonstrations(bad, root=root, trajectories=1)
    old = dataset_id[: dataset_id.rindex("-v")] + "-v0"
    with pytest.raises(DatasetError, match=f"earlier basis-bench version.*'{dataset_id}'"):
        load_demonstrations(old, root=root, trajectories=1)


# ---------------------------------------------------------------------- writing
def test_overwrite_needs_force(episodes, written):
    root, dataset_id = written
    with pytest.raises(DatasetExistsError, match=f"already exists at .*{dataset_id}.*--force"):
        write_dataset(episodes, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root=root)
    fewer = episodes[:1]
    write_dataset(fewer, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root=root, force=True)
    assert describe_dataset(dataset_id, root)["episodes"] == 1
    leftovers = [p for p in root.rglob(".*")]
    assert leftovers == [], leftovers  # no staging or replaced folders remain


@pytest.mark.parametrize(
    "error",
    [RuntimeError("disk full"), OSError(errno.ENOSPC, "disk full"), KeyboardInterrupt("disk full")],
)
def test_failed_write_leaves_nothing(episodes, tmp_path, monkeypatch, error):
    import basis_bench.demos.store as store_module

    def fail(*args):
        raise error

    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    monkeypatch.setattr(store_module, "_update_minari_metadata", fail)
    with pytest.raises(type(error), match="disk full"):
        write_dataset(episodes, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root=tmp_path)
    assert list_datasets(tmp_path) == [] and list(tmp_path.rglob(".*")) == []
    assert "MINARI_DATASETS_PATH" not in os.environ  # restored after the write


KILLED_WRITE = """
import os, signal, sys
import basis_bench.demos.store as store
from basis_bench.demos import collect_episodes, write_dataset

def killed(*args):
    os.kill(os.getpid(), signal.SIGKILL)  # dies inside the write, its staging folder made

store._create_minari_dataset = killed
episodes = collect_episodes("BasisFruit-v1", "test", lambda o, r: 0, episodes=1, seed=0,
                            progress=False)
write_dataset(episodes, env_id="BasisFruit-v1", task="test", expert={"kind": "random"}, seed=0,
              root=sys.argv[1])
"""


def test_a_killed_write_leaves_a_staging_folder_the_next_write_removes(episodes, tmp_path):
    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(repo))
    killed = subprocess.run(
        [sys.executable, "-c", KILLED_WRITE, str(tmp_path)], env=env, capture_output=True
    )
    assert killed.returncode == -9, killed.stderr.decode()[-2000:]
    left = [p.name for p in tmp_path.iterdir() if p.name.startswith(".staging-")]
    assert len(left) == 1, left
    pid = int(left[0].split("-")[1])
    assert pid > 0 and pid != os.getpid()  # the name says who wrote it
    write_dataset(episodes, env_id=FRUIT, task="test", expert=EXPERT, seed=0, root=tmp_path)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert len(list_datasets(tmp_path)) == 1


def test_only_stale_staging_folders_are_removed(tmp_path):
    from basis_bench.demos.store import STALE_AFTER_S, _host_tag, remove_stale_folders

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], stdout=-1)
    dead = int(gone.stdout)
    host = _host_tag()
    now = time.time()

    def folder(name: str, age: float) -> Path:
        path = tmp_path / name
        (path / "basis-bench").mkdir(parents=True)
        os.utime(path, (now - age, now - age))
        return path

    stale = [
        folder(f".staging-{dead}-{host}-abc", 60),  # its writer is gone
        folder(".staging-q1w2e3", STALE_AFTER_S + 60),  # unnamed (older versions), a day old
        folder(f".staging-{os.getpid()}-elsewhere-abc", STALE_AFTER_S + 60),  # a day old
    ]
    kept = [
        folder(f".staging-{os.getpid()}-{host}-abc", 60),  # a write of this process
        folder(f".staging-{dead}-{host}-new", -60),  # newer than the write that looks
        folder(f".staging-{dead}-elsewhere-abc", 60),  # another machine's pid: not ours to test
        folder(".staging-q1w2e3r4", 60),  # unnamed and recent
        folder("basis-bench", STALE_AFTER_S + 60),  # not a staging folder
    ]
    # A write killed between moving the old dataset aside and moving the new one in: the old
    # one goes back.
    replaced = tmp_path / "basis-bench" / f".replaced-{dead}-{host}-xyz"
    (replaced / "fruit-test-random-greedy-s0-v1" / "data").mkdir(parents=True)
    os.utime(replaced, (now - 60, now - 60))
    assert sorted(remove_stale_folders(tmp_path, now)) == sorted(stale)
    assert remove_stale_folders(tmp_path / "basis-bench", now) == [replaced]
    assert all(p.is_dir() for p in kept) and not any(p.exists() for p in stale)
    assert (tmp_path / "basis-bench" / "fruit-test-random-greedy-s0-v1" / "data").is_dir()


def test_demos_make_reports_a_full_disk_in_one_line(tmp_path, monkeypatch, capsys):
    import basis_bench.demos.store as store_module
    from basis_bench.cli import main

    def full(staging, *args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(staging / "x.hdf5"))

    monkeypatch.setattr(store_module, "_create_minari_dataset", full)
    argv = ["demos", "make", "--env", FRUIT, "--episodes", "1", "--root", str(tmp_path)]
    assert main(argv) == 1
    out = capsys.readouterr().out
    assert "Traceback" not in out and "disk full (ENOSPC)" in out and "x.hdf5" in out, out
    assert [line for line in out.splitlines() if line.startswith("error:")]
    assert [p for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"task": "nope"}, "unknown task 'nope' for BasisFruit-v1"),
        ({"task": "train/0"}, "not task 'train/0''s weights times its reward features"),
        ({"seed": 1}, r"not collected with seed=1: their reset seeds begin \[0, 1, 2\]"),
        ({"env_id": "BasisRoundabout-v0", "task": "test"}, r"observations of shape \(8, 8, 3\)"),
        ({"expert": {"name": "planner"}}, "string 'kind'"),
        ({"expert": {"kind": "dqn", "net": object()}}, "JSON-ready"),
        ({"dataset_id": "no version"}, "malformed dataset id"),
    ],
)
def test_bad_writes(episodes, tmp_path, kwargs, match):
    arguments = {"env_id": FRUIT, "task": "test", "expert": EXPERT, "seed": 0, "root": tmp_path}
    with pytest.raises(ValueError, match=match):
        write_dataset(episodes, **(arguments | kwargs))
    assert list_datasets(tmp_path) == []


# ---------------------------------------------------------------------- command line
def test_demos_show_and_list_commands(written, capsys):
    import argparse

    from rich.console import Console

    from basis_bench.demos.cli import add_demos_commands

    root, dataset_id = written
    parser = argparse.ArgumentParser()
    add_demos_commands(parser.add_subparsers(dest="command", required=True))
    console = Console(width=200, force_terminal=False)

    def run(*argv):
        args = parser.parse_args(list(argv))
        return args.run(args, console)

    assert run("demos", "list", "--root", str(root)) == 0
    assert dataset_id in capsys.readouterr().out
    assert run("demos", "show", dataset_id, "--root", str(root)) == 0
    out = capsys.readouterr().out
    assert "BasisFruit-v1" in out and "yes" in out
    assert run("demos", "show", dataset_id, "--root", str(root), "--json") == 0
    assert json.loads(capsys.readouterr().out)["checksum"]["verified"] is True
    data_file(root, dataset_id).write_bytes(b"")
    assert run("demos", "show", dataset_id, "--root", str(root)) == 1
    assert "truncated" in capsys.readouterr().out
    assert run("demos", "show", "basis-bench/x-v1", "--root", str(root)) == 2


def test_parallel_collection_gives_the_same_episodes():
    from basis_bench.experts import load_expert

    policy = load_expert("BasisFruit-v1", "test")  # a Boltzmann expert: uses the policy rng
    args = dict(env_id="BasisFruit-v1", task="test", policy=policy, episodes=3, seed=5)
    one = collect_episodes(**args, progress=False)
    two = collect_episodes(**args, progress=False, workers=2)
    assert data_sha256(one) == data_sha256(two)


def test_demos_make_interrupted_writes_nothing(tmp_path, monkeypatch, capsys):
    import basis_bench.demos.collect as collect
    from basis_bench.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(collect, "collect_episodes", interrupted)
    argv = ["demos", "make", "--env", FRUIT, "--episodes", "1", "--root", str(tmp_path)]
    assert main(argv) == 130
    out = capsys.readouterr().out
    assert "interrupted: nothing written" in out and "Traceback" not in out
    assert list(tmp_path.iterdir()) == []
