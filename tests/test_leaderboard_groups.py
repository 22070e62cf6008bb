"""The leaderboard's rows: grouped by agent name, class and settings, a record counted once,
record text escaped, wrongly typed records skipped, the CSV's columns, the records as a table.

Records are copies of committed ones (leaderboard/results/quick), edited and written to
tmp_path; nothing runs a sweep."""

from __future__ import annotations

import copy
import csv
import json
import shutil
from pathlib import Path

import pytest
from rich.console import Console

from basis_bench.envs import env_card
from basis_bench.harness.cli import cmd_leaderboard
from basis_bench.harness.frame import load_records_frame, load_records_table
from basis_bench.harness.leaderboard import (
    CSV_FIELDS,
    PLOT_FILE,
    _remove_stale_plots,
    aggregate,
    config_hash,
    grouping_warnings,
    load_results,
    render_table,
    settings_hash,
    write_leaderboard,
)
from basis_bench.harness.paper_board import write_board
from basis_bench.harness.records import settings_sha256
from basis_bench.harness.spec import Cell

FRUIT = "BasisFruit-v1"
COMMITTED = Path(__file__).resolve().parents[1] / "leaderboard" / "results" / "quick" / "cells"


def committed(agent: str = "bc", n: int = 100, seed: int = 0) -> dict:
    path = COMMITTED / FRUIT / f"{agent}--{FRUIT}--test--n{n}--s{seed}.json"
    return json.loads(path.read_text())


def write(sweep: Path, record: dict) -> Path:
    """Write ``record`` into ``sweep`` as a sweep would, its cell id and hash made to match."""
    cell = Cell.from_dict(record["cell"])
    record["cell_id"] = cell.cell_id
    record["settings_sha256"] = settings_sha256(cell, record["settings"])
    path = sweep / "cells" / cell.env_id / f"{cell.cell_id}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record))
    return path


def longer(record: dict) -> dict:
    """``record`` as if run at 2,000 IRL gradient steps (its episodes kept: the record stays
    consistent, :mod:`basis_bench.harness.consistency`)."""
    record = copy.deepcopy(record)
    record["settings"]["budgets"]["irl_gradient_steps"] = 2000
    record["budgets"]["irl_gradient_steps"] = 2000
    return record


def rows_of(rows, agent_prefix: str, n: int = 100):
    return [
        r for r in rows if r.kind == "agent" and r.agent.startswith(agent_prefix) and r.n_demos == n
    ]


def board(results: Path, tmp_path: Path) -> tuple[int, str]:
    """Run ``basis-bench leaderboard`` (no plots) on ``results``; its exit code and output."""
    import argparse

    console = Console(width=300, record=True)
    args = argparse.Namespace(
        results=results, out=tmp_path / "out", no_plots=True, no_files=False, task="test"
    )
    return cmd_leaderboard(args, console), console.export_text()


def test_records_of_one_settings_but_two_agent_configs_are_not_pooled(tmp_path):
    """A default changed between seeds (the settings hold only the overrides): two rows."""
    old = committed(seed=2)
    old["agent"]["config"]["learning_rate"] = 0.5
    for record in (committed(seed=0), committed(seed=1), old):
        write(tmp_path / "r" / "quick", record)
    records, problems = load_results(tmp_path / "r")
    assert problems == [] and settings_hash(old) == settings_hash(committed())
    short = {config_hash(committed())[:8]: 2, config_hash(old)[:8]: 1}
    rows = rows_of(aggregate(records), "bc")
    assert {r.agent: r.seeds for r in rows} == {f"bc [config {c}]": n for c, n in short.items()}
    warning = next(line for line in grouping_warnings(records) if "'bc'" in line)
    assert "2 agent configs" in warning and all(c in warning for c in short)


