"""The driving experts' lookahead as a tree of simulator states that is kept between decisions.

The straightforward search (``DrivingExpert(..., reference=True)``) copies the env for every
rollout and steps each rollout from the decision's state. :class:`SearchTree` gives the same
scores from fewer simulated steps:

- **each state is simulated once**, whichever rollouts pass through it: the safe rollout of a
  first action ``a`` is also the danger rollout ``(a, greedy)``, and the danger rollouts
  ``(a, b)`` share the step ``a``;
- **the tree outlives a decision**: once the env has taken ``a``, the node ``a`` becomes the
  root, so the greedy steps searched below it are not simulated again;
- **actions without effect share a node**: an action that leaves the simulator in the same
  state as a sibling's (a lane change with no lane to go to, FASTER at top speed) is not
  rolled out a second time;
- **copies share what a step never changes** (:func:`static_objects`: the road network, its
  lanes, the config).

A node is recognised by a fingerprint of the simulation state (:func:`fingerprint`: the clock,
the random generators, every attribute of every vehicle), never by the action alone; where the
env is in no state the tree holds, a new tree starts from a copy of it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import gymnasium as gym
import numpy as np

_NOT_STATE = frozenset({"road", "lane", "log", "history"})
"""Vehicle attributes left out of a fingerprint: references to the road and lane objects (the
lane follows from ``lane_index``) and records that do not drive the simulation."""


def _freeze(value):
    """A hashable, comparable copy of an attribute's value; an unknown object compares by
    identity, so it can only make two states differ, never wrongly equal."""
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.shape, value.tobytes()
    if isinstance(value, dict):
        return tuple((k, _freeze(v)) for k, v in value.items())
    if isinstance(value, list | tuple | deque):
        return tuple(_freeze(v) for v in value)
    if value is None or isinstance(value, bool | int | float | str | np.generic):
        return value
    return "object", id(value)


def fingerprint(env: gym.Env) -> tuple:
    """What decides a driving env's future under given actions: its clock and flags, its
    generators, the wrappers' step counters and every vehicle's and object's state."""
    inner = env.unwrapped
    road = inner.road
    state = [
        inner.time,
        inner.steps,
        inner.done,
        inner._crashed,
        _freeze(inner.np_random.bit_generator.state),
        _freeze(road.np_random.bit_generator.state),
    ]
    while isinstance(env, gym.Wrapper):
        state.append(getattr(env, "_elapsed_steps", None))
        env = env.env
    for thing in (*road.vehicles, *road.objects):
        items = vars(thing).items()
        state.append((type(thing), tuple((k, _freeze(v)) for k, v in items if k not in _NOT_STATE)))
    return tuple(state)


def static_objects(env: gym.Env) -> dict:
    """What no step of a driving env changes (its road network with the lanes, its config and
    spaces), as a ``copy.deepcopy`` memo: copies share these objects instead of copying them."""
    inner = env.unwrapped
    network = inner.road.network
    shared = [network, network.graph, inner.config, inner.observation_space, inner.action_space]
    shared += [lane for ends in network.graph.values() for lanes in ends.values() for lane in lanes]
    return {id(thing): thing for thing in shared}


class Node:
    """A state of the search: the step into it (``obs``, ``reward``, ``crashed``, ``done``),
    its children by action and, while it may still branch, a simulator in that state."""

    __slots__ = (
        "parent",
        "action",
        "sim",
        "obs",
        "reward",
        "crashed",
        "done",
        "key",
        "children",
        "_q",
    )

    def __init__(self, parent, action, sim, obs=None, reward=0.0, crashed=False, done=False):
        self.parent, self.action, self.sim = parent, action, sim
        self.obs, self.reward, self.crashed, self.done = obs, reward, crashed, done
        self.key = None
        self.children: dict[int, Node] = {}
        self._q = None

    def q(self, q_function: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """The network's Q at this node's observation (computed once)."""
        if self._q is None:
            self._q = q_function(self.obs)
        return self._q


class SearchTree:
    """Rollouts from the env's current state over a tree kept between decisions.

    Arguments:
        copy_env: ``copy_env(env)``, a simulator in ``env``'s state that scores the expert's
            task.
        q_function: the network's ``Q(obs, .)``, which picks the greedy continuation.
        continuation: ``continuation(node) -> action`` after the first actions, instead of the
            greedy action of ``q_function`` (e.g. a fixed action).
        keep_depth: nodes down to this depth below the root keep their simulator when the
            rollout goes on from them (a copy steps on), so they can branch at a later decision
            without being simulated again (0: only the root, and nodes that branch within the
            decision).
    """

    def __init__(
        self,
        copy_env: Callable[[gym.Env], gym.Env],
        q_function: Callable | None = None,
        *,
        continuation: Callable[[Node], int] | None = None,
        keep_depth: int = 0,
    ):
        self.copy_env, self.q_function = copy_env, q_function
        if continuation is None:
            continuation = self._greedy
        self.continuation, self.keep_depth = continuation, keep_depth
        self.root: Node | None = None
        self.steps = 0  # simulated steps, for the measurements
        self.copies = 0  # simulator copies, for the measurements

    def _greedy(self, node: Node) -> int:
        return int(np.argmax(node.q(self.q_function)))

    def move_to(self, env: gym.Env) -> Node:
        """Make the node in ``env``'s state the root: the root itself, one of its children (the
        env took that action), else a new tree."""
        key = fingerprint(env)
        if self.root is not None and self.root.key != key:
            self.root = next((c for c in self.root.children.values() if c.key == key), None)
        if self.root is None:
            self.root = Node(None, None, None)
            self.root.key = key
        self.root.parent = None  # the rest of the old tree is dropped
        if self.root.sim is None:
            self.root.sim = self.copy_env(env)
        return self.root

    def rollout(self, first_actions: tuple[int, ...], steps: int) -> list[Node]:
        """The nodes of the rollout from the root that takes ``first_actions`` then the
        network's greedy actions, ``steps`` in all (at least the first actions), up to the end
        of the episode."""
        node, path = self.root, []
        for k in range(max(steps, len(first_actions))):
            explicit = k < len(first_actions)
            action = first_actions[k] if explicit else self.continuation(node)
            node = self._child(node, action, explicit, keep=k <= self.keep_depth)
            path.append(node)
            if node.done:
                break
        return path

    def _child(self, node: Node, action: int, explicit: bool, keep: bool = False) -> Node:
        """``node``'s child by ``action``, simulated if new. A node's simulator is copied for
        an explicit action (the node branches) or where the node ``keep``s it, and handed on to
        a greedy one otherwise."""
        if action in node.children:
            return node.children[action]
        sim = self._simulator(node)
        if explicit or keep:
            sim = self.copy_env(sim)
            self.copies += 1
        else:
            node.sim = None
        obs, reward, terminated, truncated, info = sim.step(action)
        self.steps += 1
        child = Node(node, action, sim, obs, reward, bool(info.get("crashed")))
        child.done = terminated or truncated
        if explicit or keep:  # a sibling in the same state stands for this action too
            child.key = fingerprint(sim)
            child = next((c for c in node.children.values() if c.key == child.key), child)
        node.children[action] = child
        return child

    def _simulator(self, node: Node) -> gym.Env:
        """``node``'s simulator, re-simulated from its parent's if it was handed on."""
        if node.sim is None:
            node.sim = self.copy_env(self._simulator(node.parent))
            self.copies += 1
            node.sim.step(node.action)
            self.steps += 1
        return node.sim
