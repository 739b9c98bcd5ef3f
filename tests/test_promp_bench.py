"""bench promp: a small run of both fits, the table and the JSON."""

from __future__ import annotations

import json

import numpy as np

from hrc.bench import promp


def test_demonstrations_vary_and_are_smooth():
    demos = promp.demonstrations(4, 300, 7, seed=1)
    assert len({len(d) for d in demos}) > 1  # unequal lengths: nothing is padded
    assert all(np.max(np.abs(np.diff(d, axis=0))) < 0.02 for d in demos)


def test_small_run_reports_both_methods():
    r = promp.run(n=4, steps=300, mp_budget_mb=50)
    ours = r["rows"][0]
    assert ours["rms_rad"] <= 0.002 and ours["peak_mb"] < 100
    table = promp.format_table(r)
    assert "hrc closed form" in table
    assert json.loads(promp.to_json(r))["demos"] == 4
    if "wall_ms" in r["rows"][1]:  # movement_primitives installed (bench extra)
        assert r["rows"][1]["rms_rad"] < 0.05