def test_records_of_other_settings_are_separate_rows_with_their_hash_and_a_warning(tmp_path):
    for seed in (0, 1, 2):
        write(tmp_path / "r" / "quick", committed(seed=seed))
    for seed in (0, 1):
        write(tmp_path / "r" / "long", longer(committed(seed=seed)))
    records, problems = load_results(tmp_path / "r")
    assert problems == [] and len(records) == 5
    quick, long = committed(), longer(committed())
    short = {settings_hash(quick)[:8]: 3, settings_hash(long)[:8]: 2}
    rows = rows_of(aggregate(records), "bc")
    assert {r.agent: r.seeds for r in rows} == {f"bc [{sha}]": n for sha, n in short.items()}
    assert {r.name for r in rows} == {"bc"} and {r.settings for r in rows} == set(short)
    warning = next(line for line in grouping_warnings(records) if "'bc'" in line)
    assert all(sha in warning for sha in short) and "not pooled" in warning
    code, text = board(tmp_path / "r", tmp_path)
    assert code == 0 and "warning:" in text and all(f"bc [{sha}]" in text for sha in short)
    readme = (tmp_path / "out" / "README.md").read_text()
    assert all(f"| bc [{sha}] |" in readme for sha in short)


def test_one_settings_keeps_the_plain_name_and_no_warning():
    records = [committed(seed=s) for s in (0, 1, 2)]
    (row,) = rows_of(aggregate(records), "bc")
    assert row.agent == "bc" and row.seeds == 3 and grouping_warnings(records) == []


def test_an_agents_extra_expert_data_does_not_split_the_reference_rows():
    # mt-irl's records name its pre-training demonstrations; they are its input, not the
    # references', so its records share the other agents' reference rows.
    records = [committed(seed=0), committed("mt-irl", seed=0)]
    assert "pretraining_demonstrations" in records[1]["settings"]
    references = [r for r in aggregate(records) if r.kind != "agent"]
    assert references and all("[" not in r.agent for r in references)
    assert len({r.agent for r in references}) == len(references)
    assert grouping_warnings(records) == []


def test_the_same_cell_in_two_sweep_folders_is_counted_once(tmp_path):
    first = write(tmp_path / "r" / "a", committed(seed=0))
    second = write(tmp_path / "r" / "b", committed(seed=0))
    write(tmp_path / "r" / "b", committed(seed=1))
    records, problems = load_results(tmp_path / "r")
    assert len(records) == 2 and len(problems) == 1
    assert str(first) in problems[0] and str(second) in problems[0]
    assert "counted once" in problems[0]
    (row,) = rows_of(aggregate(records), "bc")
    assert row.seeds == 2
    # aggregate() counts a copy once too, when given one.
    (row,) = rows_of(aggregate([committed(seed=0), committed(seed=0)]), "bc")
    assert row.seeds == 1


def named(record: dict, spec: str, cls: str, name: str = "my-agent") -> dict:
    record = copy.deepcopy(record)
    record["cell"]["agent"] = record["agent"]["spec"] = spec
    record["agent"].update(name=name, **{"class": cls})
    return record


def test_rows_carry_the_agents_name_whatever_the_command_line_called_it():
    records = [
        named(committed(seed=0), "agents/my_agent.py:MyAgent", "basis_bench_user_agent_1a:MyAgent"),
        named(committed(seed=1), "examples.my_agent:MyAgent", "examples.my_agent:MyAgent"),
    ]
    (row,) = rows_of(aggregate(records), "my-agent")
    assert row.agent == "my-agent" and row.seeds == 2
    # The same seed under both spellings is one record.
    twice = records + [named(committed(seed=0), "examples.my_agent:MyAgent", "x:MyAgent")]
    assert rows_of(aggregate(twice), "my-agent")[0].seeds == 2


def test_two_classes_under_one_name_are_separate_rows_labelled_with_the_class():
    records = [
        named(committed(seed=0), "examples.my_agent:MyAgent", "examples.my_agent:MyAgent"),
        named(committed(seed=0), "other.agent:OtherAgent", "other.agent:OtherAgent"),
    ]
    rows = rows_of(aggregate(records), "my-agent")
    assert sorted(r.agent for r in rows) == ["my-agent (MyAgent)", "my-agent (OtherAgent)"]
    assert any("2 agent classes are named 'my-agent'" in w for w in grouping_warnings(records))


