"""Gridworld source/target domains of the paper's toy example (§5.1, Figure 1, Table 1).

A domain is an ASCII layout — ``#`` obstacle, ``.`` free, ``S`` start, ``G`` goal — and source and target
are the same :class:`GridWorld` class with different layouts, so the *only* difference between the two MDPs
is the dynamics (which moves are blocked), exactly the dynamics-shift setting of §3.

Rewards follow §5.1: −0.1 on every step, +10 on the step that reaches ``G`` (the episode terminates there),
truncation after 500 steps, so an agent that never arrives scores 500 × −0.1 = −50. A move into ``#`` or off
the grid leaves the agent in place and is a *collision* (``info["collision"]``), the unsafe action that
Table 1 counts.

Built-in pairs (:func:`builtin_layout`, files in ``layouts/``)::

    paper      Figure 1 in spirit: the source-optimal gap is walled up in the target, a target-only gap
               is shorter (17 steps, 8.3), the gap common to both is longest (27 steps, 7.3 = DARC ceiling).
    detour     small shift: the target adds a wall on the source-optimal path; the detour is common to both,
               so the common-path return equals the target optimum (DARC's coverage assumption holds).
    disjoint   no path is free in both domains (common-path return −50): reward correction alone cannot
               find the target goal; only new target data can.
    maze       12×12 serpentine: source-only door (33 steps), target-only doors (15), common route (55).
    comb       21×33: a corridor from S with dead-end teeth above and below (a random walk spends its 500 steps
               in the teeth), so 10k uniformly random target transitions never reach the target-only opening
               at the end of the 14th tooth (checked for seeds 0–39, tests/test_gridworld.py); source-only
               shaft (32 steps, 6.8), target-only opening (44, 5.6), common shaft at the far end (52, 4.8).

The ceilings (:func:`optimal_return`, :func:`common_path_return`) are exact, by breadth-first search.
"""

from __future__ import annotations

import functools
import math
import textwrap
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ACTION_DELTAS",
    "ACTION_NAMES",
    "BUILTIN_LAYOUTS",
    "MAX_CELLS",
    "Cell",
    "GridWorld",
    "GridWorldConfig",
    "Layout",
    "ShortestPathPolicy",
    "builtin_layout",
    "cell_of",
    "common_layout",
    "common_path_return",
    "distance_to_goal",
    "episode_return",
    "greedy_actions",
    "load_layout",
    "one_hot_cells",
    "optimal_return",
    "parse_layout",
    "resolve_layout",
    "shortest_path",
    "transition_table",
]

MAX_CELLS = 4096
"""Largest H·W a layout may have. The observation is a float32 one-hot of H·W entries and a dataset stores two per
transition (s and s'): 100k source transitions of a 64×64 grid already take 3.3 GB."""

Cell = tuple[int, int]
"""A grid cell as ``(row, col)``, row 0 at the top."""

OBSTACLE, FREE, START, GOAL = "#", ".", "S", "G"
_ALLOWED = (OBSTACLE, FREE, START, GOAL)

ACTION_NAMES: tuple[str, ...] = ("up", "down", "left", "right")
"""Action ``i`` moves the agent in direction ``ACTION_NAMES[i]``."""

ACTION_DELTAS: NDArray[np.int64] = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)
"""(4, 2) ``(drow, dcol)`` of each action, in :data:`ACTION_NAMES` order."""
ACTION_DELTAS.setflags(write=False)

BUILTIN_LAYOUTS: tuple[str, ...] = ("paper", "detour", "disjoint", "maze", "comb")
"""Names accepted by :func:`builtin_layout` (each a ``(source, target)`` pair of layout files)."""

_DOMAINS = ("source", "target")


