"""``basis-bench validate``: the record schema, internal consistency, duplicates across sweeps,
version warnings and ``--recompute``, on a two-cell sweep of the toy env (seconds)."""

import argparse
import io
import json
import shutil
from pathlib import Path

import pytest
import toy_env
from rich.console import Console

from basis_bench.envs import register_env
from basis_bench.harness.agents import resolve_agent
from basis_bench.harness.cli import add_harness_commands
from basis_bench.harness.leaderboard import load_results
from basis_bench.harness.records import RecordError, agent_code, check_record
from basis_bench.harness.schema import RECORD_SCHEMA, schema_problems, schema_text
from basis_bench.harness.validate import check_folder, validate_folder

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "leaderboard" / "results" / "quick"


def cli(*argv: str) -> tuple[int, str]:
    """Run a harness command; its exit code and what it printed."""
    parser = argparse.ArgumentParser(prog="basis-bench")
    add_harness_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args([str(a) for a in argv])
    out = io.StringIO()
    code = args.run(args, Console(file=out, width=400))
    return code, out.getvalue()


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """A smoke sweep of bc and basis on the toy env: one cell each."""
    register_env(toy_env.CARD)
    results = tmp_path_factory.mktemp("results")
    code, text = cli(
        *("run", "--profile", "smoke", "--envs", toy_env.TOY_ID, "--agents", "bc,basis"),
        *("--results", results, "--name", "toy", "--quiet", "--no-leaderboard"),
    )
    assert code == 0, text
    return results / "toy"


def copy_sweep(sweep: Path, target: Path) -> Path:
    shutil.copytree(sweep, target, ignore=shutil.ignore_patterns(".lock"))
    return target


def cell_file(sweep: Path, agent: str) -> Path:
    (path,) = sweep.glob(f"cells/*/{agent}--*.json")
    return path


def edit(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data, indent=2))


def test_the_published_schema_is_the_one_checked_and_holds_for_every_committed_record():
    assert (ROOT / "docs" / "record-schema.json").read_text() == schema_text()
    records = [json.loads(p.read_text()) for p in COMMITTED.glob("cells/*/*.json")]
    assert records and all(schema_problems(r) == [] for r in records)
    jsonschema = pytest.importorskip("jsonschema")  # any JSON Schema tool agrees
    jsonschema.Draft202012Validator.check_schema(RECORD_SCHEMA)
    for record in records[:5]:
        jsonschema.validate(record, RECORD_SCHEMA)


def test_the_committed_quick_leaderboard_validates():
    code, text = cli("validate", COMMITTED)
    assert code == 0, text
    assert "valid" in text and "problem" not in text


def test_every_record_carries_its_agents_code_version(sweep):
    record = json.loads(cell_file(sweep, "bc").read_text())
    code = record["provenance"]["agent_code"]
    assert code == agent_code(resolve_agent("bc"))
    assert code["distribution"] == "basis-bench" and code["version"]
    assert "basis_bench.agents.baselines.bc" in code["modules"] and len(code["sha256"]) == 64


def test_the_schema_rejects_a_wrong_type_and_a_missing_field(sweep, tmp_path):
    record = json.loads(cell_file(sweep, "basis").read_text())
    typed = json.loads(json.dumps(record))
    typed["metrics"]["agent_return"] = "25.5"
    with pytest.raises(RecordError, match=r'metrics.agent_return is "25.5"; expected number'):
        check_record(typed)
    missing = json.loads(json.dumps(record))
    del missing["budgets_used"]["irl_env_steps"]
    with pytest.raises(RecordError, match="budgets_used lacks irl_env_steps"):
        check_record(missing)
    # In a folder: a validate problem, and the leaderboard skips the record instead of crashing.
    copy = copy_sweep(sweep, tmp_path / "typed")
    edit(cell_file(copy, "basis"), lambda r: r["metrics"].update(agent_return="25.5"))
    code, text = cli("validate", copy)
    assert code == 1 and "metrics.agent_return" in text
    records, problems = load_results(copy)
    assert len(records) == 1 and "metrics.agent_return" in problems[0]


