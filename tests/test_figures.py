"""What the pictures and reports say: the world picture's legend, the quick report's note, the
sweep heatmap's text colours."""

from __future__ import annotations

import numpy as np
import pytest

from uavtrack import UAVTrackingEnv

pytestmark = pytest.mark.usefixtures("cli_torch_state")


# ------------------------------------------------------------------------------- pictures
def test_every_mark_of_the_world_picture_has_a_legend_entry():
    from uavtrack.env.render import draw_world, new_figure

    env = UAVTrackingEnv(task="obstacles")
    env.reset(seed=0)
    track = np.array([env.world.uav[0], env.world.uav[0]])
    target = np.array([env.world.target[0], env.world.target[0]])
    _, ax = new_figure()
    draw_world(ax, track, target, env.world.obstacles[0], eligible_distance=20.0)
    _, labels = ax.get_legend_handles_labels()
    assert labels == ["obstacle", "target", "UAV", "start", "target at the end", "D_e = 20 m"]


def test_the_quick_report_says_it_is_not_what_the_targets_measure():
    from uavtrack.experiments.report import targets_note
    from uavtrack.train.curriculum import load_curriculum, preset_path

    note = targets_note(load_curriculum(preset_path("quick")))
    assert "not the measurement the targets are for" in note[0]
    assert "40 + 40 + 200 episodes with 2 seed(s)" in note[0]
    assert targets_note(load_curriculum(preset_path("curriculum"))) == []


def test_sweep_heatmap_numbers_are_black_on_light_cells_and_white_on_dark() -> None:
    from matplotlib.figure import Figure

    from uavtrack.sweep.results import draw_heatmap

    rows = [{"a": a, "b": b, "return_mean": float(v)}
            for (a, b), v in {(1, 1): 0.0, (2, 1): 1.0, (1, 2): 9.0, (2, 2): 10.0}.items()]
    ax = Figure().subplots()
    draw_heatmap(ax, rows, ("a", "b"), "return")
    colours = {t.get_text(): t.get_color() for t in ax.texts}
    assert colours == {"0": "white", "1": "white", "9": "black", "10": "black"}
