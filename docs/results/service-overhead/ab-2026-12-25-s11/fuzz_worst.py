"""What the worst cycles of a fuzz run (docs/results/service-fuzz/fuzz.py with FUZZ_KEEP_LOG=1)
spent their time on, against the median cycle: work, receive, feedback, preparation, the
rest (the service's own), QP iterations, whether the controller was (re)initialised, and
where in the flight they fell.

    python fuzz_worst.py OUT_DIR [N]
"""
import json
import sys

import numpy as np

out = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 5
rows = [json.loads(line) for line in open(f"{out}/serve.jsonl")]
armed = [r for r in rows if "k" in r and r.get("armed")]
work = np.array([r["work_ms"] for r in armed])
med = float(np.median(work))


def rest(r):
    return r["work_ms"] - (r.get("feedback_ms") or 0) - (r.get("preparation_ms") or 0)


print(f"{len(armed)} armed cycles; work median {med:.3f} ms, max {work.max():.3f} "
      f"(ratio {work.max() / med:.2f}); cycles over 3x median {int((work > 3 * med).sum())}")
for key, f in (("receive_ms", lambda r: r.get("receive_ms") or 0.0),
               ("feedback_ms", lambda r: r.get("feedback_ms") or 0.0),
               ("preparation_ms", lambda r: r.get("preparation_ms") or 0.0),
               ("service (work - feedback - preparation)", rest)):
    v = np.array([f(r) for r in armed])
    print(f"  {key:42s} median {np.median(v):.3f} p99 {np.percentile(v, 99):.3f} "
          f"max {v.max():.3f}")
first_k = armed[0]["k"]
print(f"worst {n} (k counted from the first armed cycle, {first_k}):")
for i in np.argsort(work)[::-1][:n]:
    r = armed[i]
    print(f"  k {r['k'] - first_k:5d}: work {r['work_ms']:.3f} = receive "
          f"{r.get('receive_ms', 0):.3f}"
          f" + feedback {r.get('feedback_ms') or 0:.3f} + preparation "
          f"{r.get('preparation_ms') or 0:.3f} + other {rest(r) - (r.get('receive_ms') or 0):.3f};"
          f" qp {r.get('qp_status')} it {r.get('qp_iterations')}; reinitialised "
          f"{r.get('reinitialised')}; mode {r.get('mode')}; phase {r.get('phase')}")