def test_an_edited_value_difference_is_caught_by_the_consistency_check(sweep, tmp_path):
    copy = copy_sweep(sweep, tmp_path / "edited")
    edit(cell_file(copy, "bc"), lambda r: r["metrics"].update(imitation_value_difference=-900))
    (problems, valid) = validate_folder(copy)[copy]
    assert valid == 1
    assert any(
        "imitation_value_difference is -900" in p and "mean(expert_returns)" in p for p in problems
    )
    code, _ = cli("validate", copy)
    assert code == 1
    records, skipped = load_results(copy)  # the leaderboard does not rank it
    assert [r["cell"]["agent"] for r in records] == ["basis"] and "-900" in skipped[0]


def test_a_cell_in_two_sweep_folders_is_reported(sweep, tmp_path):
    copy_sweep(sweep, tmp_path / "all" / "first")
    copy_sweep(sweep, tmp_path / "all" / "second")
    results = validate_folder(tmp_path / "all")
    for name, other in (("first", "second"), ("second", "first")):
        problems, _ = results[tmp_path / "all" / name]
        twice = [p for p in problems if "count it twice" in p]
        assert len(twice) == 2 and all(str(tmp_path / "all" / other) in p for p in twice)


def test_other_package_versions_warn_but_pass(sweep, tmp_path):
    copy = copy_sweep(sweep, tmp_path / "versions")
    edit(cell_file(copy, "bc"), lambda r: r["provenance"]["package_versions"].update(numpy="1.0"))
    installed = json.loads(cell_file(sweep, "bc").read_text())["provenance"]["package_versions"]
    assert check_folder(copy).warnings == [
        f"1 record(s) were made with numpy 1.0; installed here: {installed['numpy']} "
        "(a rerun here may give other numbers)"
    ]
    code, text = cli("validate", copy)
    assert code == 0 and "warning: 1 record(s) were made with numpy 1.0" in text


def test_a_record_made_before_a_default_changed_warns_but_passes(sweep, tmp_path):
    copy = copy_sweep(sweep, tmp_path / "old-default")
    edit(cell_file(copy, "bc"), lambda r: r["agent"]["config"].update(learning_rate=0.5))
    (warning,) = check_folder(copy).warnings
    assert warning == (
        f"{copy}: 1 record(s) of bc on {toy_env.TOY_ID} were made at another config than "
        "today's (learning_rate differs: a default changed since); a rerun of the sweep redoes them"
    )
    code, text = cli("validate", copy)
    assert code == 0 and "were made at another config than today's" in text


def test_recompute_passes_an_untouched_sweep_and_fails_a_consistent_forgery(sweep, tmp_path):
    code, text = cli("validate", sweep, "--recompute", "--quiet")
    assert code == 0, text
    assert "recomputed 2 of 2 valid cells" in text and "matches its record" in text

    copy = copy_sweep(sweep, tmp_path / "forged")  # a results root without the datasets

    def forge(record):  # one better episode, every summary made to agree with it
        m = record["metrics"]
        m["agent_returns"][0] += 1.0
        m["agent_return"] += 1.0 / len(m["agent_returns"])
        m["imitation_value_difference"] -= 1.0 / len(m["agent_returns"])
        expert, random = m["expert_return"], m["random_return"]
        m["normalised_score"] = (m["agent_return"] - random) / (expert - random)
        record["provenance"]["cpu"] = {"model": "Another CPU", "torch_capability": "AVX512"}

    forged = cell_file(copy, "basis")
    edit(forged, forge)
    assert cli("validate", copy)[0] == 0  # consistent: only a rerun can tell
    code, text = cli("validate", copy, "--recompute", "1", "--recompute-seed", "0", "--quiet")
    assert "recomputed 1 of 2 valid cells (chosen with --recompute-seed 0)" in text
    if forged.stem not in text:  # seed 0 drew the other cell: rerun them all
        code, text = cli("validate", copy, "--recompute", "--quiet")
    assert code == 1
    assert f"{forged.stem}: recomputed, it differs from its record" in text
    assert "metrics.agent_returns[0]" in text and "metrics.agent_return " in text
    words = " ".join(text.split())  # the console wraps long lines
    assert "(the record was made on another CPU: Another CPU, torch AVX512; this one: " in words


