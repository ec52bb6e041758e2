"""`flightctl campaign --show-run INDEX --rerun save`: one stored run flown again, recorded."""

from rerun.chunk import RrdReader

from flightctl.campaign.store import CampaignStore
from flightctl.cli import main

SHORT_TRACK = """\
kind: tracking
vehicle: iris_sim
controller: tracking_sim
start: [0.0, 0.0, 1.0]
waypoints: [[0, 0, 1], [2, 0, 1.6]]
speed_m_s: 1.0
duration_s: 0.3
"""


def test_show_run_reflies_the_stored_run_into_a_recording(tmp_path):
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SHORT_TRACK)
    out = tmp_path / "campaign"
    assert main(["campaign", "--scenario", str(scenario), "--controllers", "st-mpc",
                 "--grid", "2x1x1x1", "--workers", "1", "--no-plots", "--out", str(out)]) == 0
    rrd = tmp_path / "run.rrd"
    assert main(["campaign", "--out", str(out), "--show-run", "1", "--controllers", "st-mpc",
                 "--rerun", "save", str(rrd)]) == 0
    stored = next(r for r in CampaignStore(out).rows() if str(r["index"]) == "1")
    rows = {}
    for chunk in RrdReader(str(rrd)).stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    assert rows["/world/prediction"] == int(stored["samples"])  # one frame per cycle
    assert "/world/tube" in rows
