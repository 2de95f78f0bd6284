"""One episode of a student on one level, recorded pose by pose and drawn as an animated GIF.

The protocol is evaluation's (sampled actions from a seeded generator, the maze's own horizon), so a
GIF shows an episode like the ones `evo-ued eval` counts. Frames are MiniGrid's own tiles: the level
is drawn once and only the agent's cell is redrawn per frame; each frame carries a caption line
(maze, step, return), which also keeps consecutive frames distinct, so a GIF writer that merges
identical frames cannot shorten the animation: an episode of T steps is exactly T + 1 frames.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from evo_ued.levels.heldout import resolve_maze
from evo_ued.levels.level import DIR_VEC, Level
from evo_ued.levels.render import check_tile, to_grid, write_picture

if TYPE_CHECKING:
    from evo_ued.student import Student

__all__ = ["Episode", "record_episode", "episode_frames", "auto_tile", "save_gif", "write_episode_gif"]

CAPTION_H = 26          # two lines of Pillow's 11 px bitmap font
CAPTION_W = 240         # 40 characters: a long maze name and "step 450/450  return 0.000  not solved"
MAX_FRAMES = 2001       # longer episodes (the largest mazes' horizons) are drawn every k-th step
FRAME_MS = 120          # ~8 steps a second: turns stay readable
LAST_FRAME_MS = 1500    # hold the outcome before the loop restarts
_FORWARD = 2            # MiniGrid's actions: 0 left, 1 right, 2 forward; the rest do not move the agent


@dataclass(frozen=True)
class Episode:
    """``poses[i]`` is the agent's (x, y, direction) after ``i`` steps; ``poses[0]`` the start pose."""

    maze: str
    level: Level
    max_steps: int
    poses: list[tuple[int, int, int]] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def ret(self) -> float:
        return float(sum(self.rewards))

    @property
    def solved(self) -> bool:
        return self.ret > 0  # evaluation's criterion

    def summary(self) -> str:
        outcome = "solved" if self.solved else "not solved"
        return f"{self.maze}: {self.steps} steps of {self.max_steps}, return {self.ret:.3f}, {outcome}"


def _next_pose(level: Level, pose: tuple[int, int, int], action: int) -> tuple[int, int, int]:
    """The pose after ``action`` as MiniGrid moves the agent (goal and lava can be entered, walls not).
    Needed for an episode's last step only: the batched env has already reset that agent to its start."""
    x, y, d = pose
    if action == 0:
        return x, y, (d - 1) % 4
    if action == 1:
        return x, y, (d + 1) % 4
    if action == _FORWARD:
        dx, dy = DIR_VEC[d]
        if not level.walls[y + dy, x + dx]:
            return x + dx, y + dy, d
    return pose


def record_episode(student: "Student", level: Level, max_steps: int, see_through_walls: bool = True,
                   reward: str = "minigrid", seed: int = 0, name: str = "level") -> Episode:
    """Play one episode of ``student`` on ``level`` with sampled actions (torch generator ``seed``)."""
    import torch

    from evo_ued.envs import BatchedMaze
    from evo_ued.student.collect import actor_for

    env = BatchedMaze([level], view_size=student.view_size, see_through_walls=see_through_walls,
                      max_steps=max_steps, observation=student.observation, reward=reward)
    obs = env.reset()
    actor = actor_for(student)
    state = student.initial_state(1)
    gen = torch.Generator().manual_seed(int(seed))
    ep = Episode(name, level, max_steps, poses=[(*level.agent, level.agent_dir)])
    with torch.no_grad():
        while True:
            actions, _, _, state = actor.act(torch.from_numpy(obs["image"]), torch.from_numpy(obs["direction"]),
                                             state, generator=gen)
            action = int(actions[0])
            obs, rew, terminated, truncated = env.step(actions.numpy())
            ep.actions.append(action)
            ep.rewards.append(float(rew[0]))
            if terminated[0] or truncated[0]:
                ep.poses.append(_next_pose(level, ep.poses[-1], action))
                return ep
            (x, y), d = env.agent_pos[0], env.agent_dir[0]
            ep.poses.append((int(x), int(y), int(d)))


@functools.lru_cache(maxsize=1)
def _bitmap_font():
    # Pillow's bitmap font: no anti-aliasing (two colours, a small GIF palette) and ~10x faster than FreeType.
    from PIL import ImageFont

    return ImageFont.load_default_imagefont()


def _caption(text: str, width: int) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, CAPTION_H), (255, 255, 255))
    ImageDraw.Draw(img).text((2, 1), text, fill=(0, 0, 0), font=_bitmap_font(), spacing=2)  # clipped at the edge
    return np.asarray(img)