# --------------------------------------------------------------------------------------------------------
# Layouts
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """An immutable, validated gridworld map. Build it with :func:`parse_layout`; ``str(layout)`` is its text."""

    grid: tuple[str, ...]
    """The rows of the map, top to bottom, each a string over ``#``, ``.``, ``S``, ``G``."""
    height: int
    """Number of rows H."""
    width: int
    """Number of columns W (the one-hot observation has H·W entries)."""
    start: Cell
    """The ``S`` cell, where every episode begins."""
    goal: Cell
    """The ``G`` cell; reaching it terminates the episode with the goal reward."""

    def __post_init__(self) -> None:
        # Direct construction must not bypass the parser's guarantees: re-parse and compare.
        if not isinstance(self.grid, tuple) or not all(isinstance(row, str) for row in self.grid):
            raise TypeError(f"Layout.grid must be a tuple of str, got {type(self.grid).__name__}")
        parsed = _parse_rows(self.grid)
        if (self.height, self.width, self.start, self.goal) != parsed:
            raise ValueError(
                f"Layout: fields (height, width, start, goal) = {(self.height, self.width, self.start, self.goal)} "
                f"disagree with the grid, which gives {parsed}"
            )

    @functools.cached_property
    def obstacle_mask(self) -> NDArray[np.bool_]:
        """(H, W) read-only bool array, True on ``#`` cells."""
        mask = np.array([[ch == OBSTACLE for ch in row] for row in self.grid], dtype=bool).reshape(
            self.height, self.width
        )
        mask.setflags(write=False)
        return mask

    @functools.cached_property
    def free_mask(self) -> NDArray[np.bool_]:
        """(H, W) read-only bool array, True on cells the agent can stand on (``.``, ``S``, ``G``)."""
        mask = ~self.obstacle_mask
        mask.setflags(write=False)
        return mask

    @property
    def n_cells(self) -> int:
        """H·W, the length of a one-hot observation."""
        return self.height * self.width

    def index(self, cell: Cell) -> int:
        """Flat index ``row * W + col`` of ``cell`` (its position in the one-hot observation)."""
        row, col = cell
        if not (0 <= row < self.height and 0 <= col < self.width):
            raise ValueError(f"Layout.index: cell {cell} is outside the {self.height}x{self.width} grid")
        return row * self.width + col

    def __str__(self) -> str:
        return "\n".join(self.grid)

    def __repr__(self) -> str:
        header = f"Layout({self.height}x{self.width}, start={self.start}, goal={self.goal})"
        return header + "\n" + textwrap.indent(str(self), "  ")


def _cells_text(cells: list[Cell]) -> str:
    """``(0, 3)``, ``(0, 3) and (4, 4)``, ``(0, 3), (1, 1) and (4, 4)``."""
    parts = [str(cell) for cell in cells]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def _parse_rows(rows: tuple[str, ...]) -> tuple[int, int, Cell, Cell]:
    """Validate ``rows`` and return ``(height, width, start, goal)``; the first problem in reading order wins."""
    if not rows:
        raise ValueError("layout: empty")
    width = len(rows[0])
    allowed = ", ".join(repr(ch) for ch in _ALLOWED)
    found: dict[str, list[Cell]] = {START: [], GOAL: []}
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            if ch not in _ALLOWED:
                raise ValueError(f"layout: unknown character {ch!r} at row {r}, col {c} (allowed: {allowed})")
            if ch in found:
                found[ch].append((r, c))
        if len(row) != width:
            raise ValueError(f"layout: row {r} has {len(row)} cells, expected {width}")
    if len(rows) * width > MAX_CELLS:
        raise ValueError(
            f"layout: {len(rows)}x{width} = {len(rows) * width} cells; the one-hot observation allows at most "
            f"MAX_CELLS = {MAX_CELLS}"
        )
    for ch in (START, GOAL):
        cells = found[ch]
        if not cells:
            raise ValueError(f"layout: no {ch!r} found")
        if len(cells) > 1:
            raise ValueError(f"layout: {len(cells)} {ch!r} cells at {_cells_text(cells)}; expected exactly 1")
    return len(rows), width, found[START][0], found[GOAL][0]


def parse_layout(text: str) -> Layout:
    """Parse an ASCII map into a :class:`Layout`.

    Common indentation (as in a triple-quoted string), trailing whitespace and leading/trailing blank lines
    are ignored; anything else is part of the map. Rows and columns in error messages count from 0.

    Raises:
        ValueError: ``layout: empty``; ``layout: unknown character 'x' at row 2, col 5 (allowed: ...)``;
            ``layout: row 3 has 7 cells, expected 8``; ``layout: no 'S' found``;
            ``layout: 2 'G' cells at (0, 3) and (4, 4); expected exactly 1``.
    """
    if not isinstance(text, str):
        raise TypeError(f"parse_layout: text must be str, got {type(text).__name__}")
    lines = [line.rstrip() for line in textwrap.dedent(text).splitlines()]
    while lines and not lines[0]:
        lines.pop(0)
    while lines and not lines[-1]:
        lines.pop()
    rows = tuple(lines)
    height, width, start, goal = _parse_rows(rows)
    return Layout(grid=rows, height=height, width=width, start=start, goal=goal)


