"""Watching a policy: evaluation summaries with confidence intervals, and videos of episodes.

``evaluate_policy`` is :func:`shiftrl.evaluation.evaluate` plus the 95% bootstrap CIs of
:func:`shiftrl.report.mean_ci`; ``render_policy`` records ``rgb_array`` frames of whole episodes and writes a GIF
(Pillow, through imageio) or an MP4 (the ffmpeg binary that the ``imageio-ffmpeg`` wheel ships — no system
package). For the gridworld, every frame also shows the path walked so far on the layout.

Both write nothing but their output file, atomically: a GIF is encoded in memory, an MP4 into a temp file in the
target's directory; either is moved into place with ``os.replace`` only when complete.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shiftrl._io import atomic_path, atomic_write_bytes
from shiftrl.data.collect import Policy
from shiftrl.evaluation import EvalResult, evaluate

__all__ = ["VIDEO_SUFFIXES", "PolicyEvaluation", "episode_frames", "evaluate_policy", "render_policy", "write_video"]

VIDEO_SUFFIXES = (".gif", ".mp4")
"""Video formats :func:`write_video` writes, by file suffix."""

_PATH_COLOUR = np.array([250, 170, 150], dtype=np.float64)
"""Tint of gridworld cells already visited in the episode (the agent itself is drawn by the env, in red)."""


@dataclass(frozen=True)
class PolicyEvaluation:
    """Mean and 95% bootstrap CI ``(mean, low, high)`` of the per-episode outcomes of :func:`evaluate_policy`."""

    episodes: int
    """Episodes evaluated."""
    seed: int
    """Seed of the evaluation's generator (episode reset seeds)."""
    episode_return: tuple[float, float, float]
    """Undiscounted return per episode."""
    episode_length: tuple[float, float, float]
    """Steps per episode."""
    crash_rate: tuple[float, float, float]
    """Share of episodes with at least one collision (``info[collision_key]``)."""
    result: EvalResult
    """The per-episode arrays."""

    def as_dict(self) -> dict[str, Any]:
        """JSON-able: ``{"return": {"mean", "low", "high"}, ...}`` (an undefined CI — one episode — is None)."""

        def ci(t: tuple[float, float, float]) -> dict[str, float | None]:
            return {k: (None if np.isnan(v) else float(v)) for k, v in zip(("mean", "low", "high"), t, strict=True)}

        return {
            "episodes": self.episodes,
            "seed": self.seed,
            "return": ci(self.episode_return),
            "episode_length": ci(self.episode_length),
            "crash_rate": ci(self.crash_rate),
        }


def evaluate_policy(
    env: Any, policy: Policy, episodes: int, seed: int, collision_key: str = "collision"
) -> PolicyEvaluation:
    """Run ``episodes`` full episodes of ``policy`` from ``np.random.default_rng(seed)`` and summarise them."""
    from shiftrl.report import mean_ci

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes <= 0:
        raise ValueError(f"--episodes: expected a positive integer, got {episodes!r}")
    result = evaluate(env, policy, episodes, np.random.default_rng(seed), collision_key=collision_key)
    return PolicyEvaluation(
        episodes=episodes,
        seed=seed,
        episode_return=mean_ci(result.returns),
        episode_length=mean_ci(result.lengths.astype(np.float64)),
        crash_rate=mean_ci((result.collisions > 0).astype(np.float64)),
        result=result,
    )


def _gridworld(env: Any) -> Any:
    from shiftrl.envs.gridworld import GridWorld

    inner = getattr(env, "unwrapped", env)
    return inner if isinstance(inner, GridWorld) else None


