"""The studies' chunks: a run split into parts and merged is the run itself (the
cluster path runs in tests/integration/test_dask_cluster.py)."""

from __future__ import annotations

import pytest

from ballplate_control.compensator import default_params
from ballplate_sim.uncertainty import sample_xi
from ballplate_studies.distributed import merge, run_sets_on
from ballplate_studies.robustness import ControllerSet, run_sets

P = default_params(2, feedforward=True, integral_rate=1.0)
ADAPTING = P.replace(adaptation="kappa", adapt_rate=5e4, adapt_dead_zone_m=0.001)
SETS = [ControllerSet("a", "consecutive", P, P),
        ControllerSet("b", "consecutive", P.replace(kappa=8.0), P.replace(kappa=8.0)),
        ControllerSet("c", "consecutive", ADAPTING, ADAPTING)]
FIELDS = ("stable", "rms_mm", "max_mm", "jitter_mrad", "saturation_share", "on_plate",
          "error_trace", "kappa_ratio_range")


def test_chunks_merged_in_plant_order_are_the_whole_run():
    plants = sample_xi(3, 5)
    whole = run_sets(SETS, plants, 6.0, trace=True)
    parts = [run_sets(SETS, plants[i:i + 2], 6.0, trace=True) for i in (0, 2, 4)]
    for j, res in enumerate(whole):
        merged = merge([p[j] for p in parts], wall_s=1.5)
        assert merged.name == res.name and merged.variants == res.variants
        for field in FIELDS:
            assert getattr(merged, field).tobytes() == getattr(res, field).tobytes(), field
        assert merged.wall_s == 1.5
        assert merged.plant_seconds == sum(p[j].plant_seconds for p in parts)


def test_without_a_scheduler_it_is_run_sets_here():
    plants = sample_xi(3, 3)
    here = run_sets_on(SETS, plants, 6.0)
    direct = run_sets(SETS, plants, 6.0)
    for a, b in zip(here, direct, strict=True):
        assert a.rms_mm.tobytes() == b.rms_mm.tobytes()
    with pytest.raises(ValueError, match="chunk"):
        run_sets_on(SETS, plants, 6.0, scheduler="tcp://127.0.0.1:1", chunk=0)
