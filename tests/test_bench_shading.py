"""The shading bench section (core/bench/shading.py) at the smoke level: every mode is timed
and the shaded error falls with the samples."""

from __future__ import annotations

from dataclasses import replace

from core.bench.config import SMOKE
from core.bench.context import BenchContext
from core.bench.results import to_json
from core.bench.shading import COST_MODES, run


def test_shading_section_times_every_mode_and_measures_error(gl):
    config = replace(SMOKE, table1_size=(32, 32), timing_size=(32, 32), accuracy_size=(16, 16),
                     samples=(16, 256), ceiling_datasets=("orange",), accuracy_scenes=("orange",))
    result = run(BenchContext(config, gl, {}, progress_enabled=False))
    assert result.ok
    (row,) = result.costs
    assert set(row.modes) == set(COST_MODES.values())
    assert row.modes["unshaded"].ratio == 1.0
    assert all(m.frame_ms > 0 for m in row.modes.values())
    for points in result.accuracy.values():
        assert points[0].rmse > points[-1].rmse > 0
    assert to_json(result)["accuracy_dataset"] == "orange"
