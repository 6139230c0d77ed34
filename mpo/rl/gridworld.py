"""Grid-World of Oh et al. (2020) as an exact, discounted, infinite-horizon tabular MDP (chapter 4).

The thesis's tabular experiments (L10603-10631) use "a discounted and infinite horizon version of
Grid-World (Oh et al., 2020)", "the version ... implemented by Jackson et al. (2024)" (the groove
repository, ``environments/gridworld``), adapted to the discounted infinite-horizon setting, and
compute the true Q-function from the transition matrix, Q = (I - gamma P_pi)^-1 r (L10629). This
module is written from that description and from reading groove's environment; no code is taken
from it. The model:

* Cells. An H x W grid, cell index ``row * W + col`` (row 0 at the top). Some cells are walls.
* Actions. 0 up (row - 1), 1 right (col + 1), 2 down (row + 1), 3 left (col - 1), 4 stay. A move
  that would leave the grid or enter a wall leaves the agent where it is. (groove numbers its moves
  up, down, left, right, and its action 4 moves nowhere; only the order differs.)
* Objects. Object i sits at a fixed cell (tabular Grid-World: objects respawn where they were) and
  has a reward r_i in [-1, 1], a termination probability p_terminate_i and a respawn probability
  p_respawn_i. Objects occupy distinct free cells.
* State. (agent cell, bitmask of the objects that currently exist); tabular index
  ``cell + n_cells * bitmask`` with bit i for object i, as groove's tabular observation. There is
  no time feature and no time limit (groove appends ``0.001 * time`` to the observation and stops
  episodes at ``max_steps_in_episode``; both would make the process non-stationary).
* Start. The agent's cell is drawn from ``start`` and every object exists (bitmask all ones).
* One step from (c, m) under action a:
    1. the agent moves to c' = move(c, a);
    2. an existing object at c' is collected: reward r_i, and it is removed (bit i off);
    3. every object that did not exist at the start of the step respawns, independently, with
       probability p_respawn_i (an object collected in this step cannot respawn in it: groove
       applies respawns before removing the collected object);
    4. with probability p_terminate_i of the collected object (0 if none) the episode ends. In this
       infinite-horizon MDP an ending is a reset: the next state is drawn from the start
       distribution mu instead of (c', m'). The reward of step 2 is still received.
  Since objects sit on distinct cells at most one is collected per step, so r(s, a) is in [-1, 1].
  An agent standing on a cell where its object respawned collects it with the action ``stay``.

Why a reset and not an absorbing state: with resets the MDP is continuing, so V^pi counts every
later episode, the discounted value of groove's autoresetting training stream; and an affine change
of the rewards (below) changes no policy ordering. With an absorbing zero-reward state instead, the
sparse configuration (every collection terminates) would be a one-shot task.

Reward scale. Raw rewards (in [-1, 1]) are the default, as in the environment. ``reward_scale="unit"``
gives r' = (r + 1) / 2 in [0, 1], the range the theory assumes (Theorem 4.3, Theorem 2.2's rate,
``TabularMDP``'s doc). Every step then earns 1/2 more, so V'^pi = (V^pi + 1/(1 - gamma)) / 2 and
Q'^pi = (Q^pi + 1/(1 - gamma)) / 2 for every policy: PMD with step eta on r' is PMD with eta / 2 on
r (the projection absorbs the constant per state), the same iterates.

Configurations. ``OH_CONFIGS`` holds the five tabular configurations of Oh et al. (2020) as groove
defines them (``dense``, ``sparse``, ``long``, ``longer``, ``long_dense``); object rewards,
probabilities, counts, grid sizes and walls are groove's (``configs.py``, ``ENV_MODE_PARAMS``; see
each ``oh_*`` function). groove samples the start and object cells uniformly among free cells for
each of these modes, except the environment's default parameters, which fix those of ``dense``;
the cells of the other four are chosen here (Oh et al.'s figures fix layouts whose coordinates we
do not have). ``random_config`` samples the training distribution.

State counts: n_cells * 2^n_objects, e.g. dense 11 x 11 with 4 objects = 1936, longer 9 x 9 with
5 objects = 2592 (groove uses 5 objects there; Oh et al. use 7, which would give 10368). P is dense
float64, S * 5 * S * 8 bytes: 150 MB for 1936 states, 269 MB for 2592; ``tabular_model`` refuses
more than ``MAX_STATES`` states unless asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import ConfigError
from .tabular import TabularMDP

ACTIONS = ("up", "right", "down", "left", "stay")
# (d_row, d_col) for each action, in the order of ACTIONS
_MOVES = np.array([(-1, 0), (0, 1), (1, 0), (0, -1), (0, 0)])

# Dense P above this many states takes more than ~0.7 GB; pass max_states to go further.
MAX_STATES = 4096

REWARD_SCALES = ("raw", "unit")


@dataclass(frozen=True)
class GridObject:
    """An object at ``cell`` = (row, col) with its reward in [-1, 1] on collection, the probability
    that collecting it ends the episode, and its per-step respawn probability while absent."""

    cell: tuple[int, int]
    reward: float
    p_terminate: float
    p_respawn: float

    def __post_init__(self):
        object.__setattr__(self, "cell", tuple(int(v) for v in self.cell))
        for name in ("reward", "p_terminate", "p_respawn"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if len(self.cell) != 2:
            raise ConfigError(f"an object's cell is (row, col), got {self.cell!r}")
        if not -1.0 <= self.reward <= 1.0:
            raise ConfigError(f"object rewards must be in [-1, 1], got {self.reward!r}")
        for name in ("p_terminate", "p_respawn"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be a probability in [0, 1], got {getattr(self, name)!r}")


def _bool_grid(rows) -> tuple[tuple[bool, ...], ...]:
    return tuple(tuple(bool(v) for v in row) for row in np.asarray(rows, dtype=bool))


@dataclass(frozen=True)
class GridConfig:
    """One Grid-World: ``shape`` (H, W); ``objects``; ``walls`` an H x W boolean mask (None: none);
    ``start`` the agent's start distribution, an H x W array of non-negative weights (normalised
    here) or a single (row, col) cell (None: cell (0, 0)); ``gamma``; ``name`` for reports.

    Stored as tuples so that a config is immutable, hashable and compares by value; ``wall_mask``
    and ``start_probs`` give NumPy arrays."""

    shape: tuple[int, int]
    objects: tuple[GridObject, ...]
    walls: tuple | None = None
    start: tuple | None = None
    gamma: float = 0.99
    name: str = field(default="", compare=False)

    def __post_init__(self):
        H, W = (int(v) for v in self.shape)
        if H < 1 or W < 1:
            raise ConfigError(f"grid shape must be positive, got {self.shape!r}")
        object.__setattr__(self, "shape", (H, W))
        objs = tuple(o if isinstance(o, GridObject) else GridObject(**o) for o in self.objects)
        object.__setattr__(self, "objects", objs)
        walls = np.zeros((H, W), dtype=bool) if self.walls is None else np.asarray(self.walls, dtype=bool)
        if walls.shape != (H, W):
            raise ConfigError(f"walls must be an {H} x {W} mask, got shape {walls.shape}")
        object.__setattr__(self, "walls", _bool_grid(walls))
        object.__setattr__(self, "start", _start_grid(self.start, (H, W)))
        object.__setattr__(self, "gamma", float(self.gamma))
        if not 0.0 <= self.gamma < 1.0:
            raise ConfigError(f"gamma must be in [0, 1), got {self.gamma!r}")
        start = self.start_probs
        if np.any(start[walls] > 0):
            raise ConfigError("the start distribution puts mass on a wall cell")
        cells = [o.cell for o in objs]
        for r, c in cells:
            if not (0 <= r < H and 0 <= c < W):
                raise ConfigError(f"object cell {(r, c)} is outside the {H} x {W} grid")
            if walls[r, c]:
                raise ConfigError(f"object cell {(r, c)} is a wall")
        if len(set(cells)) != len(cells):
            raise ConfigError("objects must sit on distinct cells (at most one is collected per step)")

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def n_objects(self) -> int:
        return len(self.objects)

    @property
    def n_states(self) -> int:
        return self.n_cells * 2**self.n_objects

    @property
    def wall_mask(self) -> np.ndarray:
        return np.array(self.walls, dtype=bool)

    @property
    def start_probs(self) -> np.ndarray:
        return np.array(self.start, dtype=np.float64)

    def cell_index(self, row: int, col: int) -> int:
        return int(row) * self.shape[1] + int(col)

    def state_index(self, cell: tuple[int, int], existing: Sequence[bool] | None = None) -> int:
        """Tabular index of (agent cell, existing objects); ``existing`` None means all exist."""
        bits = [True] * self.n_objects if existing is None else list(existing)
        if len(bits) != self.n_objects:
            raise ConfigError(f"need one existence flag per object ({self.n_objects}), got {len(bits)}")
        mask = sum(1 << i for i, b in enumerate(bits) if b)
        return self.cell_index(*cell) + self.n_cells * mask


def _start_grid(start, shape):
    H, W = shape
    if start is None:
        start = (0, 0)
    arr = np.asarray(start, dtype=np.float64)
    if arr.shape == (2,):  # a single cell
        r, c = (int(v) for v in arr)
        if not (0 <= r < H and 0 <= c < W):
            raise ConfigError(f"start cell {(r, c)} is outside the {H} x {W} grid")
        arr = np.zeros(shape)
        arr[r, c] = 1.0
    if arr.shape != shape or np.any(arr < 0) or not arr.sum() > 0:
        raise ConfigError(f"start must be a cell (row, col) or {H} x {W} non-negative weights with a positive sum")
    return tuple(tuple(float(v) for v in row) for row in arr / arr.sum())


# --------------------------------------------------------------------------------------------------
# Exact tabular model
# --------------------------------------------------------------------------------------------------

def move_table(config: GridConfig) -> np.ndarray:
    """next_cell[c, a]: the agent's cell after action a from cell c (blocked moves stay put)."""
    H, W = config.shape
    cells = np.arange(config.n_cells)
    rows, cols = cells // W, cells % W
    nr, nc = rows[:, None] + _MOVES[:, 0], cols[:, None] + _MOVES[:, 1]
    inside = (nr >= 0) & (nr < H) & (nc >= 0) & (nc < W)
    target = np.where(inside, nr * W + nc, cells[:, None])
    # Wall cells are never entered (and never started in: mu is 0 there); their rows of P are
    # defined by the same rule only so that every row is a distribution.
    return np.where(config.wall_mask.ravel()[target], cells[:, None], target)