def episode_frames(
    env: Any, policy: Policy, seed: int, episodes: int = 1, max_frames: int = 2000
) -> tuple[list[np.ndarray], list[float]]:
    """``rgb_array`` frames of ``episodes`` episodes of ``policy`` (reset seeds from ``seed``), and their returns.

    ``env`` must have been made with ``render_mode="rgb_array"``. At most ``max_frames`` frames are kept.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes <= 0:
        raise ValueError(f"--episodes: expected a positive integer, got {episodes!r}")
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("render: the environment must be made with render_mode='rgb_array'")
    grid = _gridworld(env)
    rng = np.random.default_rng(seed)
    frames: list[np.ndarray] = []
    returns: list[float] = []
    for _ in range(episodes):
        obs, _ = env.reset(seed=int(rng.integers(0, 2**31 - 1)))
        visited: set[tuple[int, int]] = set()
        total, done = 0.0, False
        while True:
            if grid is not None:
                visited.add(grid.cell)
            if len(frames) < max_frames:
                frames.append(_frame(env, grid, visited))
            if done:
                break
            action = np.asarray(policy(np.asarray(obs)[None]))[0]
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = bool(terminated or truncated)
        returns.append(total)
    return frames, returns


def _frame(env: Any, grid: Any, visited: set[tuple[int, int]]) -> np.ndarray:
    image = env.render()
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"render: the environment returned no rgb_array frame (got {type(image).__name__})")
    frame = np.array(image[:, :, :3], dtype=np.uint8)
    if grid is not None:  # the path so far: tint every visited cell but the agent's own (drawn by the env)
        px = grid.cell_pixels
        for row, col in visited - {grid.cell}:
            block = frame[row * px : (row + 1) * px, col * px : (col + 1) * px].astype(np.float64)
            frame[row * px : (row + 1) * px, col * px : (col + 1) * px] = (0.35 * block + 0.65 * _PATH_COLOUR).astype(
                np.uint8
            )
    return frame


def write_video(path: str | os.PathLike[str], frames: list[np.ndarray], fps: float) -> Path:
    """Write ``frames`` as a GIF or MP4 (by suffix), atomically. Needs ``shiftrl[video]`` (imageio)."""
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"--out: {target}: expected a .gif or .mp4 file name")
    if not frames:
        raise ValueError("render: no frames to write")
    if not fps > 0:
        raise ValueError(f"--fps: expected a positive number, got {fps}")
    try:
        import imageio.v2 as imageio
        import imageio.v3 as iio
    except ImportError:
        raise ValueError("render: needs imageio: pip install 'shiftrl[video]'") from None
    if suffix == ".gif":
        buffer = io.BytesIO()
        # Pillow's GIF writer: duration per frame in milliseconds; loop=0 repeats forever.
        iio.imwrite(buffer, np.stack(frames), extension=".gif", plugin="pillow", duration=1000.0 / fps, loop=0)
        return atomic_write_bytes(target, buffer.getvalue())
    with atomic_path(target, suffix=".mp4") as tmp:
        # H.264 wants sides divisible by 16: pad instead of letting imageio rescale (and blur) the frames.
        padded: list[Any] = [_pad16(f) for f in frames]
        imageio.mimwrite(tmp, padded, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1)
    return target


def _pad16(frame: np.ndarray) -> np.ndarray:
    h, w = frame.shape[:2]
    return np.pad(frame, ((0, -h % 16), (0, -w % 16), (0, 0)), mode="edge")


def render_policy(
    env: Any,
    policy: Policy,
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    episodes: int = 1,
    fps: float | None = None,
    max_frames: int = 2000,
) -> tuple[Path, list[float]]:
    """Record ``episodes`` episodes of ``policy`` in ``env`` (``render_mode="rgb_array"``) to ``out``.

    ``fps`` defaults to the environment's ``metadata["render_fps"]`` (else 15). Returns the file and the returns.
    """
    if Path(out).suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"--out: {out}: expected a .gif or .mp4 file name")
    frames, returns = episode_frames(env, policy, seed, episodes, max_frames)
    rate = float(fps if fps is not None else (getattr(env, "metadata", {}) or {}).get("render_fps") or 15)
    return write_video(out, frames, rate), returns
