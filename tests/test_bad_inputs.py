"""Bad command-line input: each case is refused with one line that names the field and what is
valid (exit 2, no traceback), before any work (for ``demos make``: before any collection, the
existence of the dataset included)."""

from __future__ import annotations

import pytest

from basis_bench.cli import main
from basis_bench.demos import default_dataset_id
from basis_bench.experts import expert_description

FRUIT = "BasisFruit-v1"


@pytest.fixture
def no_collection(monkeypatch):
    """Collecting demonstrations fails the test: every check comes before it."""
    import basis_bench.demos.collect as collect

    def collect_episodes(*args, **kwargs):
        raise AssertionError("collection started before the input was checked")

    monkeypatch.setattr(collect, "collect_episodes", collect_episodes)


def run(argv: list[str], capsys) -> tuple[int, str]:
    """Exit code and output (stdout and stderr) of ``basis-bench ARGV``; argparse's own errors
    exit through SystemExit."""
    try:
        code = main(argv)
    except SystemExit as exit:
        code = exit.code
    captured = capsys.readouterr()
    return code, captured.out + captured.err


MAKE = ["demos", "make", "--episodes", "1"]


@pytest.mark.parametrize(
    "argv, code, words",
    [
        (["--env", "NoEnv-v0"], 2, ["--env", "unknown environment 'NoEnv-v0'", FRUIT]),
        (["--env", FRUIT, "--task", "nope"], 2, ["--task", "unknown task 'nope'", "train/0"]),
        (["--env", FRUIT, "--temperature", "0"], 2, ["--temperature", "positive finite", "0"]),
        (["--env", FRUIT, "--temperature", "-1"], 2, ["--temperature", "positive finite"]),
        (["--env", FRUIT, "--temperature", "nan"], 2, ["--temperature", "positive finite", "nan"]),
        (["--env", FRUIT, "--temperature", "inf"], 2, ["--temperature", "positive finite", "inf"]),
        (["--env", FRUIT, "--temperature", "hot"], 2, ["--temperature", "'hot'"]),
        (["--env", FRUIT, "--seed", "-1"], 2, ["--seed", "non-negative integer", "-1"]),
        (["--env", FRUIT, "--seed", "1.5"], 2, ["--seed", "non-negative integer", "'1.5'"]),
        (["--env", FRUIT, "--root", "{file}"], 2, ["--root", "is a file", "give a folder"]),
        (["--env", FRUIT, "--root", "{file}/sub"], 2, ["--root", "lies under", "a file"]),
        (["--env", FRUIT, "--id", "no version"], 2, ["--id", "malformed dataset id", "-v1"]),
        (["--env", FRUIT, "--id", "basis-bench/x-v1", "--workers", "0"], 2, ["--workers"]),
    ],
)
def test_demos_make_refuses_bad_input_before_collecting(
    argv, code, words, tmp_path, capsys, no_collection
):
    file = tmp_path / "a-file"
    file.write_text("")
    root = ["--root", str(tmp_path / "root")] if "--root" not in argv else []
    argv = [a.replace("{file}", str(file)) for a in argv]
    got, out = run(MAKE + argv + root, capsys)
    assert got == code, out
    assert "Traceback" not in out
    for word in words:
        assert word in out, (word, out)
    assert not (tmp_path / "root").exists()


@pytest.mark.parametrize(
    "amount, words",
    [
        (["--transitions", "999999999999"], ["--transitions", "at most 128,000,000", "256 steps"]),
        (["--episodes", "600000"], ["--episodes", "at most 500,000 episodes"]),
        (["--transitions", "0"], ["--transitions", "positive integer"]),
        (["--episodes", "-3"], ["--episodes", "positive integer"]),
    ],
)
def test_demos_make_refuses_an_impossible_amount(amount, words, tmp_path, capsys, no_collection):
    argv = ["demos", "make", "--env", FRUIT, *amount, "--root", str(tmp_path)]
    code, out = run(argv, capsys)
    assert code == 2 and "Traceback" not in out, out
    for word in words:
        assert word in out, (word, out)


def test_demos_make_refuses_an_existing_dataset_before_collecting(tmp_path, capsys, no_collection):
    expert = expert_description(FRUIT)
    dataset_id = default_dataset_id(FRUIT, "test", expert, 0)
    (tmp_path / dataset_id).mkdir(parents=True)
    code, out = run([*MAKE, "--env", FRUIT, "--root", str(tmp_path)], capsys)
    assert code == 2 and "Traceback" not in out, out
    assert "already exists" in out and "--force" in out and dataset_id in out
    # With --force the checks pass and collection starts (here: the patched collector fails).
    with pytest.raises(AssertionError, match="collection started"):
        main([*MAKE, "--env", FRUIT, "--root", str(tmp_path), "--force"])


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--workers", "0"], ["--workers", "positive integer"]),
        (["--backend", "nope"], ["--backend", "invalid choice"]),
        (["--envs", "NoEnv-v0"], ["unknown env", FRUIT]),
        (["--seeds", "x"], ["--seeds", "expected N or a list of integers"]),
    ],
)
def test_run_refuses_bad_input_before_any_work(argv, words, tmp_path, capsys):
    defaults = {"--envs": FRUIT, "--demos": "20", "--seeds": "1"}
    extra = [x for flag, value in defaults.items() if flag not in argv for x in (flag, value)]
    results = tmp_path / "results"
    code, out = run(
        ["run", "--agents", "basis", *argv, *extra, "--results", str(results), "--quiet"], capsys
    )
    assert code == 2 and "Traceback" not in out, out
    for word in words:
        assert word in out, (word, out)
    assert not results.exists()
