"""Loop statistics in bounded memory, and the cycle log rotating by size."""

import json

import numpy as np
import pytest

from flightctl.service.sinks import CycleLogSink
from flightctl.service.stats import CycleRecord, LogHistogram, LoopStats


def test_histogram_quantiles_match_exact_percentiles_within_a_bin():
    rng = np.random.default_rng(1)
    values = rng.lognormal(mean=1.0, sigma=1.2, size=20_000)     # ms, over 4 decades
    hist = LogHistogram()
    for v in values:
        hist.add(float(v))
    for q in (0.5, 0.9, 0.99, 0.999):
        exact = float(np.percentile(values, 100 * q))
        assert hist.quantile(q) == pytest.approx(exact, rel=0.015), q
    assert hist.max == values.max() and hist.count == len(values)
    assert LogHistogram().quantile(0.5) is None


def _record(k, period_s=0.02, work_ms=3.0):
    return CycleRecord(k=k, tick_s=k * period_s + 1e-4 * (k % 7), deadline_s=k * period_s,
                       flight_t_s=k * period_s, mode="nominal", estimate="valid",
                       estimate_age_ms=1.0, latency_ms=1.0 + 0.01 * (k % 50),
                       work_ms=work_ms + 0.001 * (k % 100))


def _footprint(stats):
    return {name: (getattr(v, "counts", v).nbytes if hasattr(getattr(v, "counts", v), "nbytes")
                   else len(v) if hasattr(v, "__len__") else 0)
            for name, v in vars(stats).items()}


def test_loop_stats_memory_does_not_grow_with_cycles():
    # probe 8: RSS grew 0.40 MB/min because every cycle's figures were kept
    stats = LoopStats(0.02, 1.2)
    for k in range(100):
        stats.add(_record(k))
    before = _footprint(stats)
    for k in range(100, 50_000):
        stats.add(_record(k))
    assert _footprint(stats) == before
    s = stats.summary()
    assert s["cycles"] == 50_000
    assert s["work_ms"]["median"] == pytest.approx(3.05, rel=0.02)
    assert s["latency_ms"]["count"] == 50_000
    assert s["period_jitter_ms"]["max"] == pytest.approx(0.6, abs=1e-6)


def test_cycle_log_rotates_by_size_and_keeps_the_backups(tmp_path):
    path = tmp_path / "cycles.jsonl"
    sink = CycleLogSink(str(path), max_bytes=20_000, backups=2)
    n = 1000
    for k in range(n):
        sink.cycle(_record(k), None, None, None)
    sink.summary({"summary": {"cycles": n}})
    sink.close()
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["cycles.jsonl", "cycles.jsonl.1", "cycles.jsonl.2"]
    assert all(f.stat().st_size < 20_000 + 1_000 for f in files)
    assert sink.rotations > 2                               # the oldest were deleted
    ks = [json.loads(line)["k"] for f in reversed(files) for line in f.read_text().splitlines()
          if '"k"' in line]
    assert ks == list(range(n - len(ks), n))                # the newest, in order, no gap
    assert json.loads(path.read_text().splitlines()[-1]) == {"summary": {"cycles": n}}
