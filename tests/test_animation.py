"""Animated GIFs: frame count, pixel size, byte-for-byte reproducibility and the robot outline."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from formation_lib.studies.experiments import formation_run
from formation_lib.viz.animation import _frames, _scene, frame_indices, robot_outline, write_gif
from formation_lib.viz.plotting import draw_robot


@pytest.fixture(scope="module")
def run():
    # 2 s of the paper's formation with an initial error: three robots that move visibly
    return formation_run((0.0, -0.5, 0.0), controller="kanayama", t_final=2.0,
                         record_every=50, engine="numba")  # the frames are tested, not an engine


def test_gif_has_the_expected_frames_size_and_timing(run, tmp_path):
    path = write_gif(run, tmp_path / "run.gif", fps=10, duration=3.0, size_in=3.0, dpi=50)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 30  # fps * duration
        assert im.size == (150, 150)  # size_in * dpi pixels square
        assert im.info["duration"] == 100  # 1000 / fps ms, a whole number of centiseconds
        im.seek(0)
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert not np.array_equal(first, last), "the robots must move between first and last frame"


def test_same_result_gives_the_same_bytes(run, tmp_path):
    a = write_gif(run, tmp_path / "a.gif", fps=8, duration=1.0, dpi=40)
    b = write_gif(run, tmp_path / "b.gif", fps=8, duration=1.0, dpi=40)
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("ghosts,trail,size_in,dpi", [
    (True, None, 2.0, 40),  # a small plot: trails under the legend in every frame
    (False, 0.5, 4.0, 20),  # a large one: nothing near the legend (it comes from a background)
])
def test_blitted_frames_have_the_pixels_of_a_full_redraw(run, ghosts, trail, size_in, dpi):
    # write_gif draws the static background once and only the moving artists per frame; that
    # is a shortcut only if every frame equals the figure redrawn whole (a moving artist below
    # a static one, e.g. a body under the grid, or a trail drawn over the legend, breaks it)
    frames = frame_indices(len(run.time), 6)
    kw = dict(params=None, trail=trail, ghosts=ghosts, title="t", size_in=size_in, dpi=dpi,
              margin=1.0)
    blitted = _frames(*_scene(run, list(run.names), frames, **kw), len(frames))
    redrawn = _frames(*_scene(run, list(run.names), frames, **kw), len(frames), blit=False)
    for j, (a, b) in enumerate(zip(blitted, redrawn, strict=True)):
        assert np.array_equal(np.asarray(a), np.asarray(b)), f"frame {j} differs"
    assert not np.array_equal(np.asarray(blitted[0]), np.asarray(blitted[-1]))


def test_no_partial_file_is_left_behind(run, tmp_path):
    write_gif(run, tmp_path / "only.gif", fps=5, duration=1.0, dpi=30)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["only.gif"]


def test_outline_is_the_one_draw_robot_draws():
    pose = (1.0, -2.0, 0.7)
    fig, ax = plt.subplots()
    draw_robot(ax, pose)
    body, wheels = robot_outline(pose)
    np.testing.assert_allclose(ax.patches[0].get_xy()[:3], body, atol=1e-12)
    drawn = [np.column_stack(line.get_data()) for line in ax.lines]
    np.testing.assert_allclose(drawn, wheels, atol=1e-12)
    plt.close(fig)


def test_frames_span_the_run():
    idx = frame_indices(101, 5)
    assert idx.tolist() == [0, 25, 50, 75, 100]
    assert frame_indices(3, 6).tolist() == [0, 0, 1, 1, 2, 2]  # repeats keep real time


@pytest.mark.parametrize("kwargs,match", [(dict(path="x.png"), "gif"), (dict(fps=0), "fps"),
                                          (dict(duration=-1.0), "duration"),
                                          (dict(dpi=0), "dpi")])
def test_bad_arguments_name_the_parameter(run, tmp_path, kwargs, match):
    path = tmp_path / kwargs.pop("path", "ok.gif")
    with pytest.raises(ValueError, match=match):
        write_gif(run, path, **kwargs)
