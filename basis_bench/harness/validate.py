"""``basis-bench validate``: check a submitted results folder before it joins the leaderboard.

The folder is one sweep (it has a ``manifest.json``) or holds several (each subfolder with a
manifest). Every problem is listed:

* the manifest reads (JSON), has the sweep format and a spec that parses;
* every cell the spec declares has exactly one record, named ``<cell id>.json`` under
  ``cells/<env>/``; no record is of a cell outside the spec, none is duplicated (two files
  of one cell, whatever their names), and **no cell is in two sweeps** of the folder (same cell
  id and settings hash: the leaderboard would count it as two seeds);
* every record follows the schema and agrees with itself
  (:func:`~basis_bench.harness.records.check_record`: the JSON Schema of
  ``docs/record-schema.json``, then every summary recomputed from the per-episode returns the
  record stores), has settings equal to the spec's and status ``ok`` (a ``failed`` cell is
  incomplete);
* the reference rows a record carries are those of the sweep's stored reference (whose coverage
  file has the sha256 the reference names);
* nothing under ``cells/`` is anything but a JSON record (no pickles, no other files).

**Warnings** (printed, not failures): records made with other package versions than the
installed ones (their numbers may differ from a rerun here), records without the agent's code
version (made before it was recorded), records of a registered agent whose config is not the
one it runs with today (:func:`~basis_bench.harness.agents.todays_config`: a default changed
since; a rerun of the sweep redoes them).

With ``recompute``, cells are rerun and compared (:mod:`basis_bench.harness.recompute`).
Files are read as JSON (and the references' arrays with ``allow_pickle=False``) only: no pickle
and no agent code runs, except the agents a recompute reruns (the config warning reads the
registered agents' config classes, which are the package's own).
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from basis_bench.harness.agents import configs_changed
from basis_bench.harness.consistency import close
from basis_bench.harness.recompute import Candidate
from basis_bench.harness.records import (
    CELLS_DIR,
    MANIFEST_FORMAT,
    RecordError,
    read_json,
    read_record,
    settings_sha256,
)
from basis_bench.harness.spec import Cell, SweepSpec
from basis_bench.provenance import package_versions

__all__ = ["FolderCheck", "check_folder", "find_sweeps", "validate_folder", "validate_sweep"]


def find_sweeps(folder: str | Path) -> list[Path]:
    folder = Path(folder)
    if (folder / "manifest.json").is_file():
        return [folder]
    return sorted(p.parent for p in folder.rglob("manifest.json"))


@dataclass
class SweepCheck:
    """One sweep's problems, its valid records (as recompute candidates) and every record that
    read (``{(cell id, settings sha256): path}``, for duplicates across sweeps)."""

    problems: list[str] = field(default_factory=list)
    valid: list[Candidate] = field(default_factory=list)
    read: dict[tuple[str, str], Path] = field(default_factory=dict)


@dataclass
class FolderCheck:
    """Every sweep's :class:`SweepCheck` and the folder's warnings."""

    sweeps: dict[Path, SweepCheck]
    warnings: list[str]

    @property
    def candidates(self) -> list[Candidate]:
        return [c for check in self.sweeps.values() for c in check.valid]


def _check_sweep(sweep_dir: Path) -> SweepCheck:
    check = SweepCheck()
    problems = check.problems
    try:
        manifest = read_json(sweep_dir / "manifest.json")
    except RecordError as error:
        problems.append(str(error))
        return check
    if manifest.get("format") != MANIFEST_FORMAT:
        problems.append(
            f"{sweep_dir}/manifest.json: format {manifest.get('format')!r}, "
            f"expected {MANIFEST_FORMAT!r}"
        )
        return check
    try:
        spec = SweepSpec.from_dict(manifest["spec"])
        spec.check()
    except Exception as error:
        problems.append(f"{sweep_dir}/manifest.json: its spec is invalid ({error})")
        return check
    cells = {c.cell_id: c for c in spec.cells()}
    if sorted(manifest.get("cells", [])) != sorted(cells):
        problems.append(f"{sweep_dir}/manifest.json: its cell list does not match its spec")
    seen: dict[str, list[Path]] = defaultdict(list)
    cells_dir = sweep_dir / CELLS_DIR
    for path in (
        sorted(p for p in cells_dir.rglob("*") if p.is_file()) if cells_dir.is_dir() else []
    ):
        where = str(path)
        if path.suffix != ".json" or path.name.startswith("."):
            problems.append(f"{where}: not a JSON record (only <cell id>.json files belong here)")
            continue
        try:
            record = read_record(path)
        except RecordError as error:
            problems.append(str(error))
            continue
        cell_id = record["cell_id"]
        seen[cell_id].append(path)
        check.read[(cell_id, record["settings_sha256"])] = path
        if cell_id not in cells:
            problems.append(f"{where}: cell {cell_id} is not in the sweep's spec")
            continue
        cell: Cell = cells[cell_id]
        if path.name != f"{cell_id}.json" or path.parent.name != cell.env_id:
            problems.append(f"{where}: should be {CELLS_DIR}/{cell.env_id}/{cell_id}.json")
        if record["settings_sha256"] != settings_sha256(cell, spec.cell_settings(cell)):
            problems.append(f"{where}: its settings differ from the manifest's spec")
            continue
        if record["status"] != "ok":
            problems.append(
                f"{where}: the cell failed ({record['error']['type']}: "
                f"{record['error']['message'][:200]})"
            )
            continue
        check.valid.append(Candidate(sweep_dir, spec, cell, record))
    for cell_id, paths in sorted(seen.items()):
        if len(paths) > 1:
            problems.append(
                f"cell {cell_id} has {len(paths)} records: " + ", ".join(map(str, paths))
            )
    missing = sorted(set(cells) - set(seen))
    if missing:
        shown = ", ".join(missing[:10]) + (
            f" and {len(missing) - 10} more" if len(missing) > 10 else ""
        )
        problems.append(
            f"{sweep_dir}: {len(missing)} of {len(cells)} cells have no record: {shown}"
        )
    problems += _reference_problems(sweep_dir, check.valid)
    return check


def _reference_problems(sweep_dir: Path, valid: list[Candidate]) -> list[str]:
    """Records whose reference rows are not those of the sweep's stored reference."""
    from basis_bench.harness.data import load_reference

    problems, stored = [], {}
    for candidate in valid:
        cell = candidate.cell
        key = (cell.env_id, cell.task, cell.seed)
        if key not in stored:
            try:
                stored[key] = load_reference(sweep_dir, *key).summary()
            except Exception as error:  # missing, unreadable, or a coverage file changed
                stored[key] = f"its reference cannot be read ({error})"
        reference = stored[key]
        if isinstance(reference, str):
            problems.append(f"{cell.cell_id}: {reference}")
        elif not close(candidate.record["reference"], reference):
            differ = sorted(
                k
                for k in reference
                if not close(candidate.record["reference"].get(k), reference[k])
            )
            problems.append(
                f"{cell.cell_id}: its reference rows ({', '.join(differ)}) are not those of the "
                f"sweep's reference of {cell.env_id} {cell.task} seed {cell.seed}"
            )
    return problems


