"""`flightctl bench --service-overhead`'s flight: track-A's closed circuit, long enough for the
whole measurement (track-A itself ends after 12 s and the rest would be hover)."""

import numpy as np
import yaml

from flightctl import load_scenario
from flightctl.config import CONFIG_DIR
from flightctl.service.bench import CIRCUIT, loop_scenario


def test_the_bench_scenario_flies_track_a_s_circuit_for_the_whole_duration(tmp_path):
    sc = load_scenario(loop_scenario(60.0, tmp_path / "circuit.yaml"))
    track_a = load_scenario("track-A")
    assert sc.duration_s >= 62.0
    assert sc.vehicle == track_a.vehicle and sc.controller == track_a.controller
    np.testing.assert_array_equal(sc.waypoints[:len(CIRCUIT)], track_a.waypoints[:len(CIRCUIT)])
    lap_m = sum(float(np.linalg.norm(np.subtract(b, a)))
                for a, b in zip(CIRCUIT, CIRCUIT[1:] + CIRCUIT[:1], strict=True))
    t = np.linspace(0.0, sc.duration_s - lap_m, 400)
    here, there = sc.reference(t)[0], sc.reference(t + lap_m / sc.speed_m_s)[0]
    np.testing.assert_allclose(here, there, atol=1e-9)          # one lap later, same place
    speed = np.linalg.norm(sc.reference(np.array([sc.duration_s - 1.0]))[1])
    assert abs(speed - track_a.speed_m_s) < 1e-9                # still moving at the end


def test_service_config_is_checked_before_flying_and_only_with_service_overhead(tmp_path,
                                                                               capsys):
    from flightctl.cli import main

    bad = tmp_path / "bad.yaml"
    cfg = yaml.safe_load(open(CONFIG_DIR / "flightctl.yaml"))
    cfg["realtime"]["sched_fifo_priority"] = 120
    bad.write_text(yaml.safe_dump(cfg))
    assert main(["bench", "--service-overhead", "5", "--service-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "realtime.sched_fifo_priority" in err and "120" in err
    assert main(["bench", "--timer-probe", "50", "--service-config", str(bad)]) == 2
    assert "--service-config: only with --service-overhead" in capsys.readouterr().err
