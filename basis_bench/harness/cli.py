"""The ``basis-bench run | leaderboard | validate`` commands, for :mod:`basis_bench.cli`::

    basis-bench run --profile quick                      # the README's main job
    basis-bench run --agents basis,iq-learn --envs BasisHighway-v0 --seeds 10 --demos 100,1000
    basis-bench run --agent examples.my_agent:MyAgent --profile smoke
    basis-bench run ... --backend ray [--address ADDR]
    basis-bench run --profile paper --plan               # cells, cache, projected hours
    basis-bench run ... --calibrate                      # measure the plan's unit costs here
    basis-bench run --profile paper --time-limit 2h30m   # one sitting; the same command resumes
    basis-bench leaderboard [--results leaderboard/results] [--out leaderboard]
    basis-bench validate results/ [--recompute [K]] [--recompute-seed N]

Wire them in with ``add_harness_commands(commands)`` on the main parser's subparsers; each sets
``run(args, console) -> int``. Exit codes: 0 done; 1 cells failed / problems found / a write
failed; 2 bad input (nothing ran); 3 stopped at ``--time-limit`` with cells left (none failed;
the same command resumes); 130 interrupted (SIGINT or SIGTERM).

``--time-limit`` (``90s``, ``150m``, ``2h``, ``2h30m``) counts from the start of the run: no cell
starts once the time left is less than its projected duration, and cells still running at the
limit are dropped (no record); see :mod:`basis_bench.harness.sweep`. ``--plan`` prints the
plan of :mod:`basis_bench.harness.costs` and writes nothing; ``--calibrate`` measures its unit
costs on this machine into ``<results>/costs.json`` (a few tiny cells per agent and env).
"""

from __future__ import annotations

import argparse
import os
import re
import time
from pathlib import Path

from rich.console import Console
from rich.markup import escape

from basis_bench.arguments import folder_problem, non_negative_int, positive_int

__all__ = ["add_harness_commands", "build_spec", "cmd_leaderboard", "cmd_run", "cmd_validate"]

DEFAULT_RESULTS = Path("results")
EXIT_TIME_LIMIT = 3
"""``run`` stopped at ``--time-limit`` with cells left."""
LEADERBOARD_DIR = Path("leaderboard")
WORKERS_PER_CORE = 4
"""``--workers`` is at most this many processes per core of the machine (local runs)."""


ALL_CELLS = 0
"""``--recompute`` without K: every cell."""