def test_record_text_renders_literally(tmp_path):
    evil = committed(seed=0)
    evil["agent"]["name"] = "[/bold]evil"
    records = [evil]
    console = Console(width=300, record=True)
    render_table(aggregate(records), console, records=records)
    assert "[/bold]evil" in console.export_text()
    write(tmp_path / "r" / "s", evil)
    code, text = board(tmp_path / "r", tmp_path)
    assert code == 0 and "[/bold]evil" in text


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda r: r["metrics"].update(normalised_score="high"), "metrics.normalised_score"),
        (lambda r: r["metrics"].update(ceiling_returns="many"), "metrics.ceiling_returns"),
        (lambda r: r["budgets_used"].update(pretrain_env_steps="8k"), "budgets_used"),
        (lambda r: r["reference"]["policies"]["expert"].update(returns="x"), "reference.policies"),
        (lambda r: r["metrics"]["behaviour"].update(tv_distance=[1]), "metrics.behaviour"),
    ],
)
def test_a_wrongly_typed_record_is_skipped_with_its_file_named(tmp_path, edit, field):
    bad = committed(seed=0)
    edit(bad)
    path = write(tmp_path / "r" / "s", bad)
    write(tmp_path / "r" / "s", committed(seed=1))
    records, problems = load_results(tmp_path / "r")
    assert len(records) == 1 and len(problems) == 1
    assert problems[0].startswith(str(path)) and field in problems[0]
    code, text = board(tmp_path / "r", tmp_path)
    assert code == 0 and "skipped:" in text


def test_the_csv_has_the_class_settings_budget_and_code_version_columns(tmp_path):
    records = [committed("mt-irl", n, seed) for n in (100, 1000) for seed in (0, 1)]
    for record in records[:2]:  # the row of 100 demonstrations
        record["provenance"]["agent_code"] = {"sha256": "c0de"}
    write_leaderboard(records, tmp_path, plots=False)
    with (tmp_path / "leaderboard.csv").open() as file:
        reader = csv.DictReader(file)
        assert tuple(reader.fieldnames) == CSV_FIELDS
        lines = list(reader)
    for column in ("settings_hash", "irl_gradient_steps_budget", "git_revision", "agent_code"):
        assert column in CSV_FIELDS
    row = next(line for line in lines if line["kind"] == "agent" and line["n_demos"] == "100")
    assert row["agent"] == "mt-irl" and row["agent_class"].endswith(":MultiTaskIRLAgent")
    assert row["settings_hash"] == settings_hash(records[0])[:8] and row["profile"] == "quick"
    quick = env_card(FRUIT).budgets_for("quick")
    assert row["pretrain_env_steps_budget"] == str(quick.pretrain_env_steps)
    assert row["irl_gradient_steps_budget"] == str(quick.irl_gradient_steps)
    assert row["irl_env_steps_used"] == "0" and row["expert_transitions_outside_test"] == "30000"
    provenance = records[0]["provenance"]
    assert row["basis_bench_version"] == provenance["package_versions"]["basis-bench"]
    assert row["git_revision"] == provenance["git_revision"]
    assert row["agent_code"] == "c0de"
    reference = next(line for line in lines if line["kind"] == "reference reward")
    assert len(reference["settings_hash"]) == 8 and reference["agent_class"] == ""


def test_only_plots_of_the_leaderboards_naming_are_removed(tmp_path):
    names = [
        "BasisFruit-v0-value-difference.png",
        "BasisFruit-v0-reward-error.png",
        f"{FRUIT}-behaviour.png",
        f"{FRUIT}-reward-epic.png",
        "my-figure.png",
        "notes.txt",
    ]
    for name in names:
        (tmp_path / name).write_bytes(b"")
    assert PLOT_FILE.fullmatch(f"{FRUIT}-reoptimised-value-difference.png")
    removed = _remove_stale_plots(tmp_path, [tmp_path / f"{FRUIT}-behaviour.png"])
    assert sorted(p.name for p in removed) == sorted(names[:2] + [f"{FRUIT}-reward-epic.png"])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[2:3] + names[4:])


