"""E8 (uavtrack.experiments.e8_safety): evaluations with and without the filter, resumable,
summarised."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uavtrack import evaluation
from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.experiments.e8_safety import PAST_RANGE, e8_grid, fly, slug, subjects, summarise
from uavtrack.safety import SafetyConfig, SafetyFilter

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_the_grid_is_e5s_plus_the_rows_past_the_training_ranges():
    from uavtrack.experiments.e5_robustness import condition_grid

    grid = e8_grid()
    assert list(grid) == [*condition_grid(), *PAST_RANGE]
    assert grid["target 32 m/s"] == {"target_speed": 32.0}
    assert len({slug(name) for name in grid}) == len(grid)  # one file name per condition
    assert slug("noise 3 m/2°") == "noise-3-m-2deg" and slug("pretrained:field") == "field"


def test_each_evaluation_is_written_once_as_evaluate_flies_it(tmp_path):
    pursuit = next(s for s in subjects() if s.label == "pursuit (raw)")
    grid = {"6 obstacles": PAST_RANGE["6 obstacles"]}
    written = list(fly(tmp_path, 1, SafetyConfig(margin=5.0), grid, [pursuit], progress=False))
    assert [p.name for p in written] == ["pursuit-raw--6-obstacles--off.json",
                                         "pursuit-raw--6-obstacles--on.json"]
    cfg = world_config("obstacles", num_obstacles=6)
    seeds = evaluation.test_seeds(5)  # one agent: five times the episodes
    for path, shield in zip(written, (None, SafetyFilter.for_world(cfg, SafetyConfig(margin=5.0))),
                            strict=True):
        saved = json.loads(path.read_text())
        flown = evaluation.evaluate(PursuitGuidance(cfg), cfg, 1, seeds, shield=shield)
        direct = flown.agent_means()
        assert saved["test_seeds"] == {"first": seeds[0], "count": 5}
        for metric, values in direct.items():
            np.testing.assert_array_equal(saved["per_agent"][metric], values)
        assert ("safety" in saved) == (shield is not None)
    assert json.loads(written[1].read_text())["safety"]["margin"] == 5.0
    before = [p.stat().st_mtime_ns for p in written]
    assert list(fly(tmp_path, 1, None, grid, [pursuit], progress=False)) == []  # resumed
    assert [p.stat().st_mtime_ns for p in written] == before
    made = summarise(tmp_path, {"pursuit (raw)": "pursuit guidance"})
    assert {p.name for p in made} == {"table.md", "table.csv", "heatmap.png", "e8.json"}
    table = (tmp_path / "table.md").read_text()
    assert "| pursuit (raw) | 6 obstacles | off |" in table
    assert "| pursuit (raw) | 6 obstacles | on |" in table
    record = json.loads((tmp_path / "e8.json").read_text())
    on = record["results"]["pursuit (raw)"]["6 obstacles"]["on"]
    assert on["collided"]["mean"] == json.loads(written[1].read_text())["per_agent"]["collided"][0]
    assert (tmp_path / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("extra", [["--seeds", "3"], ["--ray"], ["--cpus", "2"]])
def test_reproduce_e8_refuses_training_options(tmp_path, capsys, extra):
    assert main(["reproduce", "e8", "--out", str(tmp_path), *extra]) == 2
    assert "e8" in capsys.readouterr().err
    assert not (tmp_path / "e8").exists()


def test_reproduce_e8_reads_the_filter_from_config_and_refuses_bad_values(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[safety]\nhorizon = 0\n")
    assert main(["reproduce", "e8", "--out", str(tmp_path), "--config", str(bad)]) == 2
    assert "SafetyConfig.horizon" in capsys.readouterr().err
    assert main(["reproduce", "e1", "--out", str(tmp_path), "--config", str(bad)]) == 2
    assert "--config goes with e8" in capsys.readouterr().err