def _cell_count(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(
            f"expected a number of cells >= 1, got {text!r} (give the folder before --recompute)"
        )
    return int(text)


def add_harness_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``run``, ``leaderboard`` and ``validate`` to the main parser's subcommands."""
    from basis_bench.harness.profiles import PROFILES, budget_text

    run = commands.add_parser(
        "run",
        help="run an evaluation sweep (resumable)",
        epilog=budget_text(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    run.add_argument(
        "--profile",
        help=f"a sweep profile: {', '.join(PROFILES)} (default: quick without --agents/--agent; "
        "budgets below)",
    )
    run.add_argument("--agents", help="comma-separated agent names (replaces the profile's)")
    run.add_argument(
        "--agent",
        action="append",
        default=[],
        help="an agent as 'package.module:Class' or 'path/file.py:Class' (repeatable)",
    )
    run.add_argument("--envs", help="comma-separated env ids (replaces the profile's)")
    run.add_argument(
        "--task",
        choices=("test", "val"),
        help="the demonstrated task: test (scores agents) or val (where settings are chosen); "
        "default: the profile's, else test",
    )
    run.add_argument("--seeds", help="N (seeds 0..N-1) or a comma-separated list such as 0,3,7")
    run.add_argument("--demos", help="comma-separated demonstration counts (transitions)")
    run.add_argument(
        "--pretrain-steps", type=non_negative_int, help="pre-training env steps, every env"
    )
    run.add_argument("--irl-steps", type=positive_int, help="IRL gradient steps, every env")
    run.add_argument("--eval-episodes", type=positive_int, help="evaluation episodes per cell")
    run.add_argument(
        "--heldout-episodes", type=positive_int, help="held-out expert episodes per seed"
    )
    run.add_argument("--no-epic", action="store_true", help="skip the EPIC distance")
    run.add_argument(
        "--eval-lockstep",
        action="store_true",
        help="step an agent's evaluation episodes together (one batched action choice per step; "
        "a setting: records made without it are other settings)",
    )
    run.add_argument(
        "--coverage-episodes",
        type=positive_int,
        help="episodes of each coverage source, the reward scores' transitions (profile's)",
    )
    run.add_argument(
        "--results",
        type=Path,
        default=DEFAULT_RESULTS,
        help="results root (default results/); the sweep goes to <results>/<sweep name>",
    )
    run.add_argument("--name", help="the sweep's folder name (default: profile or settings hash)")
    run.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="parallel processes, or a local Ray instance's CPUs (default 1)",
    )
    run.add_argument(
        "--backend",
        default="local",
        choices=("local", "ray"),
        help="local (this process or a pool of --workers) or ray (needs 'pip install ray')",
    )
    run.add_argument(
        "--address",
        help="with --backend ray: a running cluster's head, HOST:PORT or auto (default "
        "$RAY_ADDRESS; none: start a local instance)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress display")
    run.add_argument(
        "--time-limit",
        help="stop cleanly before this much time (90s, 150m, 2h, 2h30m); rerun to resume",
    )
    run.add_argument(
        "--plan",
        action="store_true",
        help="print the cells, what is cached and the projected hours per phase; run nothing",
    )
    run.add_argument(
        "--calibrate",
        action="store_true",
        help="measure the plan's unit costs on this machine into <results>/costs.json",
    )
    run.add_argument(
        "--leaderboard",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="print the leaderboard at the end (default: as the profile says)",
    )
    run.set_defaults(run=cmd_run)

    board = commands.add_parser("leaderboard", help="tables, README, CSV and plots of results")
    board.add_argument(
        "--results",
        type=Path,
        default=LEADERBOARD_DIR / "results",
        help="folder of result records (default leaderboard/results)",
    )
    board.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where README.md, leaderboard.csv and plots/ go (default: leaderboard/ for the "
        "default results, else <results>/leaderboard; --task val: <results>/leaderboard-val)",
    )
    board.add_argument(
        "--task",
        choices=("test", "val"),
        default="test",
        help="whose records: test (the leaderboard) or val (where settings are chosen)",
    )
    board.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    board.add_argument("--no-files", action="store_true", help="only print the table")
    board.set_defaults(run=cmd_leaderboard)

    validate = commands.add_parser(
        "validate",
        help="check a results folder before submitting it",
        description="Check a results folder: the record schema, each record's internal "
        "consistency, completeness, duplicates; with --recompute, rerun cells and compare.",
    )
    validate.add_argument("folder", type=Path, help="a sweep folder, or a folder of sweeps")
    validate.add_argument(
        "--recompute",
        nargs="?",
        type=_cell_count,
        const=ALL_CELLS,
        default=None,
        metavar="K",
        help="rerun K randomly chosen ok cells from scratch (every cell without K) and compare "
        "every metric with its record; runs the agents' code",
    )
    validate.add_argument(
        "--recompute-seed",
        type=non_negative_int,
        metavar="N",
        help="the seed that chooses the cells to rerun (default: a fresh one, printed)",
    )
    validate.add_argument("--quiet", action="store_true", help="no progress display")
    validate.set_defaults(run=cmd_validate)


def _seeds(text: str) -> tuple[int, ...]:
    from basis_bench.harness.spec import SweepError, parse_list

    try:
        values = parse_list(text, int)
    except ValueError as error:
        raise SweepError(f"--seeds {text!r}: expected N or a list of integers") from error
    if len(values) == 1 and "," not in text:
        if values[0] < 1:
            raise SweepError(f"--seeds {text}: give at least one seed")
        return tuple(range(values[0]))
    return values


def _reference_options(profile, args) -> dict:
    """The coverage, copy-the-prior and reward-score settings of a profile (the spec's defaults
    without one), ``--coverage-episodes`` applied."""
    from basis_bench.harness.spec import SweepSpec

    fields = (
        "coverage_episodes",
        "coverage_sources",
        "prior_tasks",
        "epic_transitions",
        "reference_reoptimise",
    )
    source = profile if profile is not None else SweepSpec((), (), (), ())
    options = {name: getattr(source, name) for name in fields}
    if args is not None and args.coverage_episodes:
        options["coverage_episodes"] = args.coverage_episodes
    return options


def _given(value, default):
    """An option's value, or ``default`` where it was not given (0 is a value)."""
    return default if value is None else value


def check_run_args(args: argparse.Namespace) -> None:
    """Refuse ``run`` options that no sweep could use, each by name (``SweepError``): an empty
    ``--agents``, ``--envs`` or ``--demos``, too many ``--workers``, a ``--name`` that leaves
    ``--results``, a ``--results`` that is not a folder one can write to."""
    from basis_bench.agents.registry import available_agents
    from basis_bench.harness.spec import SweepError, parse_list

    if args.agents is not None and not parse_list(args.agents):
        raise SweepError(
            f"--agents {args.agents!r}: give at least one agent name; valid: "
            + ", ".join(available_agents())
        )
    if args.envs is not None and not parse_list(args.envs):
        from basis_bench.envs import env_ids

        raise SweepError(
            f"--envs {args.envs!r}: give at least one env id; valid: " + ", ".join(env_ids())
        )
    if args.demos is not None and not parse_list(args.demos):
        raise SweepError(f"--demos {args.demos!r}: give at least one demonstration count")
    if args.address is not None and args.backend != "ray":
        raise SweepError(f"--address {args.address}: give it with --backend ray (a Ray cluster)")
    cores = os.cpu_count() or 1
    if args.backend == "local" and args.workers > WORKERS_PER_CORE * cores:
        raise SweepError(
            f"--workers {args.workers}: at most {WORKERS_PER_CORE * cores} "
            f"({WORKERS_PER_CORE} per core, {cores} cores here)"
        )
    name = args.name
    if name is not None and (
        not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name
    ):
        raise SweepError(
            f"--name {name!r}: give a folder name inside --results (no '/', not '.' or '..')"
        )
    problem = folder_problem(args.results)
    if problem:
        raise SweepError(f"--results {args.results}: {problem}; give a folder you can write to")


def build_spec(args: argparse.Namespace):
    """The :class:`SweepSpec` of a ``run`` command line, its skipped agents and whether the
    profile prints the leaderboard (raises ``SweepError``/``AgentError`` for bad input)."""
    from basis_bench.agents.protocol import Budgets
    from basis_bench.harness.agents import expand_agents
    from basis_bench.harness.profiles import get_profile
    from basis_bench.harness.spec import SweepError, SweepSpec, parse_list

    explicit_agents = list(parse_list(args.agents or [])) + list(args.agent)
    profile_name = args.profile or (None if explicit_agents else "quick")
    profile = get_profile(profile_name) if profile_name else None
    if explicit_agents:
        agents, skipped = expand_agents(explicit_agents, optional=False)
    elif profile is not None:
        agents, skipped = expand_agents(profile.agents, optional=True)
    else:  # pragma: no cover - profile_name defaults to quick
        raise SweepError("give --profile or --agents")
    if not agents:
        raise SweepError("no agent to run: none of the profile's agents is registered")
    try:
        envs = parse_list(args.envs) if args.envs else (profile.envs if profile else None)
        demos = parse_list(args.demos, int) if args.demos else (profile.demos if profile else None)
    except ValueError as error:
        raise SweepError(f"--demos: expected integers ({error})") from error
    seeds = _seeds(args.seeds) if args.seeds else (profile.seeds if profile else (0, 1, 2))
    if envs is None:
        raise SweepError("give --envs (or a --profile)")
    if demos is None:
        raise SweepError("give --demos (or a --profile)")
    from basis_bench.envs import env_card, env_ids

    budgets = {}
    for env_id in envs:
        if env_id not in env_ids():
            continue  # an unknown env: the spec's check says so
        base = profile.budgets_for(env_id) if profile else env_card(env_id).budgets_for("paper")
        budgets[env_id] = Budgets(
            pretrain_env_steps=base.pretrain_env_steps
            if args.pretrain_steps is None
            else args.pretrain_steps,
            irl_env_steps=base.irl_env_steps,
            irl_gradient_steps=base.irl_gradient_steps
            if args.irl_steps is None
            else args.irl_steps,
            irl_early_stopping=base.irl_early_stopping,
        )
    spec = SweepSpec(
        agents=tuple(agents),
        envs=tuple(envs),
        demos=tuple(demos),
        seeds=tuple(seeds),
        budgets=budgets,
        eval_episodes=_given(args.eval_episodes, profile.eval_episodes if profile else 10),
        heldout_episodes=_given(args.heldout_episodes, profile.heldout_episodes if profile else 4),
        epic=False if args.no_epic else (profile.epic if profile else True),
        profile=profile_name,
        agent_configs=dict(profile.agent_configs) if profile else {},
        task=args.task or (profile.task if profile else "test"),
        eval_lockstep=args.eval_lockstep or (profile.eval_lockstep if profile else False),
        **_reference_options(profile, args),
    )
    spec.check()
    default = None
    if profile is not None:
        default = SweepSpec(
            agents=tuple(agents) if not explicit_agents else (),
            envs=profile.envs,
            demos=profile.demos,
            seeds=profile.seeds,
            budgets={e: profile.budgets_for(e) for e in profile.envs},
            eval_episodes=profile.eval_episodes,
            heldout_episodes=profile.heldout_episodes,
            epic=profile.epic,
            profile=profile_name,
            agent_configs=dict(profile.agent_configs),
            task=profile.task,
            eval_lockstep=profile.eval_lockstep,
            **_reference_options(profile, None),
        )
    show = (
        args.leaderboard
        if args.leaderboard is not None
        else bool(profile and profile.print_leaderboard)
    )
    return spec, skipped, default, show


def cmd_run(args: argparse.Namespace, console: Console) -> int:
    """Check the sweep, then run the cells without a valid record."""
    import torch

    from basis_bench.agents.registry import AgentError
    from basis_bench.harness.costs import plan_cells, project_cells
    from basis_bench.harness.leaderboard import load_results, render_board
    from basis_bench.harness.spec import SweepError
    from basis_bench.harness.sweep import run_sweep, sweep_name

    torch.set_num_threads(1)
    start = time.perf_counter()
    try:
        check_run_args(args)
        if args.agent:
            console.print(
                f"[yellow]note:[/yellow] --agent imports and runs {escape(', '.join(args.agent))} "
                "as Python code with your permissions: run only code you trust"
            )
        spec, skipped, default, show = build_spec(args)
        name = args.name or sweep_name(spec, default)
        sweep_dir = args.results / name
        if skipped:
            console.print(
                f"[yellow]note:[/yellow] not registered, skipped: {escape(', '.join(skipped))}"
            )
        cells = spec.cells()
        limit = None if args.time_limit is None else parse_duration(args.time_limit)
        console.print(
            f"sweep [bold]{escape(name)}[/bold]: {len(spec.agents)} agents x {len(spec.envs)} envs "
            f"x {len(spec.demos)} demo counts x {len(spec.seeds)} seeds = {len(cells)} cells "
            f"-> {escape(str(sweep_dir))}"
        )
        if args.plan or args.calibrate:
            return _plan_or_calibrate(args, spec, sweep_dir, console)
        result = run_sweep(
            spec,
            sweep_dir,
            root=args.results,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            console=console,
            progress=not args.quiet,
            time_limit_s=None if limit is None else limit - (time.perf_counter() - start),
            project=project_cells,
            planner=plan_cells,
        )
    except (SweepError, AgentError) as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True)
        return getattr(error, "exit_code", 2)  # 1: stopped midway (a write failed)
    except KeyboardInterrupt as stop:  # SIGINT or SIGTERM (see harness.sweep)
        console.print(f"[yellow]interrupted:[/yellow] {escape(str(stop) or 'stopped')}")
        return 130
    wall = time.perf_counter() - start
    console.print(
        f"done: {result.ran} cells run, {result.skipped} already done, "
        f"{len(result.failed)} failed; wall time {wall:.1f} s"
    )
    for cell_id in result.failed:
        reason = result.reasons.get(cell_id, "see its record's error")
        console.print(f"[red]failed:[/red] {escape(cell_id)}: {escape(reason)}")
    _print_plateaus(spec, console)
    if result.timed_out:
        _print_left(result, args.time_limit, sweep_dir, console)
        return 1 if result.failed else EXIT_TIME_LIMIT
    if show:
        from basis_bench.harness.paper_board import write_board

        records, _ = load_results(sweep_dir, task=spec.task)
        render_board(records, console, title=f"leaderboard ({name})")
        written = write_board(records, sweep_dir / "leaderboard")
        console.print(f"leaderboard files: {escape(str(written[0].parent))}")
    return 1 if result.failed else 0


def parse_duration(text: str) -> float:
    """Seconds of ``90s``, ``150m``, ``2h`` or ``2h30m`` (``SweepError`` naming
    ``--time-limit`` otherwise)."""
    from basis_bench.harness.spec import SweepError

    found = re.fullmatch(r"(?:(\d+)h)?(?:(\d+)m)?(?:(\d+)s)?", text.strip())
    seconds = 0
    if found and text.strip():
        hours, minutes, secs = (int(g or 0) for g in found.groups())
        seconds = 3600 * hours + 60 * minutes + secs
    if seconds <= 0:
        raise SweepError(
            f"--time-limit {text!r}: expected a positive duration such as 90s, 150m, 2h or 2h30m"
        )
    return float(seconds)


def _print_left(result, limit: str, sweep_dir: Path, console: Console) -> None:
    from collections import Counter

    from basis_bench.harness.sweep import resume_command

    have = result.total - len(result.left) - len(result.failed)
    console.print(
        f"[yellow]stopped at the time limit ({escape(limit)}):[/yellow] {have} of "
        f"{result.total} cells have records, {len(result.left)} left (a cell starts only when "
        "its projected duration fits in the time left; cells running at the limit are dropped)"
    )
    by_pair = Counter(tuple(c.split("--")[:2]) for c in result.left)
    for (agent, env), n in sorted(by_pair.items()):
        console.print(f"  left: {escape(agent)} on {escape(env)}: {n} cell(s)")
    command = resume_command(sweep_dir)
    console.print(
        f"resume with: {escape(command)}"
        if command
        else f"resume: rerun the same sweep into {escape(str(sweep_dir))}"
    )


def _plan_or_calibrate(args, spec, sweep_dir: Path, console: Console) -> int:
    """``--calibrate`` (measure the unit costs, then plan) and ``--plan`` (print, write nothing)."""
    from basis_bench.harness.costs import (
        calibrate,
        check_against_records,
        load_costs,
        plan,
        print_plan,
    )
    from basis_bench.harness.evaluate import Paths
    from basis_bench.harness.sweep import check_sweep, plan_sweep

    check_sweep(spec)
    if args.calibrate:
        path = calibrate(spec, args.results, console)
        console.print(f"unit costs written to {escape(str(path))}")
    costs = load_costs(args.results)
    paths = Paths(sweep_dir, args.results)
    to_do = [cell for cell, _ in plan_sweep(spec, sweep_dir, check=False)[0]]
    planned = plan(spec, paths, costs, args.workers, to_do=to_do)
    print_plan(planned, spec, costs, console, check_against_records(spec, paths, costs))
    return 0


def _print_plateaus(spec, console: Console) -> None:
    """Where the pre-training budget stands on the committed learning curves
    (``basis-bench curves``), for the envs that have one."""
    from basis_bench.harness.curves import CURVES_DIR, plateau_summary

    for env_id in spec.envs:
        steps = spec.budgets_for(env_id).pretrain_env_steps
        line = plateau_summary(env_id, steps, CURVES_DIR, agents=spec.agents)
        if line is not None:
            console.print(f"pre-training: {escape(line)}")


def cmd_leaderboard(args: argparse.Namespace, console: Console) -> int:
    """Render the leaderboard of a results folder (table, README.md, CSV, plots)."""
    from basis_bench.harness.leaderboard import grouping_warnings, load_results, render_board
    from basis_bench.harness.paper_board import write_board

    if not args.results.is_dir():
        console.print(f"[red]error:[/red] no results folder {escape(str(args.results))}")
        return 2
    out = args.out
    if out is None and args.task != "test":  # never over the committed test board
        out = args.results / f"leaderboard-{args.task}"
    if out is None:
        default = LEADERBOARD_DIR / "results"
        out = (
            LEADERBOARD_DIR
            if args.results.resolve() == default.resolve()
            else (args.results / "leaderboard")
        )
    problem = None if args.no_files else folder_problem(out)
    if problem:
        flag = "--out" if args.out is not None else "the leaderboard folder"
        console.print(
            f"[red]error:[/red] {flag} {escape(str(out))}: {escape(problem)}; give a folder you "
            "can write to (or --no-files)",
            soft_wrap=True,
        )
        return 2
    records, problems = load_results(args.results, task=args.task)
    for problem in problems:
        console.print(f"[yellow]skipped:[/yellow] {escape(problem)}")
    if not records:
        console.print(f"[red]error:[/red] no result records under {escape(str(args.results))}")
        return 2
    for line in grouping_warnings(records):
        console.print(f"[yellow]warning:[/yellow] {escape(line)}")
    render_board(records, console)
    if not args.no_files:
        written = write_board(records, out, plots=not args.no_plots)
        console.print("wrote " + ", ".join(escape(str(p)) for p in written))
    return 0


def cmd_validate(args: argparse.Namespace, console: Console) -> int:
    """List every problem of a results folder and its warnings; with ``--recompute``, rerun
    cells and compare. Exit 0 only when it is complete and valid (warnings allowed)."""
    from basis_bench.harness.recompute import recompute
    from basis_bench.harness.validate import check_folder

    if not args.folder.is_dir():
        console.print(f"[red]error:[/red] no folder {escape(str(args.folder))}")
        return 2
    if args.recompute_seed is not None and args.recompute is None:
        console.print("[red]error:[/red] --recompute-seed: give --recompute too")
        return 2
    checked = check_folder(args.folder)
    if not checked.sweeps:
        console.print(
            f"[red]error:[/red] no sweep (manifest.json) under {escape(str(args.folder))}"
        )
        return 2
    bad = 0
    for sweep, check in checked.sweeps.items():
        if check.problems:
            bad += 1
            count = len(check.problems)
            console.print(f"[red]invalid[/red] {escape(str(sweep))}: {count} problem(s)")
            for problem in check.problems:
                console.print(f"  - {escape(problem)}")
        else:
            console.print(f"[green]valid[/green] {escape(str(sweep))}: {len(check.valid)} records")
    for warning in checked.warnings:
        console.print(f"[yellow]warning:[/yellow] {escape(warning)}")
    if args.recompute is not None:
        count = None if args.recompute == ALL_CELLS else args.recompute
        result = recompute(
            checked.candidates,
            count,
            args.recompute_seed,
            console=console,
            progress=not args.quiet,
        )
        total, done = len(checked.candidates), result.checked
        named = f": {', '.join(done)}" if 0 < len(done) <= 10 else ""
        console.print(
            f"recomputed {len(done)} of {total} valid cells "
            f"(chosen with --recompute-seed {result.seed}){escape(named)}"
        )
        for problem in result.problems:
            console.print(f"  [red]differs[/red] {escape(problem)}")
        if result.problems:
            bad += 1
        elif result.checked:
            console.print("[green]every recomputed cell matches its record[/green]")
    return 1 if bad else 0
