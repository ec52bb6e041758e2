"""Campaign figures from a small real campaign: what they are drawn from, and that a copy
without its series keeps its figures instead of getting empty ones."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from test_campaign import SHORT_APERTURE  # noqa: E402

from flightctl import load_scenario, make_controller  # noqa: E402
from flightctl.campaign.plots import write_plots  # noqa: E402
from flightctl.campaign.store import CampaignStore  # noqa: E402
from flightctl.cli import main  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plots")
    (tmp / "short.yaml").write_text(SHORT_APERTURE)
    out = tmp / "camp"
    assert main(["campaign", "--scenario", str(tmp / "short.yaml"), "--controllers",
                 "mpc,st-mpc", "--grid", "1x1x1x3", "--workers", "1", "--out", str(out),
                 "--progress-interval", "0"]) in (0, 1)
    return tmp, out


def test_example_series_carries_the_tightening_flown(campaign):
    tmp, out = campaign
    store = CampaignStore(out)
    ident = store.load_identity()
    stored = store.series("st-mpc", "example")["rho_stage1"]
    scenario = load_scenario(tmp / "short.yaml")          # a second, independent flight
    res = fly(scenario, make_controller("st-mpc", scenario), dp=ident["example_dp"],
              log_tubes=True)
    np.testing.assert_allclose(stored, res.rho_u[:, 1, :], rtol=1e-9, atol=1e-12)
    assert np.all(stored >= 0) and np.any(stored > 0)
    assert "rho_stage1" not in store.series("mpc", "example") or \
        not np.any(store.series("mpc", "example")["rho_stage1"])


def test_every_figure_is_written_and_kept_without_series(campaign):
    _, out = campaign
    written = write_plots(out)
    names = sorted(p.name for p in written)
    assert names == ["fig4_spread.png", "fig5_example.png", "fig6_deviation.png",
                     "success_rates.png"]
    for p in written:
        assert p.read_bytes()[:8] == PNG
    copy = out.parent / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("series"))
    before = {p.name: p.read_bytes() for p in copy.glob("fig*.png")}
    lines = []
    again = write_plots(copy, log=lines.append)
    assert [p.name for p in again] == ["success_rates.png"]
    assert {p.name: p.read_bytes() for p in copy.glob("fig*.png")} == before
    assert len(lines) == 3 and all("not redrawn" in ln for ln in lines)


def test_summary_csv_says_where_it_came_from(campaign):
    import csv

    import flightctl

    _, out = campaign
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and all(r["flightctl_version"] == flightctl.__version__ for r in rows)
    assert all("numpy " in r["dependencies"] and "rerun-sdk " in r["dependencies"]
               for r in rows)
    ident = CampaignStore(out).load_identity()
    assert all(r["settings_sha256"] == ident["scenario_sha256"] for r in rows)