def test_a_recomputed_difference_names_the_cpus_when_they_differ():
    from basis_bench.harness.recompute import _other_cpu
    from basis_bench.provenance import cpu_description

    here = {"cpu": cpu_description()}
    assert _other_cpu(here, here) == ""
    assert "does not name its CPU" in _other_cpu({}, here)  # records before 2026-12-23
    other = {"cpu": {**cpu_description(), "torch_capability": "AVX512_BF16"}}
    assert "made on another CPU" in _other_cpu(other, here)


def test_recompute_refuses_a_dataset_that_is_not_the_records(sweep, tmp_path):
    root = tmp_path / "root"
    copy = copy_sweep(sweep, root / "toy")
    shutil.copytree(sweep.parent / "datasets", root / "datasets")
    edit(cell_file(copy, "bc"), lambda r: r["dataset"].update(data_sha256="0" * 64))
    code, text = cli("validate", copy, "--recompute", "--quiet")
    assert code == 1 and "has data_sha256" in text and "the record names 000000000000" in text


def test_bad_recompute_arguments_exit_2(sweep):
    for argv in (["--recompute", "0"], ["--recompute", "x"], ["--recompute-seed", "-1"]):
        with pytest.raises(SystemExit) as stop:
            cli("validate", sweep, *argv)
        assert stop.value.code == 2
    assert cli("validate", sweep, "--recompute-seed", "3")[0] == 2


def test_an_agent_files_code_version_does_not_depend_on_where_it_lies(tmp_path):
    source = "from basis_bench.agents.baselines.bc import BCAgent\n\nclass Mine(BCAgent): ...\n"
    versions = []
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "mine.py").write_text(source)
        versions.append(agent_code(resolve_agent(f"{tmp_path / folder / 'mine.py'}:Mine")))
    assert versions[0] == versions[1] and "file:mine.py" in versions[0]["modules"]


def test_steps_used_past_the_cap_or_a_best_step_after_the_last_are_inconsistent():
    from basis_bench.harness.consistency import consistency_problems

    committed = Path(__file__).resolve().parents[1] / "leaderboard" / "results" / "quick"
    path = committed / "cells" / "BasisFruit-v1" / "iql--BasisFruit-v1--test--n1000--s0.json"
    record = json.loads(path.read_text())
    assert consistency_problems(record) == []
    used = record["budgets_used"]
    used["irl_best_step"] = used["irl_gradient_steps"] + 10
    assert any("after the last step taken" in p for p in consistency_problems(record))
    used["irl_gradient_steps"] = used["irl_best_step"] = 10_000
    assert any("over its budget of 200" in p for p in consistency_problems(record))


def test_recompute_without_the_datasets_collects_the_seeds_largest_count(tmp_path):
    """A fresh clone has records but no datasets: the rerun of a small count must collect the
    seed's dataset up to its largest count, as the sweep did, or its sha256 differs."""
    register_env(toy_env.CARD)
    results = tmp_path / "results"
    code, text = cli(
        *("run", "--profile", "smoke", "--envs", toy_env.TOY_ID, "--agents", "bc"),
        *("--demos", "10,60", "--results", results, "--name", "toy", "--quiet"),
        "--no-leaderboard",
    )
    assert code == 0, text
    copy = copy_sweep(results / "toy", tmp_path / "clone" / "toy")  # no datasets beside it
    (small,) = copy.glob("cells/*/bc--*n10--*.json")
    for seed in range(10):  # until the draw is the small count's cell
        code, text = cli("validate", copy, "--recompute", "1", "--recompute-seed", seed, "--quiet")
        if small.stem in text.split("chosen with")[1].splitlines()[0]:
            break
    assert code == 0 and "matches its record" in text, text
