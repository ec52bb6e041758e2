"""The A/B sitting's figures as a markdown table: python table.py AB_DIR"""

import glob
import json
import os
import re
import sys

rows = []
for f in sorted(glob.glob(os.path.join(sys.argv[1], "*_[0-9].txt"))):
    text = open(f).read()
    def fig(key, text=text):
        m = re.search(key + r"\s+median ([\d.]+) p99 ([\d.]+)", text)
        return f"{m.group(1)} / {m.group(2)}" if m else "?"
    load = re.search(r"load average: ([\d.]+)", text).group(1)
    head = re.search(r"(\d+) controller cycles of (\d+) periods", text)
    early = " (ended early)" if "ENDED EARLY" in text else ""
    probe = re.search(r"lateness median [\d.]+ p99 ([\d.]+)", text)
    counts = f[:-4] + ".counts"
    c = json.load(open(counts)) if os.path.exists(counts) else None
    taken = (f"{c['accepted']} + {c.get('corrected', 0)} of "
             f"{c['accepted'] + c['rejected_primal'] + c['rejected_dual']}" if c else "-")
    rows.append((os.path.basename(f)[:-4], load, fig("receive-to-send ms:"),
                 fig("of which feedback ms:"), fig("controller ms:"),
                 fig("service overhead ms:"), probe.group(1) if probe else "?",
                 f"{head.group(1)}{early}" if head else "?", taken))
print("| run | load (1 min) | receive-to-send ms med / p99 | feedback ms med / p99 | "
      "controller ms med / p99 | overhead ms med / p99 | timer probe p99 ms | cycles | "
      "map: accepted + corrected by the feedback steps, of solves |")
print("|" + "---|" * 9)
for r in sorted(rows, key=lambda r: (r[0].rstrip("0123456789_"), r[0])):
    print("| " + " | ".join(r) + " |")
