"""``basis-bench curves``: pre-training learning curves, the measurements behind the budgets.

    basis-bench curves --env BasisFruit-v1 --agents basis,basis-no-sf --steps 100000 --seeds 0,1

runs each agent's pre-training (``MultiTaskPretraining``, BASIS's Algorithm 1 and the
``basis-no-sf`` ablation's) and, every ``--every`` env steps, plays each pre-training task's
greedy policy (``argmax_a Q_k(s, a)``) for ``--episodes`` episodes of the run seed's evaluation
stream. It writes ``<out>/<env>.json`` (every curve, the experts' returns on the same episodes,
the plateau of each agent; ``<out>/<env>.partial.json`` holds the run in progress, after each
evaluation) and ``<out>/<env>.png`` (the mean over seeds and tasks, each task's
mean over seeds as a faint line, the experts' mean as a dashed line). ``--set NAME=VALUE``
overrides a field of the agents' config (each run records its config, and the overrides as
``config_overrides``): how a setting is measured before it goes on an env card.

``basis-bench curves --phase irl --task val --agents bc,iql --demos 1000,10000 --steps 1000``
is the measurement behind the IRL early-stopping rule: each agent fits the ``val`` task's
demonstrations to ``--steps`` gradient steps with its held-out loss evaluated every ``--every``
steps and never stopping; then every rule of a grid (:data:`RULE_GRID`) is replayed on those
held-out curves (:func:`replay_rule`: where it would have stopped, which step it would have
kept) and printed with the steps it saves and the held-out loss it gives up. It refuses the
test task: settings are chosen on ``val``. ``<out>/<env>-irl-<task>.json`` keeps the curves.

**The plateau** of an agent is the mean of its seed-and-task-mean curve over the last quarter of
the checkpoints (at least two); the curve "reaches" a fraction of it at the first checkpoint where
its running mean over :data:`SMOOTHING` checkpoints is at or above that fraction.
:func:`plateau_fraction` reads a curve file back for a smaller budget (the quick profile's).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from basis_bench.io import atomic_write_json
from basis_bench.progress import progress_bar

__all__ = [
    "add_curves_command",
    "greedy_returns",
    "irl_curve",
    "plateau",
    "plateau_fraction",
    "plateau_summary",
    "replay_rule",
    "run_curve",
]

CURVES_DIR = Path("leaderboard") / "curves"
CURVE_FORMAT = "basis-bench-curves/1"
PRETRAINING_AGENTS = ("basis", "basis-no-sf")
SMOOTHING = 5
"""Checkpoints of the running mean through which a curve's fractions of its plateau are read
(greedy returns of 4 episodes per task swing a lot from one checkpoint to the next)."""
RULE_GRID = {
    "every": (5, 10, 25, 50, 100),
    "patience": (2, 3, 4, 6, 10, 20),
    "min_delta": (0.0, 0.001, 0.01),
}
"""The early-stopping rules ``--phase irl`` replays."""


# ---------------------------------------------------------------------- measuring
def _task_envs(env_id: str, tasks: list[str]):
    """One env per entry of ``tasks``, as one vector env with the one-hot task observation."""
    import gymnasium as gym

    from basis_bench.envs import env_card, load_entry_point

    entry_point = env_card(env_id).vector_entry_point
    if entry_point is not None:
        return load_entry_point(entry_point)(len(tasks), task=tasks, task_obs="onehot")
    fns = [
        (lambda t=t: gym.make(env_id, task=t, task_obs="onehot"))  # noqa: B023
        for t in tasks
    ]
    return gym.vector.SyncVectorEnv(fns)


def greedy_returns(env_id: str, act, num_tasks: int, episodes: int, seed: int) -> np.ndarray:
    """``(num_tasks, episodes)`` returns of ``act(obs batch, task indices) -> actions`` on the
    first ``episodes`` evaluation-stream episodes of ``seed``, for each pre-training task."""
    from basis_bench.rollouts import episode_seeds

    task_index = np.repeat(np.arange(num_tasks), episodes)
    env = _task_envs(env_id, [f"train/{k}" for k in task_index])
    try:
        obs, _ = env.reset(seed=episode_seeds("eval", seed, episodes) * num_tasks)
        returns = np.zeros(len(task_index))
        running = np.ones(len(task_index), dtype=bool)
        while running.any():
            obs, reward, terminated, truncated, _ = env.step(act(obs["observation"], task_index))
            returns += np.where(running, reward, 0.0)
            running &= ~(terminated | truncated)
    finally:
        env.close()
    return returns.reshape(num_tasks, episodes)


def _expert_returns(env_id: str, num_tasks: int, episodes: int, seed: int) -> list[float]:
    """Each pre-training task's expert's mean return on the same episodes."""
    from basis_bench.experts import load_expert
    from basis_bench.harness.data import rollouts

    out = []
    for k in range(num_tasks):
        expert = load_expert(env_id, f"train/{k}")
        # share_env: a driving expert searches ahead in the episode's simulator.
        played = rollouts(env_id, f"train/{k}", expert, seed, episodes, share_env=True)
        out.append(float(np.mean(played.returns)))
    return out


def run_curve(
    env_id: str,
    agent_name: str,
    steps: int,
    seed: int,
    every: int,
    episodes: int,
    on_checkpoint=None,
    config: dict | None = None,
):
    """One agent's pre-training on ``steps`` env steps, evaluated every ``every``: ``{"steps":
    [...], "returns": [[task 0 mean, ...], ...], "seconds", "config"}`` (the agent's config;
    ``config_overrides`` too where ``config`` overrode its env card's defaults).
    ``on_checkpoint(curve)``, if given, gets the curve so far after each evaluation."""
    import torch

    from basis_bench.agents import get_agent_class, make_pretraining_suite
    from basis_bench.agents.networks import observation_tensor

    agent = get_agent_class(agent_name)(env_id, seed, config)
    suite = make_pretraining_suite(env_id, steps, seed)
    curve = {"steps": [], "returns": []}
    codes = torch.eye(suite.num_tasks)

    def checkpoint(done: int, net) -> None:
        def act(obs, task_index):
            with torch.no_grad():
                features = net.trunk(observation_tensor(obs))
                return net.task_q(features, codes[task_index], task_index).argmax(1).numpy()

        returns = greedy_returns(env_id, act, suite.num_tasks, episodes, seed)
        curve["steps"].append(int(done))
        curve["returns"].append(returns.mean(1).tolist())
        if on_checkpoint is not None:
            on_checkpoint(curve)

    start = time.perf_counter()
    agent.pretrain(suite, on_checkpoint=checkpoint, checkpoint_every=every)
    curve["seconds"] = time.perf_counter() - start
    curve["config"] = agent.config.to_dict()
    if config:
        curve["config_overrides"] = dict(config)
    return curve


def irl_curve(
    env_id: str,
    agent_name: str,
    task: str,
    n_demos: int,
    seed: int,
    steps: int,
    every: int,
    pretrain_steps: int,
    root: Path,
) -> dict:
    """One agent's fit on ``n_demos`` demonstrations of ``task`` (run ``seed``, the harness's
    datasets, pre-training and split, cached under ``root``) to ``steps`` gradient steps, the
    held-out loss every ``every``: ``{"heldout_losses": [[step, loss], ...], "seconds",
    "env_steps_used"}``. Online agents get the paper profile's reward-free env steps per
    gradient step (the cards' one rule), times ``steps``."""
    from basis_bench.agents import (
        get_agent_class,
        make_irl_problem,
        make_pretraining_suite,
        pretrain_or_load,
    )
    from basis_bench.budgets import EarlyStopping
    from basis_bench.demos import load_demonstrations
    from basis_bench.envs import env_card
    from basis_bench.harness.data import ensure_dataset, expert_demonstration_source

    datasets = root / "datasets"
    agent = get_agent_class(agent_name)(env_id, seed)
    source = expert_demonstration_source(env_id, datasets)
    suite = make_pretraining_suite(env_id, pretrain_steps, seed, demonstration_source=source)
    pretrain_or_load(agent, suite, root / "cache")
    dataset = ensure_dataset(env_id, task, seed, n_demos, datasets)
    demos = load_demonstrations(dataset, root=datasets, env_id=env_id, transitions=n_demos)
    never = EarlyStopping(every=every, patience=steps + 1)
    paper = env_card(env_id).budgets_for("paper")
    problem = make_irl_problem(
        env_id,
        demos,
        env_steps=paper.irl_env_steps // paper.irl_gradient_steps * steps,
        gradient_steps=steps,
        early_stopping=never,
        seed=seed,
    )
    start = time.perf_counter()
    agent.fit(problem)
    return {
        "heldout_losses": problem.heldout_losses,
        "seconds": time.perf_counter() - start,
        "env_steps_used": problem.steps_used,
    }


def replay_rule(heldout_losses, rule, steps: int) -> tuple[int, int]:
    """``(steps made, step kept)`` of ``rule`` on a held-out curve measured every few steps
    (``rule.every`` a multiple of that), by the same :class:`~basis_bench.agents.training.
    FitLoop` that fit runs."""
    from basis_bench.agents.training import EarlyStopper, FitLoop

    losses = dict(map(tuple, heldout_losses))
    now = {"step": 0}
    stopper = EarlyStopper(rule, lambda: losses[now["step"]], [])
    loop = FitLoop(steps, lambda *a, **k: None, stopper)
    for step in loop:
        now["step"] = step + 1
    return loop.done, stopper.best_step


def _replay_grid(runs: dict, steps: int, measured_every: int) -> list[dict]:
    """Every rule of :data:`RULE_GRID` that evaluates at measured steps, on every curve: steps
    used (fraction of the cap) and the held-out loss given up (kept over lowest, minus 1), mean
    and worst over the curves."""
    import itertools

    from basis_bench.budgets import EarlyStopping

    rows = []
    grid = itertools.product(*RULE_GRID.values())
    for every, patience, min_delta in grid:
        if every % measured_every:
            continue
        rule = EarlyStopping(every=every, patience=patience, min_delta=min_delta)
        used, regret, evaluations = [], [], []
        for run in runs.values():
            losses = dict(map(tuple, run["heldout_losses"]))
            done, kept = replay_rule(run["heldout_losses"], rule, steps)
            low = min(losses.values())
            used.append(done / steps)
            regret.append((losses[kept] - low) / abs(low))
            evaluations.append(1 + -(-done // every))
        rows.append(
            {
                "every": every,
                "patience": patience,
                "min_delta": min_delta,
                "steps_fraction": float(np.mean(used)),
                "regret_mean": float(np.mean(regret)),
                "regret_max": float(np.max(regret)),
                "worst": list(runs)[int(np.argmax(regret))],
                "evaluations": float(np.mean(evaluations)),
            }
        )
    return rows


def _pareto(rows: list[dict]) -> list[dict]:
    """The rules no other beats on both steps used and mean loss given up, fewest steps first."""

    def beaten(r):
        return any(
            o["steps_fraction"] <= r["steps_fraction"]
            and o["regret_mean"] <= r["regret_mean"]
            and (o["steps_fraction"], o["regret_mean"]) != (r["steps_fraction"], r["regret_mean"])
            for o in rows
        )

    return sorted((r for r in rows if not beaten(r)), key=lambda r: r["steps_fraction"])


def _write_irl(args: argparse.Namespace, pretrain: int, runs: dict, rules: list) -> Path:
    data = {
        "format": CURVE_FORMAT,
        "phase": "irl",
        "env_id": args.env,
        "task": args.task,
        "steps": args.steps,
        "every": args.every,
        "pretrain_env_steps": pretrain,
        "runs": runs,
        "rules": rules,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{args.env}-irl-{args.task}.json"
    atomic_write_json(path, data)
    return path


def cmd_irl_curves(args: argparse.Namespace, console) -> int:
    """``--phase irl``: the held-out curves, then the rule grid replayed on them."""
    from rich.markup import escape
    from rich.table import Table

    from basis_bench.envs import env_card
    from basis_bench.harness.spec import parse_list

    if args.task != "val":
        console.print("[red]error:[/red] --phase irl chooses a setting: only --task val")
        return 2
    try:
        demos = parse_list(args.demos or "1000,10000", int)
        seeds = parse_list(args.seeds, int)
    except ValueError:
        demos = seeds = ()
    if not demos or min(demos) < 1 or not seeds or args.steps < 1 or args.every < 1:
        console.print(
            "[red]error:[/red] --demos positive integers; --seeds integers; --steps, --every "
            "positive"
        )
        return 2
    if not args.replay:  # every agent checked before the first fit
        from basis_bench.agents import AgentNotFoundError, get_agent_class

        try:
            for agent in parse_list(args.agents):
                get_agent_class(agent)
        except AgentNotFoundError as error:
            console.print(f"[red]error:[/red] --agents: {escape(str(error))}")
            return 2
    pretrain = args.pretrain_steps or env_card(args.env).budgets_for("paper").pretrain_env_steps
    runs = {}
    if args.replay:  # the curves of earlier runs, no new fit
        files = [json.loads(Path(f).read_text()) for f in parse_list(args.replay)]
        if any(
            (f.get("task"), f.get("every"), f.get("steps")) != ("val", args.every, args.steps)
            for f in files
        ):
            console.print(
                "[red]error:[/red] --replay: val curves of --steps steps, measured every --every"
            )
            return 2
        runs = {k: v for f in files for k, v in f["runs"].items()}
        pretrain = files[0]["pretrain_env_steps"]  # as measured (the files must agree)
        if any(f["pretrain_env_steps"] != pretrain for f in files):
            console.print("[red]error:[/red] --replay: curves of different pre-training budgets")
            return 2
    for agent in parse_list(args.agents) if not args.replay else ():
        for n in demos:
            for seed in seeds:
                key = f"{agent} n{n} s{seed}"
                with console.status(f"{escape(key)}: pre-training (or cached) and fitting"):
                    runs[key] = irl_curve(
                        args.env,
                        agent,
                        args.task,
                        n,
                        seed,
                        args.steps,
                        args.every,
                        pretrain,
                        args.results,
                    )
                losses = runs[key]["heldout_losses"]
                low = min(losses, key=lambda x: x[1])
                console.print(
                    f"{escape(key)}: held-out loss {losses[0][1]:.4g} at 0, lowest {low[1]:.4g} "
                    f"at step {low[0]}, {losses[-1][1]:.4g} at {losses[-1][0]} "
                    f"({runs[key]['seconds']:.0f} s)"
                )
                _write_irl(args, pretrain, runs, [])  # after every run: nothing lost
    rows = _replay_grid(runs, args.steps, args.every)
    path = _write_irl(args, pretrain, runs, rows)
    table = Table(
        title=f"early-stopping rules replayed on {len(runs)} held-out curves: the "
        f"{len(_pareto(rows))} of {len(rows)} that no other beats on steps and mean loss given up",
        caption="steps used: mean fraction of the cap; loss given up: the kept parameters' "
        "held-out loss over the curve's lowest, minus 1; evaluations: mean per fit",
    )
    columns = ("every", "patience", "min_delta", "steps used", "evaluations", "loss given up")
    for column in (*columns, "worst"):
        table.add_column(column, justify="right")
    for r in _pareto(rows):
        table.add_row(
            str(r["every"]),
            str(r["patience"]),
            f"{r['min_delta']:g}",
            f"{r['steps_fraction']:.0%}",
            f"{r['evaluations']:.0f}",
            f"mean {r['regret_mean']:.2%}, max {r['regret_max']:.2%}",
            escape(r["worst"]),
        )
    console.print(table)
    console.print(f"wrote {escape(str(path))}")
    return 0


# ---------------------------------------------------------------------- reading curves
def _mean_curve(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, mean over seeds and tasks)`` of one agent's runs (the shortest run's steps)."""
    n = min(len(r["steps"]) for r in runs)
    steps = np.asarray(runs[0]["steps"][:n])
    return steps, np.mean([np.mean(r["returns"][:n], axis=1) for r in runs], axis=0)


def smooth(values, width: int = SMOOTHING) -> np.ndarray:
    """The centred running mean over ``width`` checkpoints (fewer at the ends)."""
    values = np.asarray(values, dtype=float)
    kernel = np.ones(min(width, len(values)))
    return np.convolve(values, kernel, "same") / np.convolve(np.ones(len(values)), kernel, "same")


def plateau(steps, mean, fractions=(0.9, 0.95)) -> dict:
    """The plateau of a mean curve (the mean of its last quarter, at least 2 points) and the
    first step at which the smoothed curve (:func:`smooth`) reaches each fraction of it
    (``None``: never, or a plateau at or below 0, of which a fraction means nothing)."""
    mean = np.asarray(mean, dtype=float)
    level = float(mean[-max(2, len(mean) // 4) :].mean())
    reached, smoothed = {}, smooth(mean)
    for fraction in fractions:
        hits = np.flatnonzero(smoothed >= fraction * level) if level > 0 else []
        reached[f"{fraction:g}"] = int(steps[hits[0]]) if len(hits) else None
    return {"plateau": level, "reached": reached}


def plateau_fraction(path: str | Path, agent: str, env_steps: int) -> float | None:
    """The fraction of ``agent``'s plateau that its mean curve in the file at ``path`` reaches at
    ``env_steps`` (interpolated between checkpoints); ``None`` without that curve."""
    path = Path(path)
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    runs = data.get("runs", {}).get(agent)
    if not runs:
        return None
    steps, mean = _mean_curve(runs)
    level = data["plateaus"][agent]["plateau"]
    if level <= 0:
        return None
    return float(np.interp(env_steps, steps, smooth(mean)) / level)


def plateau_summary(
    env_id: str, env_steps: int, folder: Path = CURVES_DIR, agents=None
) -> str | None:
    """One line: the fraction of each agent's plateau (of ``agents``; default all) reached at
    ``env_steps`` pre-training env steps, from ``folder``'s curve of ``env_id`` (``None``: no
    curve there, or none of those agents)."""
    path = Path(folder) / f"{env_id}.json"
    if not path.is_file():
        return None
    curves = json.loads(path.read_text()).get("runs", {})
    parts = []
    for agent in (a for a in curves if agents is None or a in agents):
        fraction = plateau_fraction(path, agent, env_steps)
        if fraction is not None:
            parts.append(f"{agent} {fraction:.0%}")
    if not parts:
        return None
    return (
        f"{env_id}: {env_steps:,} pre-training env steps reach "
        + ", ".join(parts)
        + f" of the plateau ({path})"
    )


# ---------------------------------------------------------------------- writing
def plot_curves(data: dict, path: Path) -> None:
    """The PNG: per agent the mean over seeds and tasks, each task's seed mean faint, the
    experts' mean dashed."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    few = len(data["runs"]) <= 2  # each task's line only where it can still be read
    for i, (agent, runs) in enumerate(data["runs"].items()):
        color = f"C{i}"
        n = min(len(r["steps"]) for r in runs)
        steps = np.asarray(runs[0]["steps"][:n])
        per_task = np.mean([np.asarray(r["returns"][:n]) for r in runs], axis=0)  # (n, K)
        for k in range(per_task.shape[1] if few else 0):
            ax.plot(steps, per_task[:, k], color=color, alpha=0.25, lw=0.8)
        level = data["plateaus"][agent]["plateau"]
        ax.plot(steps, per_task.mean(1), color=color, lw=2, label=f"{agent} (plateau {level:.1f})")
    ax.axhline(
        np.mean(data["expert_returns"]), color="k", ls="--", lw=1, label="expert (task mean)"
    )
    ax.set_xlabel("pre-training env steps")
    ax.set_ylabel("greedy return on the pre-training tasks")
    seeds = ", ".join(map(str, data["seeds"]))
    faint = "; faint: each task" if few else ""
    ax.set_title(f"{data['env_id']}: pre-training curves (seeds {seeds}{faint})")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _write(data: dict, out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    json_path, png_path = out / f"{data['env_id']}.json", out / f"{data['env_id']}.png"
    atomic_write_json(json_path, data)
    plot_curves(data, png_path)
    return json_path, png_path


def _merge(args: argparse.Namespace, console) -> int:
    """``--merge``: one file of the runs of several, written and printed as a run would be.

    Runs are kept by (agent, seed), the last file's where two files hold the same; the experts'
    returns are the mean over the files' distinct seeds (each file's experts play its first
    seed's episodes), as the curves are the mean over seeds. ``--label-by FIELD`` keeps one
    curve per agent and value of that config field (a grid of settings in one plot)."""
    from rich.markup import escape

    from basis_bench.harness.spec import parse_list

    files = [json.loads(Path(f).read_text()) for f in parse_list(args.merge)]
    keys = {(f["env_id"], f["every"], f["episodes"]) for f in files}
    if len(keys) != 1 or files[0]["env_id"] != args.env:
        console.print(
            "[red]error:[/red] --merge: curves of --env with the same --every and --episodes"
        )
        return 2
    runs: dict[str, dict[int, dict]] = {}
    experts = {}
    for f in files:
        by_seed = f.get("expert_returns_by_seed") or {str(f["seeds"][0]): f["expert_returns"]}
        experts.update(by_seed)
        for agent, agent_runs in f["runs"].items():
            for run in agent_runs:
                label = agent
                if args.label_by:  # one curve per value of the field
                    label = f"{agent} {args.label_by}={run.get('config', {}).get(args.label_by)}"
                runs.setdefault(label, {})[run["seed"]] = run
    shared = ("format", "env_id", "every", "episodes", "policy")  # not one file's run state
    data = {k: files[0][k] for k in shared if k in files[0]}
    data["runs"] = {a: [r[s] for s in sorted(r)] for a, r in runs.items()}
    data["expert_returns"] = np.mean(list(experts.values()), axis=0).tolist()
    data["expert_returns_by_seed"] = dict(sorted(experts.items(), key=lambda kv: int(kv[0])))
    data["steps"] = {a: max(r["steps"][-1] for r in runs) for a, runs in data["runs"].items()}
    data["seeds"] = sorted({r["seed"] for runs in data["runs"].values() for r in runs})
    data["plateaus"] = {a: plateau(*_mean_curve(r)) for a, r in data["runs"].items()}
    paths = _write(data, args.out)
    _print_plateaus(data, console)
    console.print(f"wrote {escape(str(paths[0]))}, {escape(str(paths[1]))}")
    return 0


def _print_plateaus(data: dict, console) -> None:
    from rich.markup import escape

    expert = np.mean(data["expert_returns"])
    for agent, p in data["plateaus"].items():
        seconds = [r.get("seconds") for r in data["runs"][agent]]
        cost = "" if None in seconds else f"; {np.mean(seconds):.0f} s per seed"  # None: stopped
        reached = (
            f"reaches 90 % at {p['reached']['0.9']} env steps, 95 % at {p['reached']['0.95']}"
            if p["plateau"] > 0
            else "no fraction of a plateau at or below 0"
        )
        console.print(
            f"{escape(agent)}: plateau {p['plateau']:.2f} (expert {expert:.2f}); {reached}{cost}"
        )


def cmd_curves(args: argparse.Namespace, console) -> int:
    """Run the curves, write the JSON and PNG, print each agent's plateau."""
    import torch
    from rich.markup import escape

    from basis_bench.envs import env_ids, task_space
    from basis_bench.harness.spec import parse_list

    torch.set_num_threads(1)
    if args.env not in env_ids():
        console.print(f"[red]error:[/red] unknown env {escape(args.env)}")
        return 2
    if args.phase == "irl":
        return cmd_irl_curves(args, console)
    if args.merge:
        return _merge(args, console)
    agents = parse_list(args.agents)
    unknown = [a for a in agents if a not in PRETRAINING_AGENTS]
    seeds = parse_list(args.seeds, int)
    if unknown or not agents or not seeds or args.steps < 1 or args.every < 1:
        console.print(
            f"[red]error:[/red] --agents from {', '.join(PRETRAINING_AGENTS)}; --seeds a list of "
            "integers; --steps and --every positive"
        )
        return 2
    overrides = _config_overrides(args.set, agents, args.env)
    if isinstance(overrides, str):
        console.print(f"[red]error:[/red] {escape(overrides)}")
        return 2
    num_tasks = len(task_space(args.env).train)
    data = {
        "format": CURVE_FORMAT,
        "env_id": args.env,
        "steps": {agent: args.steps for agent in agents},
        "every": args.every,
        "episodes": args.episodes,
        "seeds": list(seeds),
        "policy": "greedy on each pre-training task's Q_k",
        "expert_returns": _expert_returns(args.env, num_tasks, args.episodes, seeds[0]),
        "runs": {},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    partial_path = args.out / f"{args.env}.partial.json"
    with progress_bar(unit="runs", enabled=not args.quiet, console=console) as bar:
        task = bar.add_task("pre-training curves", total=len(agents) * len(seeds))
        for agent in agents:
            for seed in seeds:
                bar.update(task, description=f"{agent} seed {seed}")

                def partial(curve, agent=agent, seed=seed):  # a long run is not lost
                    atomic_write_json(
                        partial_path,
                        {**data, "in_progress": {"agent": agent, "seed": seed, **curve}},
                    )

                run = run_curve(
                    args.env, agent, args.steps, seed, args.every, args.episodes, partial, overrides
                )
                data["runs"].setdefault(agent, []).append({"seed": seed, **run})
                data["plateaus"] = {a: plateau(*_mean_curve(r)) for a, r in data["runs"].items()}
                json_path, png_path = _write(data, args.out)  # after every run: nothing lost
                bar.advance(task)
    partial_path.unlink(missing_ok=True)
    _print_plateaus(data, console)
    console.print(f"wrote {escape(str(json_path))}, {escape(str(png_path))}")
    return 0


def _config_overrides(pairs: list[str] | None, agents: list[str], env_id: str) -> dict | str:
    """``--set NAME=VALUE`` as config overrides (a value is read as JSON where it parses, else
    kept as a string), checked against every agent's config; an error line where one fails."""
    from basis_bench.agents import get_agent_class

    overrides = {}
    for pair in pairs or []:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            return f"--set {pair!r}: expected NAME=VALUE, e.g. --set learning_rate=0.00025"
        try:
            overrides[name] = json.loads(value)
        except json.JSONDecodeError:
            overrides[name] = value
    for agent in agents:
        try:
            get_agent_class(agent).config_class.for_env(env_id, **overrides)
        except (TypeError, ValueError) as error:
            return f"--set for {agent}: {error}"
    return overrides


def add_curves_command(commands: argparse._SubParsersAction) -> None:
    """Add ``curves`` to the main parser's subcommands."""
    curves = commands.add_parser("curves", help="pre-training learning curves (JSON and PNG)")
    curves.add_argument("--env", default="BasisFruit-v1", help="env id (default BasisFruit-v1)")
    curves.add_argument(
        "--agents",
        default=",".join(PRETRAINING_AGENTS),
        help="comma-separated, from " + ", ".join(PRETRAINING_AGENTS) + " (default both)",
    )
    curves.add_argument("--steps", type=int, default=100_000, help="pre-training env steps")
    curves.add_argument("--every", type=int, default=5_000, help="env steps between evaluations")
    curves.add_argument("--episodes", type=int, default=4, help="episodes per task and evaluation")
    curves.add_argument("--seeds", default="0", help="comma-separated seeds (default 0)")
    curves.add_argument("--out", type=Path, default=CURVES_DIR, help="output folder")
    curves.add_argument(
        "--phase",
        choices=("pretrain", "irl"),
        default="pretrain",
        help="pretrain: returns of the pre-trained policies; irl: held-out loss of each fit and "
        "the early-stopping rules replayed on it (see the module docstring)",
    )
    curves.add_argument("--task", default="val", help="--phase irl: the demonstrated task (val)")
    curves.add_argument("--demos", help="--phase irl: demonstration counts (default 1000,10000)")
    curves.add_argument(
        "--pretrain-steps", type=int, help="--phase irl: pre-training env steps (paper budget)"
    )
    curves.add_argument(
        "--results",
        type=Path,
        default=Path("results"),
        help="--phase irl: where datasets and pre-trained states are cached (default results/)",
    )
    curves.add_argument(
        "--merge", help="comma-separated curve files of the same --env to merge into --out"
    )
    curves.add_argument(
        "--label-by",
        metavar="FIELD",
        help="--merge: one curve per agent and value of this config field (e.g. learning_rate)",
    )
    curves.add_argument(
        "--replay", help="--phase irl: comma-separated JSON files of earlier runs, replayed only"
    )
    curves.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="--phase pretrain: override a field of the agents' config (repeatable; each run "
        "records it as config_overrides), to measure a setting before it goes on a card",
    )
    curves.add_argument("--quiet", action="store_true", help="no progress display")
    curves.set_defaults(run=cmd_curves)