def _object_arrays(config: GridConfig):
    """(bit of the object at each cell, 0 if none; rewards; p_terminate; p_respawn), per object."""
    bit_at = np.zeros(config.n_cells, dtype=np.int64)
    for i, o in enumerate(config.objects):
        bit_at[config.cell_index(*o.cell)] = 1 << i
    get = lambda k: np.array([getattr(o, k) for o in config.objects], dtype=np.float64)  # noqa: E731
    return bit_at, get("reward"), get("p_terminate"), get("p_respawn")


def _bits(masks: np.ndarray, n: int) -> np.ndarray:
    """(..., n) 0/1 array of the low n bits of each mask."""
    return (masks[..., None] >> np.arange(n)) & 1


def start_distribution(config: GridConfig) -> np.ndarray:
    """mu over tabular states: agent cell ~ ``start``, every object present."""
    mu = np.zeros(config.n_states)
    full = 2**config.n_objects - 1
    mu[np.arange(config.n_cells) + config.n_cells * full] = config.start_probs.ravel()
    return mu


def transition_arrays(config: GridConfig, *, reward_scale: str = "raw",
                      max_states: int = MAX_STATES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, r, mu): P[s, a, s'] (S, 5, S) float64 dense, r[s, a] the expected reward, mu[s] the start
    distribution, for the dynamics in the module doc. ``reward_scale``: ``raw`` (r in [-1, 1]) or
    ``unit`` ((r + 1) / 2 in [0, 1])."""
    if reward_scale not in REWARD_SCALES:
        raise ConfigError(f"reward_scale must be one of {REWARD_SCALES}, got {reward_scale!r}")
    S, n, nc = config.n_states, config.n_objects, config.n_cells
    if S > max_states:
        raise ConfigError(
            f"{config.name or 'this grid'} has {S} states ({nc} cells x 2^{n}); dense P would take "
            f"{S * S * len(ACTIONS) * 8 / 1e9:.2f} GB. Use fewer objects or cells, or raise max_states")
    bit_at, rew, p_term, p_resp = _object_arrays(config)
    states = np.arange(S)
    cell, mask = states % nc, states // nc
    nxt = move_table(config)[cell]  # (S, A) next cell
    collected = mask[:, None] & bit_at[nxt]  # (S, A) bit of the collected object, or 0
    got = _bits(collected, n).astype(np.float64)  # (S, A, n)
    r = got @ rew
    pt = got @ p_term

    # Next-mask probabilities, a product over objects (M = 2^n candidate masks):
    # kept objects stay (bit 1), the collected one is gone (bit 0), absent ones respawn w.p. p_respawn.
    full = 2**n - 1
    kept = _bits(mask[:, None] & ~collected, n)[:, :, None, :]  # (S, A, 1, n)
    absent = _bits(~mask & full, n)[:, None, None, :]  # (S, 1, 1, n)
    cand = _bits(np.arange(2**n), n)[None, None, :, :]  # (1, 1, M, n)
    respawn = np.where(cand == 1, p_resp, 1.0 - p_resp)
    factor = np.where(absent == 1, respawn, np.where(kept == 1, cand, 1 - cand))
    p_mask = factor.prod(axis=-1)  # (S, A, M); objects neither kept nor absent are the collected one

    mu = start_distribution(config)
    P = np.zeros((S, len(ACTIONS), S))
    s_idx = states[:, None, None]
    a_idx = np.arange(len(ACTIONS))[None, :, None]
    # For one (s, a) the targets nxt + nc * m' are distinct, so plain assignment does not overwrite.
    P[s_idx, a_idx, nxt[:, :, None] + nc * np.arange(2**n)] = (1.0 - pt)[:, :, None] * p_mask
    P += pt[:, :, None] * mu  # termination: reset to the start distribution
    if reward_scale == "unit":
        r = 0.5 * (r + 1.0)
    return P, r, mu


def tabular_model(config: GridConfig, *, reward_scale: str = "raw", max_states: int = MAX_STATES) -> TabularMDP:
    """The exact ``TabularMDP`` (P, r, gamma, mu) of a configuration (see ``transition_arrays``)."""
    P, r, mu = transition_arrays(config, reward_scale=reward_scale, max_states=max_states)
    return TabularMDP(P, r, config.gamma, mu)


def unit_value(raw_value, gamma: float):
    """A raw-reward value in the ``unit`` scale: (V + 1/(1 - gamma)) / 2 (see the module doc)."""
    return 0.5 * (np.asarray(raw_value) + 1.0 / (1.0 - gamma))


# --------------------------------------------------------------------------------------------------
# The five tabular configurations of Oh et al. (2020), as groove's configs.py defines them
# --------------------------------------------------------------------------------------------------

def _obj(cell, reward, p_terminate, p_respawn):
    return GridObject(cell, reward, p_terminate, p_respawn)


def _column_wall(size: int, col: int, doors: Sequence[int]) -> np.ndarray:
    w = np.zeros((size, size), dtype=bool)
    w[:, col] = True
    w[list(doors), col] = False
    return w


def oh_dense(gamma: float = 0.99) -> GridConfig:
    """``dense``: 11 x 11, no walls; two objects (+1, p_terminate 0, p_respawn 0.05), one
    (-1, 0.5, 0.1), one (-1, 0, 0.5) (groove ENV_MODE_PARAMS["dense"], = Oh et al.'s Table).
    Cells: start (0, 0), objects (1, 3), (3, 7), (8, 7), (9, 2): groove's ``GridWorld.default_params``
    (start_pos 0, static_obj_poss [1*11+3, 3*11+7, 8*11+7, 9*11+2], row-major)."""
    objs = (_obj((1, 3), 1.0, 0.0, 0.05), _obj((3, 7), 1.0, 0.0, 0.05),
            _obj((8, 7), -1.0, 0.5, 0.1), _obj((9, 2), -1.0, 0.0, 0.5))
    return GridConfig((11, 11), objs, None, (0, 0), gamma, "dense")


def oh_sparse(gamma: float = 0.99) -> GridConfig:
    """``sparse``: 13 x 13, no walls; one (+1, p_terminate 1, p_respawn 0), one (-1, 1, 0)
    (groove ENV_MODE_PARAMS["sparse"]). Cells chosen here: start (1, 1), +1 at (11, 10), -1 at (6, 6)."""
    objs = (_obj((11, 10), 1.0, 1.0, 0.0), _obj((6, 6), -1.0, 1.0, 0.0))
    return GridConfig((13, 13), objs, None, (1, 1), gamma, "sparse")


def oh_long(gamma: float = 0.99) -> GridConfig:
    """``long``: 11 x 11, no walls; two (+1, p_terminate 0, p_respawn 0.01), two (-1, 0.5, 1.0)
    (groove ENV_MODE_PARAMS["long"]). Cells chosen here: start (5, 5), +1 at (0, 10) and (10, 0),
    -1 at (2, 8) and (8, 2)."""
    objs = (_obj((0, 10), 1.0, 0.0, 0.01), _obj((10, 0), 1.0, 0.0, 0.01),
            _obj((2, 8), -1.0, 0.5, 1.0), _obj((8, 2), -1.0, 0.5, 1.0))
    return GridConfig((11, 11), objs, None, (5, 5), gamma, "long")


def oh_longer(gamma: float = 0.99) -> GridConfig:
    """``longer``: 9 x 9, a wall down column 4 with doors at rows 1 and 7; two (+1, p_terminate 0.1,
    p_respawn 0.01), three (-1, 0.8, 1.0) (groove ENV_MODE_PARAMS["longer"], which keeps 2 + 3
    objects where its comment says Oh et al. use 2 + 5). Cells chosen here: start (4, 0) left of the
    wall, +1 at (0, 8) and (8, 8), -1 at (1, 6), (4, 6), (7, 6) on the right side."""
    objs = (_obj((0, 8), 1.0, 0.1, 0.01), _obj((8, 8), 1.0, 0.1, 0.01),
            _obj((1, 6), -1.0, 0.8, 1.0), _obj((4, 6), -1.0, 0.8, 1.0), _obj((7, 6), -1.0, 0.8, 1.0))
    return GridConfig((9, 9), objs, _column_wall(9, 4, (1, 7)), (4, 0), gamma, "longer")


def oh_long_dense(gamma: float = 0.99) -> GridConfig:
    """``long_dense``: 11 x 11, four rooms: walls down column 5 (doors at rows 0 and 7) and along
    row 4 (doors at columns 2 and 8); four (+1, p_terminate 0, p_respawn 0.005) (groove
    ENV_MODE_PARAMS["long_dense"]). Cells chosen here: start (2, 2), one object per room at
    (3, 0), (0, 10), (10, 0), (10, 10)."""
    walls = _column_wall(11, 5, (0, 7)) | _column_wall(11, 4, (2, 8)).T
    objs = tuple(_obj(c, 1.0, 0.0, 0.005) for c in ((3, 0), (0, 10), (10, 0), (10, 10)))
    return GridConfig((11, 11), objs, walls, (2, 2), gamma, "long_dense")


OH_CONFIGS = {"dense": oh_dense, "sparse": oh_sparse, "long": oh_long, "longer": oh_longer,
              "long_dense": oh_long_dense}


def oh_config(name: str, gamma: float = 0.99) -> GridConfig:
    if name not in OH_CONFIGS:
        raise ConfigError(f"unknown Oh et al. configuration {name!r}; known: {', '.join(OH_CONFIGS)}")
    return OH_CONFIGS[name](gamma)


# --------------------------------------------------------------------------------------------------
# The training distribution
# --------------------------------------------------------------------------------------------------

def _connected(free: np.ndarray, start: tuple[int, int]) -> bool:
    """Whether every free cell is reachable from ``start`` (4-neighbour flood fill)."""
    H, W = free.shape
    seen = np.zeros_like(free)
    stack = [start]
    seen[start] = True
    while stack:
        r, c = stack.pop()
        for dr, dc in _MOVES[:4]:
            rr, cc = r + dr, c + dc
            if 0 <= rr < H and 0 <= cc < W and free[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                stack.append((rr, cc))
    return bool(seen[free].all())


def random_config(seed: int, *, shape: tuple[int, int] = (6, 6), n_objects: int = 3, n_walls: int = 6,
                  gamma: float = 0.99, max_tries: int = 1000) -> GridConfig:
    """A configuration drawn from the training distribution (fixed shape and object count, so that
    configurations of one call signature stack for ``vmap``):

    * rewards: object 0 ~ U[0, 1], the others ~ U[-1, 1] (at least one non-negative object);
    * p_terminate ~ log-uniform on [1e-2, 1], p_respawn ~ log-uniform on [1e-3, 1e-1], per object;
    * walls: ``n_walls`` distinct cells uniformly, redrawn until the free cells are connected;
    * start cell and object cells: distinct free cells, uniformly.

    The reward, termination and respawn laws are groove's ``small``/``medium``/``all`` distributions
    (``uniform_first_pos``, ``log_uniform``); groove also draws the grid size and object count, and
    does not check connectivity. The thesis's own training distribution is not given (L10617-10621)."""
    H, W = shape
    if n_objects < 0 or n_walls < 0 or H * W - n_walls < n_objects + 1:
        raise ConfigError(f"a {H} x {W} grid with {n_walls} walls has no room for {n_objects} objects and the agent")
    rng = np.random.default_rng(seed)
    for _ in range(max_tries):
        walls = np.zeros(H * W, dtype=bool)
        walls[rng.choice(H * W, size=n_walls, replace=False)] = True
        walls = walls.reshape(H, W)
        free = np.flatnonzero(~walls.ravel())
        picks = rng.choice(free, size=n_objects + 1, replace=False)
        start = divmod(int(picks[0]), W)
        if _connected(~walls, start):
            break
    else:
        raise ConfigError(f"no connected layout found in {max_tries} draws; use fewer walls")
    reward = np.concatenate([rng.uniform(0.0, 1.0, 1), rng.uniform(-1.0, 1.0, max(n_objects - 1, 0))])[:n_objects]
    log_unif = lambda lo, hi: np.exp(rng.uniform(math.log(lo), math.log(hi), n_objects))  # noqa: E731
    p_term, p_resp = log_unif(1e-2, 1.0), log_unif(1e-3, 1e-1)
    objs = tuple(_obj(divmod(int(c), W), reward[i], p_term[i], p_resp[i]) for i, c in enumerate(picks[1:]))
    return GridConfig((H, W), objs, walls, start, gamma, f"random-{seed}")
