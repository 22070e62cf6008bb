"""Per-environment network trunks and heads, shared by BASIS, its ablations and the baselines.

The shapes are the paper's (appendix, "Network architecture details"):

**Fruit** (:class:`FruitTrunk`): Conv2d(C, 16, 2x2) - ReLU - MaxPool(2) - Conv2d(16, 32, 2x2) -
ReLU - Conv2d(32, 64, 2x2) - ReLU, then flatten: the paper's stack. What it is fed is ours,
because the paper's input does not fit BasisFruit-v1 (its heads take 256 features, which this
stack gives on a 9x9 or 10x10 input; MiniGrid's default 7x7 view gives 64, BasisFruit-v1's
8x8 grid 64). ``encoding`` chooses:

* ``"egocentric"`` (default): the grid as seen from the agent, rotated so that it faces up and
  centred on it, ``view`` x ``view`` cells (11: the whole room is in view from any cell, so
  nothing is lost), each cell one-hot over empty, wall, red, orange, green fruit and the agent's
  four directions (C = 9); cells outside the grid are all zeros. 11 -> 10 -> 5 -> 4 -> 3 gives
  576 features (a 9x9 view gives the paper's 256 but hides cells 5 away).
* ``"onehot"``: the same one-hot cells on the fixed 8x8 grid, padded by ``pad`` cells of zeros on
  each side (``pad=1``: 10x10, the paper's 256 features).
* ``"scaled"``: the raw 3 channels (object type, colour, direction) scaled to [0, 1] by their
  largest values (10, 6, 3) and padded, the literal Conv2d(3, 16) of the paper.

The egocentric default is there because whether the fruit is in front of the agent, which every
reward and every step of navigation hinges on, is local in the agent's frame but a conjunction
of direction and a neighbour's colour on the fixed grid (the measurements behind the choice are
in ``docs/decisions.md``).

**Driving** (:class:`DrivingTrunk`): FC(5, 256) - ReLU applied to each of the 5 observed vehicles
(the rows of the 5x5 Kinematics observation), flattened to 1280 features.

**Heads** (:class:`Head`): the paper's two-layer heads ``FC(features + task, hidden) - act -
FC(hidden, out)``; fruit uses hidden 64 with Tanh, driving hidden 256 with ReLU. ``out`` is
``d * |A|`` for the per-action cumulants ``phi(s, .)`` and successor features ``psi(s, ., task)``
(``d = 64`` cumulants, BASIS's network), or ``|A|`` for a Q-network: :class:`QNet` (a trunk and
one task-conditioned head, basis-no-sf's network) and :class:`ActionNet` (the same without a
task, every baseline's network).

:func:`make_trunk` and :func:`head_spec` pick these from the env's card
(:class:`~basis_bench.envs.card.NetworkCard`), so a baseline builds the same trunk in one line:
``trunk = make_trunk(env_id)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from basis_bench.envs import env_card
from basis_bench.envs.fruit import AGENT_CELL, EMPTY_CELL, FRUIT_CELL, FRUIT_COLOUR_INDEX, WALL_CELL

__all__ = [
    "ActionNet",
    "DrivingTrunk",
    "FruitTrunk",
    "Head",
    "HeadSpec",
    "QNet",
    "head_spec",
    "make_trunk",
    "observation_tensor",
]

FRUIT_CHANNEL_SCALE = (float(AGENT_CELL), float(max(FRUIT_COLOUR_INDEX.values())), 3.0)
"""The largest value of each Fruit observation channel: object type 10 (agent), colour 6
(orange), direction 3."""

FRUIT_ENCODINGS = ("egocentric", "onehot", "scaled")

AGENT_KIND = AGENT_CELL
_CELL_CHANNELS = (
    (EMPTY_CELL, None, None),
    (WALL_CELL, None, None),
    *((FRUIT_CELL, 1, FRUIT_COLOUR_INDEX[c]) for c in ("red", "orange", "green")),
    *((AGENT_CELL, 2, d) for d in range(4)),
)
"""One-hot channels of a cell as (object type, observation channel, value): empty, wall, red,
orange and green fruit (colour channel 1: 0, 6, 1), the agent facing right, down, left, up
(direction channel 2), in MiniGrid's compact encoding (see
:class:`~basis_bench.envs.fruit.BasisFruitEnv`)."""


class FruitTrunk(nn.Module):
    """The paper's Fruit conv stack on the ``(B, 8, 8, 3)`` uint8 grid; see the module docstring.

    Arguments:
        encoding: ``"egocentric"`` (default), ``"onehot"`` or ``"scaled"`` (the module docstring).
        view: the side of the egocentric view (odd; 11 shows the whole room from any cell).
        pad: zero cells added on each side of the 8x8 grid for ``"onehot"`` and ``"scaled"``
            (1 gives the paper's 256 features).
    """

    GRID = 8

    def __init__(self, encoding: str = "egocentric", view: int = 11, pad: int = 1):
        super().__init__()
        if encoding not in FRUIT_ENCODINGS:
            raise ValueError(f"encoding={encoding!r}; valid: {', '.join(FRUIT_ENCODINGS)}")
        self.encoding, self.view, self.pad = encoding, int(view), int(pad)
        channels = 3 if encoding == "scaled" else len(_CELL_CHANNELS)
        self.convs = nn.Sequential(
            nn.Conv2d(channels, 16, kernel_size=2),
            nn.ReLU(),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(16, 32, kernel_size=2),
            nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=2),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.register_buffer(
            "scale", torch.tensor(FRUIT_CHANNEL_SCALE).reshape(1, 3, 1, 1), persistent=False
        )
        if encoding == "egocentric":
            if self.view % 2 == 0 or self.view < 3:
                raise ValueError(f"view must be an odd number >= 3, got {view}")
            side = self.view
            # Cell (row i, column j) of the view, for an agent facing direction d, lies at
            # agent + ahead(i) * forward(d) + across(j) * right(d); row 0 is furthest ahead.
            ahead = torch.arange(side).flip(0) - side // 2
            across = torch.arange(side) - side // 2
            forward = torch.tensor([(1, 0), (0, 1), (-1, 0), (0, -1)])  # right, down, left, up
            right = torch.stack([-forward[:, 1], forward[:, 0]], dim=1)
            offsets = (
                forward[:, None, None, :] * ahead[None, :, None, None]
                + right[:, None, None, :] * across[None, None, :, None]
            )  # (4, side, side, 2): (dx, dy)
            self.register_buffer("offsets", offsets, persistent=False)
        else:
            side = self.GRID + 2 * self.pad
        side = (side - 1) // 2 - 1 - 1  # conv, pool, conv, conv
        if side < 1:
            raise ValueError("the input is too small for the conv stack")
        self.out_features = 64 * side * side

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """The network input ``(B, C, H, W)`` for a batch of raw grids."""
        if self.encoding == "scaled":
            x = obs.permute(0, 3, 2, 1).float() / self.scale
            return F.pad(x, (self.pad,) * 4) if self.pad else x
        kind = obs[..., 0].long()
        cells = torch.stack(
            [
                (kind == k) if c is None else (kind == k) & (obs[..., c].long() == v)
                for k, c, v in _CELL_CHANNELS
            ],
            dim=1,
        ).float()  # (B, C, x, y)
        if self.encoding == "onehot":
            x = cells.transpose(2, 3)
            return F.pad(x, (self.pad,) * 4) if self.pad else x
        batch, grid = obs.shape[0], self.GRID
        flat = (kind == AGENT_KIND).flatten(1).float().argmax(1)
        ax, ay = flat // grid, flat % grid
        direction = obs[torch.arange(batch), ax, ay, 2].long()
        off = self.offsets[direction]  # (B, side, side, 2)
        gx, gy = ax[:, None, None] + off[..., 0], ay[:, None, None] + off[..., 1]
        inside = (gx >= 0) & (gx < grid) & (gy >= 0) & (gy < grid)
        index = (gx.clamp(0, grid - 1) * grid + gy.clamp(0, grid - 1)).flatten(1)
        channels = cells.shape[1]
        view = cells.flatten(2).gather(2, index[:, None, :].expand(-1, channels, -1))
        return view.view(batch, channels, self.view, self.view) * inside[:, None].float()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.convs(self.encode(obs))


class DrivingTrunk(nn.Module):
    """FC(features, hidden) - ReLU on each observed vehicle, flattened (the paper's 5 x 256)."""

    def __init__(self, vehicles: int = 5, features: int = 5, hidden: int = 256):
        super().__init__()
        self.vehicles, self.features = vehicles, features
        self.per_vehicle = nn.Linear(features, hidden)
        self.out_features = vehicles * hidden

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.float().reshape(obs.shape[0], self.vehicles, self.features)
        return F.relu(self.per_vehicle(x)).flatten(1)


class Head(nn.Module):
    """``FC(in_features + task_size, hidden) - activation - FC(hidden, out)``.

    ``forward(features, task=None)``: ``task`` (``(B, task_size)``) is concatenated to the
    features when the head was built with ``task_size > 0``.
    """

    def __init__(
        self, in_features: int, out_features: int, hidden: int, activation: str, task_size: int = 0
    ):
        super().__init__()
        self.task_size = int(task_size)
        self.hidden = nn.Linear(in_features + self.task_size, hidden)
        self.activation = {"tanh": nn.Tanh(), "relu": nn.ReLU()}[activation]
        self.out = nn.Linear(hidden, out_features)

    def forward(self, features: torch.Tensor, task: torch.Tensor | None = None) -> torch.Tensor:
        if self.task_size:
            if task is None or task.shape[-1] != self.task_size:
                raise ValueError(f"this head needs a task code of size {self.task_size}")
            features = torch.cat([features, task.to(features.dtype)], dim=1)
        return self.out(self.activation(self.hidden(features)))


@dataclass(frozen=True)
class HeadSpec:
    """The paper's head shape for an env: hidden width and activation."""

    hidden: int
    activation: str


def head_spec(env_id: str) -> HeadSpec:
    """The paper's head width and activation for ``env_id`` (from its card)."""
    network = env_card(env_id).network
    return HeadSpec(hidden=network.head_hidden, activation=network.head_activation)


def make_trunk(env_id: str, **kwargs) -> nn.Module:
    """The paper's trunk for ``env_id``'s observations (its card names the kind; keyword
    arguments go to its class); has ``out_features``."""
    trunk = env_card(env_id).network.trunk
    return {"grid": FruitTrunk, "kinematics": DrivingTrunk}[trunk](**kwargs)


class QNet(nn.Module):
    """The paper's trunk with one head ``Q(s, ., k)`` of ``|A|`` values, conditioned on a task
    code of size ``num_tasks`` (none when 0)."""

    def __init__(self, env_id: str, n_actions: int, num_tasks: int, trunk: dict | None = None):
        super().__init__()
        self.n_actions, self.num_tasks = n_actions, num_tasks
        self.trunk = make_trunk(env_id, **(trunk or {}))
        spec = head_spec(env_id)
        self.q_head = Head(
            self.trunk.out_features, n_actions, spec.hidden, spec.activation, task_size=num_tasks
        )

    def forward(self, obs: torch.Tensor, code: torch.Tensor | None = None) -> torch.Tensor:
        return self.q_head(self.trunk(obs), code)

    def task_q(self, features: torch.Tensor, code: torch.Tensor, task=None) -> torch.Tensor:
        """``(B, |A|)`` ``Q(s, ., code)`` from trunk features (``task`` is not needed: the code
        is the whole task input)."""
        return self.q_head(features, code)


class ActionNet(QNet):
    """The paper's trunk and head of ``env_id`` with ``|A|`` outputs and no task input:
    ``net(obs) -> (B, |A|)`` (logits, Q-values or per-action rewards, as the method reads them).
    """

    def __init__(self, env_id: str, n_actions: int, trunk: dict | None = None):
        super().__init__(env_id, n_actions, num_tasks=0, trunk=trunk)


def observation_tensor(obs, device: torch.device | str = "cpu") -> torch.Tensor:
    """A batch of raw observations (uint8 grids or float32 kinematics) as a tensor, no copy
    where numpy allows it. Trunks convert to float themselves."""
    array = np.asarray(obs)
    if not (array.flags.c_contiguous and array.flags.writeable):
        array = np.array(array, order="C")  # torch warns on read-only memory
    return torch.from_numpy(array).to(device)