def load_layout(path: str | Path) -> Layout:
    """Read and parse a layout file; parse errors are prefixed with the path."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        return parse_layout(text)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


@functools.cache
def builtin_layout(name: str) -> tuple[Layout, Layout]:
    """The ``(source, target)`` pair of the built-in layout ``name`` (one of :data:`BUILTIN_LAYOUTS`)."""
    if name not in BUILTIN_LAYOUTS:
        raise ValueError(f"unknown builtin layout {name!r}; expected one of {', '.join(BUILTIN_LAYOUTS)}")
    folder = resources.files("shiftrl.envs") / "layouts"
    source, target = (
        parse_layout((folder / f"{name}_{domain}.txt").read_text(encoding="utf-8")) for domain in _DOMAINS
    )
    return source, target


def resolve_layout(spec: Layout | str) -> Layout:
    """A :class:`Layout` from a Layout, layout text (``"S.#\\n..G"``) or a builtin ``"name:source|target"``.

    A string is layout text when it spans several lines or uses only map characters; otherwise it must be a
    builtin reference such as ``"paper:target"``.
    """
    if isinstance(spec, Layout):
        return spec
    if not isinstance(spec, str):
        raise TypeError(f"layout must be a Layout or str, got {type(spec).__name__}")
    stripped = spec.strip()
    if "\n" in stripped or (stripped and set(stripped) <= set(_ALLOWED)):
        return parse_layout(spec)
    name, sep, domain = stripped.partition(":")
    if not sep or domain not in _DOMAINS:
        raise ValueError(
            f"layout {spec!r} is neither layout text nor a builtin 'NAME:source' / 'NAME:target' "
            f"(NAME one of {', '.join(BUILTIN_LAYOUTS)})"
        )
    source, target = builtin_layout(name)
    return source if domain == "source" else target


def common_layout(source: Layout, target: Layout) -> Layout:
    """The layout whose free cells are free in *both* domains (obstacles = union).

    A move between two such cells has the same outcome in both domains, so paths in this layout are exactly
    the paths a source-only learner with a perfect dynamics correction (DARC) can trust.
    """
    _check_pair(source, target)
    rows = tuple(
        "".join(OBSTACLE if (a == OBSTACLE or b == OBSTACLE) else a for a, b in zip(row_s, row_t, strict=True))
        for row_s, row_t in zip(source.grid, target.grid, strict=True)
    )
    return Layout(grid=rows, height=source.height, width=source.width, start=source.start, goal=source.goal)


def _check_pair(source: Layout, target: Layout) -> None:
    for field in ("height", "width", "start", "goal"):
        a, b = getattr(source, field), getattr(target, field)
        if a != b:
            raise ValueError(f"source and target layouts differ in {field}: {a} vs {b}")


# --------------------------------------------------------------------------------------------------------
# Exact ceilings by breadth-first search
# --------------------------------------------------------------------------------------------------------


def _bfs(free: NDArray[np.bool_], root: Cell) -> tuple[dict[Cell, Cell | None], dict[Cell, int]]:
    """Breadth-first tree from ``root`` over free cells: ``(parent, depth)`` per reached cell.

    Neighbours are visited in action order, so the tree (and every path read from it) is deterministic.
    """
    height, width = free.shape
    parents: dict[Cell, Cell | None] = {root: None}
    depth = {root: 0}
    queue = deque([root])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ACTION_DELTAS.tolist():
            nxt = (r + dr, c + dc)
            if 0 <= nxt[0] < height and 0 <= nxt[1] < width and free[nxt] and nxt not in parents:
                parents[nxt] = (r, c)
                depth[nxt] = depth[(r, c)] + 1
                queue.append(nxt)
    return parents, depth


def shortest_path(layout: Layout) -> list[Cell] | None:
    """A shortest start→goal path as cells (both ends included; ``len - 1`` steps), or None if unreachable."""
    parents, _ = _bfs(np.asarray(layout.free_mask), layout.start)
    if layout.goal not in parents:
        return None
    path = [layout.goal]
    while (parent := parents[path[-1]]) is not None:
        path.append(parent)
    return path[::-1]


def distance_to_goal(layout: Layout) -> NDArray[np.int64]:
    """(H, W) number of steps from each cell to the goal; −1 on obstacles and cells that cannot reach it."""
    # Moves are reversible between free cells, so BFS from the goal gives every cell's distance to it.
    _, depth = _bfs(np.asarray(layout.free_mask), layout.goal)
    dist = np.full((layout.height, layout.width), -1, dtype=np.int64)
    for cell, steps in depth.items():
        dist[cell] = steps
    return dist


def episode_return(
    n_steps: int | None, step_penalty: float = -0.1, goal_reward: float = 10.0, max_steps: int = 500
) -> float:
    """Undiscounted return of reaching the goal on step ``n_steps`` (§5.1).

    ``goal_reward + step_penalty · n_steps``; an agent that does not arrive within ``max_steps`` (``n_steps``
    None or larger) collects ``step_penalty · max_steps`` (−50 with the paper's numbers).
    """
    if n_steps is None or n_steps > max_steps:
        return step_penalty * max_steps
    if n_steps < 0:
        raise ValueError(f"episode_return: n_steps must be >= 0, got {n_steps}")
    return goal_reward + step_penalty * n_steps


def optimal_return(
    layout: Layout, step_penalty: float = -0.1, goal_reward: float = 10.0, max_steps: int = 500
) -> float:
    """Best achievable return in ``layout`` (the ceiling reported beside Table 1); −50 if G is unreachable."""
    path = shortest_path(layout)
    return episode_return(None if path is None else len(path) - 1, step_penalty, goal_reward, max_steps)


def common_path_return(
    source: Layout,
    target: Layout,
    step_penalty: float = -0.1,
    goal_reward: float = 10.0,
    max_steps: int = 500,
) -> float:
    """Best return on paths free in both layouts — the "DARC ceiling" (7.3 for ``paper``)."""
    return optimal_return(common_layout(source, target), step_penalty, goal_reward, max_steps)


def greedy_actions(layout: Layout) -> NDArray[np.int64]:
    """(H·W,) an optimal action per cell index (lowest action id among ties); −1 where G is unreachable/at G."""
    dist = distance_to_goal(layout)
    next_index, _ = transition_table(layout)  # (H·W, 4)
    flat = dist.reshape(-1)
    # A move is optimal iff it lands on a cell one step closer to the goal (collisions stay: never closer).
    good = (flat[next_index] == flat[:, None] - 1) & (flat[:, None] > 0)  # (H·W, 4)
    return np.where(good.any(axis=1), good.argmax(axis=1), -1).astype(np.int64)


def transition_table(layout: Layout) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The deterministic dynamics: ``next_index[i, a]`` and ``collision[i, a]``, both (H·W, 4).

    Rows are indexed by flat cell index (obstacle rows included, as if the agent stood there).
    """
    rows, cols = np.divmod(np.arange(layout.n_cells), layout.width)  # (H·W,) each
    nr = rows[:, None] + ACTION_DELTAS[None, :, 0]  # (H·W, 4)
    nc = cols[:, None] + ACTION_DELTAS[None, :, 1]
    inside = (nr >= 0) & (nr < layout.height) & (nc >= 0) & (nc < layout.width)
    free = np.asarray(layout.free_mask)
    lands_free = np.zeros_like(inside)
    lands_free[inside] = free[nr[inside], nc[inside]]
    collision = ~lands_free
    next_index = np.where(collision, (rows * layout.width + cols)[:, None], nr * layout.width + nc)
    return next_index.astype(np.int64), collision


# --------------------------------------------------------------------------------------------------------
# Observations
# --------------------------------------------------------------------------------------------------------


def cell_of(observations: NDArray[Any], width: int) -> NDArray[np.int64]:
    """(N, 2) ``(row, col)`` of each one-hot observation in ``observations`` (N, H·W); vectorised."""
    obs = np.asarray(observations)
    if obs.ndim != 2:
        raise ValueError(f"cell_of: observations must be 2-D (N, H*W), got shape {obs.shape}")
    if not isinstance(width, int | np.integer) or width <= 0 or obs.shape[1] % width != 0:
        raise ValueError(f"cell_of: width must be a positive divisor of {obs.shape[1]}, got {width}")
    hot = obs == 1
    not_one_hot = (hot.sum(axis=1) != 1) | ((obs != 0).sum(axis=1) != 1)
    if not_one_hot.any():
        bad = int(np.flatnonzero(not_one_hot)[0])
        raise ValueError(f"cell_of: observations[{bad}] is not one-hot (nonzeros: {np.flatnonzero(obs[bad])})")
    index = hot.argmax(axis=1)
    return np.stack(np.divmod(index, width), axis=1).astype(np.int64)


def one_hot_cells(cells: NDArray[Any], height: int, width: int) -> NDArray[np.float32]:
    """(N, H·W) float32 one-hot observations of ``cells`` (N, 2); the inverse of :func:`cell_of`."""
    cells = np.asarray(cells)
    if cells.ndim != 2 or cells.shape[1] != 2:
        raise ValueError(f"one_hot_cells: cells must have shape (N, 2), got {cells.shape}")
    outside = (cells[:, 0] < 0) | (cells[:, 0] >= height) | (cells[:, 1] < 0) | (cells[:, 1] >= width)
    if outside.any():
        bad = int(np.flatnonzero(outside)[0])
        raise ValueError(
            f"one_hot_cells: cells[{bad}] = {tuple(cells[bad].tolist())} is outside the {height}x{width} grid"
        )
    obs = np.zeros((len(cells), height * width), dtype=np.float32)
    obs[np.arange(len(cells)), cells[:, 0] * width + cells[:, 1]] = 1.0
    return obs


class ShortestPathPolicy:
    """Batched policy acting optimally in ``layout`` (ties: lowest action id), ε-random with an explicit rng.

    With the source layout it is the "expert" that a source dataset can be collected with; rolled out in the
    target it shows the transfer problem (it walks into the wall that closed its route).
    """

    def __init__(self, layout: Layout, epsilon: float = 0.0, rng: np.random.Generator | None = None) -> None:
        if not (0.0 <= epsilon <= 1.0):
            raise ValueError(f"ShortestPathPolicy: epsilon must be in [0, 1], got {epsilon}")
        if epsilon > 0.0 and rng is None:
            raise ValueError("ShortestPathPolicy: epsilon > 0 needs an explicit rng")
        self.layout = layout
        self.epsilon = float(epsilon)
        self._rng = rng
        # Cells with no way to the goal (and G itself) act "up": any fixed action would do.
        self._actions = np.maximum(greedy_actions(layout), 0)

    def __call__(self, observations: NDArray[Any]) -> NDArray[np.int64]:
        obs = np.asarray(observations)
        if obs.ndim != 2 or obs.shape[1] != self.layout.n_cells:
            raise ValueError(
                f"ShortestPathPolicy: observations must have shape (B, {self.layout.n_cells}), got {obs.shape}"
            )
        actions: NDArray[np.int64] = self._actions[obs.argmax(axis=1)]
        if self.epsilon > 0.0:
            assert self._rng is not None
            explore = self._rng.random(len(actions)) < self.epsilon
            random_actions = self._rng.integers(0, 4, size=len(actions), dtype=np.int64)
            actions = np.where(explore, random_actions, actions)
        return actions


# --------------------------------------------------------------------------------------------------------
# The environment
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GridWorldConfig:
    """Parameters of one gridworld domain (§5.1)."""

    layout: str = "paper:target"
    """Builtin 'NAME:source' / 'NAME:target' (NAME in paper, detour, disjoint, maze, comb) or the layout text itself."""
    max_steps: int = 500
    """Episode truncates after this many steps (§5.1: 500)."""
    step_penalty: float = -0.1
    """Reward added on every step (§5.1: -0.1, so never arriving scores -50)."""
    goal_reward: float = 10.0
    """Extra reward on the step that reaches G, which terminates the episode (§5.1: +10)."""

    def __post_init__(self) -> None:
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"GridWorldConfig.max_steps must be an int >= 1, got {self.max_steps!r}")
        for name in ("step_penalty", "goal_reward"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"GridWorldConfig.{name} must be a finite number, got {value!r}")
        resolve_layout(self.layout)  # raises the precise layout error now, not at env construction