def test_validation_task_records_have_their_own_board_and_never_join_the_test_one(tmp_path):
    val = copy.deepcopy(committed())
    val["cell"]["task"] = "val"
    write(tmp_path / "a", committed())
    write(tmp_path / "a", val)
    test_records, problems = load_results(tmp_path)
    assert [r["cell"]["task"] for r in test_records] == ["test"]
    assert problems == ["1 record(s) of task 'val' left out: this board is 'test''s"]
    val_records, _ = load_results(tmp_path, task="val")
    assert [r["cell"]["task"] for r in val_records] == ["val"]
    assert sorted(r["task"] for r in load_records_table(tmp_path)) == ["test", "val"]


def test_records_load_as_flat_rows_and_a_data_frame(tmp_path):
    write(tmp_path / "r" / "s", committed("basis", 100, 0))
    write(tmp_path / "r" / "s", committed("bc", 100, 0))
    rows = load_records_table(tmp_path / "r")
    assert [r["agent"] for r in rows] == ["basis", "bc"]
    assert all(not isinstance(v, dict) for row in rows for v in row.values())
    assert rows[0]["reoptimised_value_difference"] > 0 and rows[1]["epic_distance"] is None
    assert len(rows[0]["agent_returns"]) == 5
    assert rows[0]["settings_hash"] == rows[1]["settings_hash"]
    pandas = pytest.importorskip("pandas")
    frame = load_records_frame(tmp_path / "r")
    assert isinstance(frame, pandas.DataFrame) and frame.shape[0] == 2
    assert set(frame.columns) == set(rows[0])


def test_the_committed_leaderboard_regenerates_byte_for_byte(tmp_path):
    """``basis-bench leaderboard`` on the committed records writes the committed README and
    CSV: a change to the leaderboard's code regenerates them in the same commit."""
    records, problems = load_results(COMMITTED.parent.parent)
    assert problems == []
    shutil.copytree(COMMITTED.parents[2] / "curves", tmp_path / "curves")  # the README links them
    write_board(records, tmp_path, plots=False)  # the command's: with the paper's claims
    for name in ("README.md", "leaderboard.csv"):
        assert (tmp_path / name).read_bytes() == (COMMITTED.parents[2] / name).read_bytes(), name


def paper_copy(record: dict) -> dict:
    """``record`` as a ``paper`` profile record: the profile and longer budgets (the paper's
    are another settings hash; the episodes are kept, so the record stays consistent)."""
    return longer(record) | {"profile": "paper"}


def section(readme: str, heading: str) -> str:
    """The text of the README's ``## <heading>`` section (up to the next ``## ``)."""
    start = readme.index(f"\n## {heading}\n")
    end = readme.find("\n## ", start + 1)
    return readme[start : None if end < 0 else end]


