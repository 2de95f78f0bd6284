"""Rendering (parity with MiniGrid's renderer, colours, layout), atomic PNG writes and `show`."""

from __future__ import annotations

import gymnasium
import minigrid  # noqa: F401  (registers MiniGrid-* ids)
import numpy as np
import pytest
from PIL import Image

from evo_ued import Level, LevelError
from evo_ued.levels.heldout import get, level_from_minigrid
from evo_ued.levels.render import render_grid, render_level, save_png, to_grid
from evo_ued.cli.show import show

GREEN, WALL_GREY, BLACK, ORANGE, WHITE = (0, 255, 0), (100, 100, 100), (0, 0, 0), (255, 128, 0), (255, 255, 255)

# 7 wide, 5 tall: walls, lava at (2, 2), goal at (5, 1), agent at (1, 1) facing east.
SMALL = Level.from_text("#######\n#>...G#\n#.L.#.#\n#.....#\n#######\n")


def tile(img: np.ndarray, x: int, y: int, t: int) -> np.ndarray:
    return img[y * t:(y + 1) * t, x * t:(x + 1) * t]


def test_shape_dtype_and_orientation():
    img = render_level(SMALL, tile_size=16)
    assert img.shape == (5 * 16, 7 * 16, 3) and img.dtype == np.uint8
    t = 16
    assert tuple(tile(img, 5, 1, t)[8, 8]) == GREEN  # goal at x=5 (column), y=1 (row)
    assert tuple(tile(img, 1, 5 - 1, t)[8, 8]) == WALL_GREY  # bottom wall
    assert tuple(tile(img, 4, 2, t)[8, 8]) == WALL_GREY  # interior wall at (4, 2)
    assert tuple(tile(img, 3, 3, t)[8, 8]) == BLACK  # floor
    assert tuple(tile(img, 2, 2, t)[4, 4]) == ORANGE  # lava background
    assert not (tile(img, 1, 2, t) == np.array(GREEN)).all(axis=2).any()  # green only where the goal is
    assert (img == np.array(GREEN)).all(axis=2).sum() == (tile(img, 5, 1, t) == np.array(GREEN)).all(axis=2).sum()