_COLOURS: dict[str, tuple[int, int, int]] = {
    FREE: (245, 245, 245),
    OBSTACLE: (60, 60, 60),
    START: (170, 200, 240),
    GOAL: (90, 190, 90),
}
_AGENT_COLOUR = (220, 50, 50)


class GridWorld(gym.Env[NDArray[np.float32], np.int64]):
    """Deterministic tabular gridworld; observation = float32 one-hot of the agent's cell, shape (H·W,).

    Actions: 0 up, 1 down, 2 left, 3 right. ``info`` carries ``cell`` ``(row, col)`` and ``collision`` (True
    when the move hit ``#`` or the border and the agent stayed; False on reset) at every step.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}  # noqa: RUF012 (gym.Env API)
    cell_pixels: ClassVar[int] = 16
    """Side of one grid cell in ``rgb_array`` renders."""

    def __init__(
        self,
        layout: Layout | str = "paper:target",
        max_steps: int = 500,
        step_penalty: float = -0.1,
        goal_reward: float = 10.0,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        self.layout = resolve_layout(layout)
        self.config = GridWorldConfig(
            layout=layout if isinstance(layout, str) else str(layout),
            max_steps=max_steps,
            step_penalty=step_penalty,
            goal_reward=goal_reward,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"GridWorld: render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        n = self.layout.n_cells
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(4)
        self._next_index, self._collision = transition_table(self.layout)
        self._goal_index = self.layout.index(self.layout.goal)
        self._index = self.layout.index(self.layout.start)
        self._steps = 0
        self._done = True  # step() before reset() is an error

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The constructor's defaults as a plain dict (HighwayEnv style)."""
        return asdict(GridWorldConfig())

    @property
    def cell(self) -> Cell:
        """The agent's current ``(row, col)``."""
        row, col = divmod(self._index, self.layout.width)
        return row, col

    def _observation(self) -> NDArray[np.float32]:
        obs = np.zeros(self.layout.n_cells, dtype=np.float32)
        obs[self._index] = 1.0
        return obs

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)  # the dynamics are deterministic; this only seeds self.np_random
        self._index = self.layout.index(self.layout.start)
        self._steps = 0
        self._done = False
        return self._observation(), {"cell": self.cell, "collision": False}

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("GridWorld.step: the episode is over (or never began); call reset() first")
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, bool) or not isinstance(action, int | np.integer) or not 0 <= action < 4:
            raise ValueError(f"GridWorld.step: action must be an int in [0, 4), got {action!r}")
        collision = bool(self._collision[self._index, action])
        self._index = int(self._next_index[self._index, action])
        self._steps += 1
        terminated = self._index == self._goal_index
        truncated = not terminated and self._steps >= self.config.max_steps
        self._done = terminated or truncated
        reward = self.config.step_penalty + (self.config.goal_reward if terminated else 0.0)
        return self._observation(), float(reward), terminated, truncated, {"cell": self.cell, "collision": collision}

    def render(self) -> Any:  # type: ignore[override]
        """``rgb_array``: (H·16, W·16, 3) uint8 image; ``ansi``: the map with ``A`` at the agent; else None."""
        if self.render_mode == "ansi":
            rows = [list(row) for row in self.layout.grid]
            row, col = self.cell
            rows[row][col] = "A"
            return "\n".join("".join(r) for r in rows) + "\n"
        if self.render_mode == "rgb_array":
            chars = np.array([list(row) for row in self.layout.grid])  # (H, W) of one-char strings
            image = np.zeros((self.layout.height, self.layout.width, 3), dtype=np.uint8)
            for ch, colour in _COLOURS.items():
                image[chars == ch] = colour
            image[self.cell] = _AGENT_COLOUR
            px = self.cell_pixels
            return np.repeat(np.repeat(image, px, axis=0), px, axis=1)  # (H·px, W·px, 3)
        return None