def test_each_profile_has_its_section_paper_first_never_pooled(tmp_path):
    from basis_bench.harness.paper_board import write_board

    for agent in ("basis", "bc"):
        for seed in (0, 1, 2):
            write(tmp_path / "r" / "quick", committed(agent, seed=seed))
        for seed in (0, 1):
            write(tmp_path / "r" / "paper", paper_copy(committed(agent, seed=seed)))
    records, problems = load_results(tmp_path / "r")
    assert problems == [] and len(records) == 10
    # Two profiles are two sections, not two settings of one agent: no warning.
    assert grouping_warnings(records) == []
    out = tmp_path / "out"
    stale = [f"{FRUIT}-behaviour.png", f"custom-{FRUIT}-reward-epic.png"]  # before profiles; gone
    (out / "plots").mkdir(parents=True)
    for name in [*stale, "my-figure.png"]:
        (out / "plots" / name).write_bytes(b"")
    write_board(records, out)
    readme = (out / "README.md").read_text()
    headings = [line for line in readme.splitlines() if line.startswith("## ")]
    assert headings == ["## paper profile", "## quick profile"]
    assert "[paper](#paper-profile)" in readme and "[quick](#quick-profile)" in readme
    paper, quick = section(readme, "paper profile"), section(readme, "quick profile")
    # The claims come first in the paper section, and only there.
    assert paper.index("### The paper's claims") < paper.index(f"### {FRUIT} (paper)")
    assert "paper's claims" not in quick and "figures/paper-value-difference.png" in paper
    # Each section's rows, conditions and seeds note are of its own records.
    assert "**Profile**: paper; **seeds**: 2 (0, 1)" in paper
    assert "**Profile**: quick; **seeds**: 3 (0, 1, 2)" in quick
    assert f"| {FRUIT} (quick)" not in paper and "(paper)" not in quick
    for text in (paper, quick):
        assert "| bc |" in text and "| bc [" not in text and "(n=" not in text
    assert f"`{settings_hash(paper_copy(committed()))[:8]}`" in paper
    assert f"`{settings_hash(committed())[:8]}`" in quick
    # Every plot the README links exists, and each profile has its own files.
    links = [line.split("](", 1)[1][:-1] for line in readme.splitlines() if "](plots/" in line]
    assert len(links) == len(set(links)) == 10 and all((out / link).is_file() for link in links)
    names = {p.name for p in (out / "plots").iterdir()}
    assert {f"paper-{FRUIT}-behaviour.png", f"quick-{FRUIT}-behaviour.png"} <= names
    assert "my-figure.png" in names and not names & set(stale)
    assert all(PLOT_FILE.fullmatch(n) for n in names - {"my-figure.png"})
    # The CSV: one line per profile and row, the paper's first, each with its profile.
    with (out / "leaderboard.csv").open() as file:
        lines = list(csv.DictReader(file))
    bc = [line for line in lines if line["agent"] == "bc" and line["kind"] == "agent"]
    assert [(line["profile"], line["seeds"]) for line in bc] == [("paper", "2"), ("quick", "3")]
    constant = [line for line in lines if line["agent"] == "constant"]
    assert [(line["profile"], line["seeds"]) for line in constant] == [
        ("paper", "2"),
        ("quick", "3"),
    ]
    assert {line["profile"] for line in lines} == {"paper", "quick"}
    # The console prints a table per profile too.
    code, text = board(tmp_path / "r", tmp_path)
    assert code == 0 and "warning:" not in text
    assert text.index("(paper profile)") < text.index("(quick profile)")


def test_a_record_under_two_profiles_is_in_both_and_other_profiles_sort_after(tmp_path):
    """A record's copy under another profile is no copy (each profile is its own board);
    profiles but paper and quick follow by name, records without one (custom) last."""
    for profile in ("quick", "paper", "fruit-5seed", None):
        write(tmp_path / "r" / str(profile), committed() | {"profile": profile})
    records, problems = load_results(tmp_path / "r")
    assert problems == [] and len(records) == 4
    write_leaderboard(records, tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text()
    headings = [line for line in readme.splitlines() if line.startswith("## ")]
    order = ["paper", "quick", "fruit-5seed", "custom"]
    assert headings == [f"## {name} profile" for name in order]
    for name in order:
        assert f"**Profile**: {name}; **seeds**: 1 (0)" in section(readme, f"{name} profile")
    with (tmp_path / "out" / "leaderboard.csv").open() as file:
        bc = [line for line in csv.DictReader(file) if line["agent"] == "bc"]
    assert [(line["profile"], line["seeds"]) for line in bc] == [
        ("paper", "1"),
        ("quick", "1"),
        ("fruit-5seed", "1"),
        ("", "1"),
    ]