def test_agent_triangle_points_where_it_faces():
    t = 32
    red = lambda a: (a[..., 0] > 200) & (a[..., 1] < 50) & (a[..., 2] < 50)  # noqa: E731
    east = tile(render_level(SMALL, t), 1, 1, t)
    assert red(east).any()
    # The triangle's tip (narrow) is on the facing side: more red in the back half than the front half.
    assert red(east[:, : t // 2]).sum() > red(east[:, t // 2:]).sum()
    south = SMALL.copy()
    south.agent_dir = 1
    s = tile(render_level(south, t), 1, 1, t)
    assert red(s[: t // 2]).sum() > red(s[t // 2:]).sum()
    assert not np.array_equal(s, east)


def test_parity_with_minigrid_env_frame():
    env = gymnasium.make("MiniGrid-FourRooms-v0", agent_view_size=5)
    env.reset(seed=3)
    u = env.unwrapped
    lv = level_from_minigrid(u)
    assert np.array_equal(render_level(lv, 8), u.get_frame(highlight=False, tile_size=8))
    assert np.array_equal(to_grid(lv).encode(), u.grid.encode())
    env.close()


def test_bad_tile_size():
    for bad in (0, 1, 2.0, 1000):
        with pytest.raises(ValueError, match="tile_size"):
            render_level(SMALL, bad)  # type: ignore[arg-type]


def test_render_grid_layout():
    a, b, c = Level.empty(5), Level.empty(7, 5), Level.empty(5, 6)
    t, gap = 8, 4
    out = render_grid([a, b, c], ncols=2, tile_size=t)
    slot_w, slot_h = 7 * t, 6 * t
    assert out.shape == (gap + 2 * (slot_h + gap), gap + 2 * (slot_w + gap), 3) and out.dtype == np.uint8
    for i, lv in enumerate((a, b, c)):
        r, col = divmod(i, 2)
        y0, x0 = gap + r * (slot_h + gap), gap + col * (slot_w + gap)
        img = render_level(lv, t)
        assert np.array_equal(out[y0:y0 + img.shape[0], x0:x0 + img.shape[1]], img)
    assert (out[:gap] == 255).all() and (out[:, :gap] == 255).all()
    assert (out[gap + slot_h + gap:, gap + slot_w + gap:] == 255).all()  # the empty 4th slot
    assert (out[gap + 5 * t:gap + slot_h, gap:gap + slot_w] == 255).all()  # under the 5-tall level a
    # Default: ceil(sqrt(n)) columns.
    assert render_grid([a] * 5, tile_size=t).shape == (gap + 2 * (5 * t + gap), gap + 3 * (5 * t + gap), 3)
    assert render_grid([a] * 2, ncols=9, tile_size=t).shape[1] == gap + 2 * (5 * t + gap)


def test_render_grid_labels():
    a = Level.empty(6)
    plain = render_grid([a, a], ncols=2, tile_size=8)
    lab = render_grid([a, a], ncols=2, tile_size=8, labels=["one", "twenty"])
    assert lab.shape[0] == plain.shape[0] + 12 and lab.shape[1] == plain.shape[1]
    strip1, strip2 = lab[4:16, 4:4 + 48], lab[4:16, 4 + 52:4 + 52 + 48]
    assert (strip1 < 128).any() and (strip2 < 128).any()  # dark text drawn
    assert not np.array_equal(strip1, strip2)
    assert np.array_equal(lab[16:16 + 48, 4:52], render_level(a, 8))
    with pytest.raises(ValueError, match="one label per level"):
        render_grid([a, a], labels=["x"])
    with pytest.raises(ValueError, match="at least one level"):
        render_grid([])
    with pytest.raises(ValueError, match="ncols"):
        render_grid([a], ncols=0)


# ----------------------------------------------------------------------------- save_png
def test_save_png_roundtrip(tmp_path):
    img = render_level(SMALL, 8)
    path = tmp_path / "a.png"
    assert save_png(img, path) == str(path)
    assert np.array_equal(np.asarray(Image.open(path).convert("RGB")), img)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]


def test_save_png_failure_leaves_old_file(tmp_path, monkeypatch):
    path = tmp_path / "a.png"
    save_png(render_level(SMALL, 8), path)
    before = path.read_bytes()

    def broken_save(self, fp, *a, **kw):
        fp.write(b"\x89PNG half")
        raise OSError("disk full")

    monkeypatch.setattr(Image.Image, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        save_png(render_level(Level.empty(9), 8), path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]  # no temp file left


def test_save_png_bad_input(tmp_path):
    with pytest.raises(ValueError, match="uint8"):
        save_png(np.zeros((4, 4, 3), dtype=np.float32), tmp_path / "x.png")
    with pytest.raises(ValueError, match="uint8"):
        save_png(np.zeros((4, 4, 4), dtype=np.uint8), tmp_path / "x.png")
    with pytest.raises(ValueError, match="does not exist"):
        save_png(np.zeros((4, 4, 3), dtype=np.uint8), tmp_path / "no" / "x.png")


# ----------------------------------------------------------------------------- show
def test_show_heldout_name(tmp_path):
    out = tmp_path / "sr.png"
    text = show("16rooms", str(out))
    lv = get("SixteenRooms").levels(1, 0)[0]
    lines = text.splitlines()
    assert lines[0] == "name: SixteenRooms (paper: 16Rooms)"
    for expected in ("size: 15x15 (outer wall included)", "interior walls: 46", "lava: 0",
                     "shortest path: 20 moves", f"optimal steps: {lv.optimal_steps()} actions (turns included)",
                     "max_steps: 450", f"optimal return: {1 - 0.9 * lv.optimal_steps() / 450:.4f}",
                     "start: (x=2, y=2) facing east", "goal: (x=12, y=12)", f"image: {out} (240x240 px)"):
        assert expected in lines
    assert Image.open(out).size == (240, 240)


def test_show_file_default_output_and_default_horizon(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.txt").write_text("#####\n#>.G#\n#...#\n#####\n")
    text = show("tiny.txt")
    assert "shortest path: 2 moves" in text and "optimal steps: 2 actions (turns included)" in text
    assert "max_steps: 40 (default 2*W*H: no max_steps header)" in text
    assert f"optimal return: {1 - 0.9 * 2 / 40:.4f}" in text
    assert "image: tiny.png (80x64 px)" in text
    assert Image.open(tmp_path / "tiny.png").size == (80, 64)


def test_show_procedural_uses_seed_zero_and_corridor_candidates(tmp_path):
    lv = get("PerfectMaze").levels(1, 0)[0]
    text = show("PerfectMaze", str(tmp_path / "pm.png"))
    assert f"start: (x={lv.agent[0]}, y={lv.agent[1]}) facing east" in text and "max_steps: 882" in text
    assert f"shortest path: {lv.shortest_path()} moves" in text
    text = show("SmallCorridor", str(tmp_path / "sc.png"))
    assert "goal candidates: 10: 3,6 5,6" in text


def test_show_unsolvable_and_too_long(tmp_path):
    f = tmp_path / "walled.txt"
    f.write_text("#####\n#>#G#\n#.#.#\n#####\n")
    text = show(str(f), str(tmp_path / "w.png"))
    assert "shortest path: unsolvable" in text and "optimal steps: unsolvable" in text
    assert "optimal return: 0.0000" in text
    g = tmp_path / "short.txt"
    g.write_text("max_steps: 2\n######\n#>...#\n#...G#\n######\n")
    text = show(str(g), str(tmp_path / "s.png"))
    assert "optimal return: 0.0000 (optimal steps exceed max_steps)" in text


def test_show_errors(tmp_path):
    with pytest.raises(LevelError, match="neither a held-out maze"):
        show("NoSuchMaze", str(tmp_path / "x.png"))
    f = tmp_path / "bad.txt"
    f.write_text("max_steps: lots\n#####\n#>.G#\n#...#\n#####\n")
    with pytest.raises(LevelError, match="max_steps: 'lots' is not a positive int"):
        show(str(f), str(tmp_path / "bad.png"))
    assert not (tmp_path / "bad.png").exists()
