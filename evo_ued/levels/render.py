"""Level pictures with MiniGrid's own tile renderer, contact sheets of many levels, atomic PNG writes."""

from __future__ import annotations

import math
import os
import tempfile
from typing import BinaryIO, Callable, Sequence

import numpy as np

from evo_ued.levels.level import Level

__all__ = ["to_grid", "render_level", "render_grid", "save_png"]

_BACKGROUND = 255  # white around and between levels, so black MiniGrid floor stays distinguishable
_LABEL_COLOR = (0, 0, 0)
_LINE_H = 12  # one line of Pillow's built-in bitmap font


def to_grid(level: Level):
    """The level as a ``minigrid.core.grid.Grid`` of Wall, Lava and Goal objects (the agent is not an object)."""
    from minigrid.core.grid import Grid
    from minigrid.core.world_object import Goal, Lava, Wall

    grid = Grid(level.width, level.height)
    for y, x in np.argwhere(level.walls):
        grid.set(int(x), int(y), Wall())
    for y, x in np.argwhere(level.lava):
        grid.set(int(x), int(y), Lava())
    grid.set(*level.goal, Goal())
    return grid


def check_tile(tile_size: int) -> int:
    if isinstance(tile_size, bool) or not isinstance(tile_size, (int, np.integer)) or not 2 <= tile_size <= 256:
        raise ValueError(f"tile_size must be an int in [2, 256], got {tile_size!r}")
    return int(tile_size)


def render_level(level: Level, tile_size: int = 16) -> np.ndarray:
    """uint8 RGB ``[H*tile, W*tile, 3]``: the level drawn by MiniGrid, agent triangle included."""
    tile_size = check_tile(tile_size)
    return to_grid(level).render(tile_size, level.agent, level.agent_dir)


def _label_image(text: str, width: int, height: int) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, height), (_BACKGROUND,) * 3)
    draw = ImageDraw.Draw(img)
    # Pillow's built-in bitmap font; clip long labels rather than overflow into the neighbour.
    while text and draw.textlength(text) > width:
        text = text[:-1]
    draw.text((0, 0), text, fill=_LABEL_COLOR)
    return np.asarray(img)


GRID_TILE = 16  # px a cell in contact sheets: walls, goal and the agent's direction stay readable


def _caption_image(text: str, width: int) -> np.ndarray:
    """``text`` word-wrapped to ``width`` px in Pillow's bitmap font, one 12 px line per row."""
    from PIL import Image, ImageDraw

    draw = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    lines: list[str] = []
    for word in text.split():
        if lines and draw.textlength(f"{lines[-1]} {word}") <= width:
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(word)
    return np.concatenate([_label_image(line, width, _LINE_H) for line in lines or [""]])


def render_grid(levels: Sequence[Level], ncols: int | None = None, tile_size: int = GRID_TILE,
                labels: Sequence[str] | None = None, caption: str | None = None) -> np.ndarray:
    """Many levels in one uint8 RGB image: a row-major table of equal slots separated by a gap.

    Each slot is as large as the largest level; smaller levels sit at the slot's top-left. With
    ``labels`` (one per level) a text line is drawn above each level; ``caption`` (e.g. what the
    labels are) is word-wrapped across the top of the image.
    """
    levels = list(levels)
    if not levels:
        raise ValueError("render_grid needs at least one level")
    tile_size = check_tile(tile_size)
    n = len(levels)
    if ncols is None:
        ncols = math.ceil(math.sqrt(n))
    if isinstance(ncols, bool) or not isinstance(ncols, (int, np.integer)) or ncols < 1:
        raise ValueError(f"ncols must be a positive int, got {ncols!r}")
    ncols = min(int(ncols), n)
    nrows = math.ceil(n / ncols)
    if labels is not None:
        labels = [str(s) for s in labels]
        if len(labels) != n:
            raise ValueError(f"labels has {len(labels)} entries for {n} levels; give one label per level")
    gap = max(2, tile_size // 2)
    label_h = _LINE_H if labels is not None else 0
    slot_w = max(lv.width for lv in levels) * tile_size
    slot_h = max(lv.height for lv in levels) * tile_size + label_h
    out = np.full((gap + nrows * (slot_h + gap), gap + ncols * (slot_w + gap), 3), _BACKGROUND, dtype=np.uint8)
    for i, lv in enumerate(levels):
        r, c = divmod(i, ncols)
        y0 = gap + r * (slot_h + gap)
        x0 = gap + c * (slot_w + gap)
        if labels is not None:
            out[y0:y0 + label_h, x0:x0 + slot_w] = _label_image(labels[i], slot_w, label_h)
        img = render_level(lv, tile_size)
        out[y0 + label_h:y0 + label_h + img.shape[0], x0:x0 + img.shape[1]] = img
    if caption:
        head = _caption_image(caption, out.shape[1] - 2 * gap)
        band = np.full((head.shape[0] + gap, out.shape[1], 3), _BACKGROUND, dtype=np.uint8)
        band[gap:, gap:gap + head.shape[1]] = head
        out = np.concatenate([band, out])
    return out


def write_picture(path: str | os.PathLike, suffix: str, write: Callable[[BinaryIO], None]) -> str:
    """``write(file)`` into a temp file beside ``path``, then rename it there (atomic); ValueError
    when ``path``'s folder does not exist. Returns the path."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"{path}: folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; a picture is for sharing
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_png(array: np.ndarray, path: str | os.PathLike) -> str:
    """Write a uint8 RGB ``[H, W, 3]`` (or grey ``[H, W]``) array as PNG; atomic (temp file + rename)."""
    from PIL import Image

    arr = np.asarray(array)
    if arr.dtype != np.uint8 or not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)) or arr.size == 0:
        raise ValueError(f"save_png needs a non-empty uint8 array [H, W, 3] or [H, W], got {arr.dtype} {arr.shape}")
    return write_picture(path, ".png", lambda fh: Image.fromarray(arr).save(fh, format="PNG"))