def _duplicates_across(sweeps: dict[Path, SweepCheck]) -> None:
    """Add a problem to each sweep that shares a cell (id and settings) with another."""
    where: dict[tuple[str, str], list[Path]] = defaultdict(list)
    for sweep, check in sweeps.items():
        for key in check.read:
            where[key].append(sweep)
    for (cell_id, digest), folders in sorted(where.items()):
        for sweep in folders if len(folders) > 1 else ():
            others = ", ".join(str(s) for s in folders if s != sweep)
            sweeps[sweep].problems.append(
                f"cell {cell_id} (settings {digest[:12]}) is also in {others}: the "
                "leaderboard would count it twice; keep one copy"
            )


def _warnings(candidates: list[Candidate]) -> list[str]:
    """Other package versions than the installed ones; records without an agent code version."""
    installed = package_versions()
    other: Counter = Counter()
    no_code = 0
    for candidate in candidates:
        provenance = candidate.record["provenance"]
        for package, version in provenance["package_versions"].items():
            if package in installed and version != installed[package]:
                other[(package, version)] += 1
        no_code += provenance.get("agent_code") is None
    lines = [
        f"{n} record(s) were made with {package} {version or '(not installed)'}; installed here: "
        f"{installed[package] or '(not installed)'} (a rerun here may give other numbers)"
        for (package, version), n in sorted(other.items(), key=lambda x: (x[0][0], str(x[0][1])))
    ]
    if no_code:
        lines.append(
            f"{no_code} record(s) carry no agent code version (provenance.agent_code: made "
            "before basis-bench recorded it); rerun them to record it"
        )
    return lines + _config_warnings(candidates)


def _config_warnings(candidates: list[Candidate]) -> list[str]:
    """Per sweep, agent and env: records whose agent config is not today's."""
    by_sweep: dict = defaultdict(list)
    for candidate in candidates:
        by_sweep[candidate.sweep_dir].append(candidate.record)
    return [
        f"{sweep}: {n} record(s) of {agent} on {env_id} were made at another config than "
        f"today's ({_listed(fields)}: a default changed since); a rerun of the sweep redoes them"
        for sweep, records in sorted(by_sweep.items())
        for (agent, env_id), (n, fields) in configs_changed(records).items()
    ]


def _listed(fields: list[str]) -> str:
    return ", ".join(fields) + (" differs" if len(fields) == 1 else " differ")


def check_folder(folder: str | Path) -> FolderCheck:
    """Every sweep under ``folder`` checked (see the module docstring), with the warnings."""
    sweeps = {sweep: _check_sweep(sweep) for sweep in find_sweeps(folder)}
    _duplicates_across(sweeps)
    candidates = [c for check in sweeps.values() for c in check.valid]
    return FolderCheck(sweeps, _warnings(candidates))


def validate_sweep(sweep_dir: Path) -> tuple[list[str], int]:
    """``(problems, number of valid records)`` of one sweep folder."""
    check = _check_sweep(Path(sweep_dir))
    return check.problems, len(check.valid)


def validate_folder(folder: str | Path) -> dict[Path, tuple[list[str], int]]:
    """``{sweep: (problems, number of valid records)}`` of every sweep under ``folder`` (``{}``
    when there is none); :func:`check_folder` has the warnings too."""
    return {s: (c.problems, len(c.valid)) for s, c in check_folder(folder).sweeps.items()}
