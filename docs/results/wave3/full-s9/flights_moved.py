"""max |r_branch - r_base| and |u_branch - u_base| of the flights of flights_moved.sh."""

import json
import sys
from pathlib import Path

import numpy as np

out = Path(sys.argv[1])
for base in sorted(out.glob("*-base.json")):
    branch = base.with_name(base.name.replace("-base.json", "-branch.json"))
    a, b = json.load(open(base)), json.load(open(branch))
    dr = np.abs(np.array(a["r"]) - np.array(b["r"])).max()
    du = np.abs(np.array(a["u"]) - np.array(b["u"])).max()
    print(f"{base.name[:-10]:28s} samples {len(a['r'])}/{len(b['r'])}  max|dr| {dr:.1e} m  "
          f"max|du| {du:.1e}")
