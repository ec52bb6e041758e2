"""Read a campaign's runs.csv and plot one figure: success rate against payload.

    python examples/plot_campaign.py [CAMPAIGN_DIR] [OUT.png]

Default: the committed aperture campaign docs/results/aperture-N25-Qv0.05. Needs the
`campaign` extra (matplotlib). One row of runs.csv is one flight; `mp` is the payload error
in kg, `success` 1 or 0; `run` is "nominal", "example" or a grid point.
"""

import csv
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    camp = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs/results/aperture-N25-Qv0.05"
    out = Path(sys.argv[2]) if len(sys.argv) > 2 else Path("success_vs_payload.png")
    with open(camp / "runs.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["run"] not in ("nominal", "example")]
    tally = defaultdict(lambda: [0, 0])                  # (controller, mp) -> [ok, runs]
    for r in rows:
        key = (r["controller"], round(float(r["mp"]), 6))
        tally[key][0] += r["success"] == "1"
        tally[key][1] += 1
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for kind in sorted({k for k, _ in tally}):
        mps = sorted(mp for k, mp in tally if k == kind)
        rates = [100 * tally[kind, mp][0] / tally[kind, mp][1] for mp in mps]
        ax.plot(mps, rates, "o-", label=kind)
    ax.set_xlabel("payload error m_p [kg]")
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(0, 105)
    ax.set_title(f"{camp.name}: {len(rows)} grid runs")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out} from {len(rows)} runs of {camp / 'runs.csv'}")


if __name__ == "__main__":
    main()