def episode_frames(ep: Episode, tile_size: int = 16) -> list[np.ndarray]:
    """uint8 RGB frames, one per pose (``ep.steps + 1``; every k-th pose past :data:`MAX_FRAMES`): the
    level with the agent, and below it the maze's name and the step, the return so far, the outcome."""
    from minigrid.core.grid import Grid

    tile = check_tile(tile_size)
    grid = to_grid(ep.level)
    background = grid.render(tile, agent_pos=(-1, -1))  # no agent: it is drawn per frame
    width = max(background.shape[1], CAPTION_W)  # a small level still gets a readable caption
    canvas = np.full((background.shape[0], width, 3), 255, dtype=np.uint8)
    canvas[:, :background.shape[1]] = background
    returns = np.concatenate([[0.0], np.cumsum(ep.rewards)])
    stride = -(-ep.steps // (MAX_FRAMES - 1)) if ep.steps >= MAX_FRAMES else 1
    shown = list(range(0, ep.steps + 1, stride))
    if shown[-1] != ep.steps:
        shown.append(ep.steps)
    every = f" (every {stride}th)" if stride > 1 else ""
    frames = []
    for i in shown:
        x, y, d = ep.poses[i]
        img = canvas.copy()
        img[y * tile:(y + 1) * tile, x * tile:(x + 1) * tile] = Grid.render_tile(grid.get(x, y), agent_dir=d,
                                                                                 tile_size=tile)
        outcome = ("  solved" if ep.solved else "  not solved") if i == ep.steps else ""
        text = f"{ep.maze}{every}\nstep {i}/{ep.steps}  return {returns[i]:.3f}{outcome}"
        frames.append(np.concatenate([img, _caption(text, width)], axis=0))
    return frames


def auto_tile(level: Level) -> int:
    """16 px a cell, less for levels over 40 cells across, so a GIF stays within ~640 px."""
    return max(4, min(16, 640 // max(level.width, level.height)))


def save_gif(frames: list[np.ndarray], path: str | os.PathLike, frame_ms: int = FRAME_MS,
             last_ms: int = LAST_FRAME_MS) -> str:
    """Write uint8 RGB frames as a looping GIF with Pillow; atomic (temp file + rename) like PNGs."""
    if not frames:
        raise ValueError("save_gif needs at least one frame")
    images = _paletted(frames)
    durations = [frame_ms] * (len(images) - 1) + [last_ms]
    return write_picture(path, ".gif", lambda fh: images[0].save(fh, format="GIF", save_all=True,
                                                                append_images=images[1:], duration=durations, loop=0))


def _paletted(frames: list[np.ndarray]) -> list:
    """Pillow images in one shared exact palette when the frames have <= 256 colours (MiniGrid's tiles
    and a bitmap caption have a few dozen): Pillow's own per-frame quantisation takes ~4x as long."""
    from PIL import Image

    lut = np.zeros(1 << 24, dtype=np.uint8)
    colors: dict[int, int] = {}
    prev = None
    indexed = []
    for f in frames:
        f = np.asarray(f, dtype=np.uint8)
        codes = (f[..., 0].astype(np.uint32) << 16) | (f[..., 1].astype(np.uint32) << 8) | f[..., 2]
        # Only pixels that changed can bring a new colour: frames differ in the agent's cell and caption.
        fresh = codes if prev is None or prev.shape != codes.shape else codes[codes != prev]
        for c in np.unique(fresh).tolist():
            if c not in colors:
                if len(colors) == 256:
                    return [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
                lut[c] = colors.setdefault(c, len(colors))
        prev = codes
        indexed.append(lut[codes])
    palette = [channel for c in colors for channel in ((c >> 16) & 255, (c >> 8) & 255, c & 255)]
    images = []
    for a in indexed:
        im = Image.fromarray(a, "P")
        im.putpalette(palette)
        images.append(im)
    return images


def write_episode_gif(student: "Student", maze: str, path: str | os.PathLike, seed: int = 0,
                      reward: str = "minigrid", tile_size: int | None = None) -> Episode:
    """Play ``student`` once on the held-out maze (or level file) ``maze`` and write the GIF to ``path``.

    A procedural maze's level is its draw for ``seed``, which also seeds the sampled actions."""
    spec = resolve_maze(maze)
    level = spec.levels(1, seed)[0]
    ep = record_episode(student, level, spec.max_steps, spec.see_through_walls, reward, seed, spec.name)
    save_gif(episode_frames(ep, tile_size or auto_tile(level)), path)
    return ep
