"""CPU time per control cycle of whole nominal flights, with and without the envelope rows.

CPU time (time.process_time) instead of wall time: on a machine shared with other jobs the
wall time of a cycle measures the other jobs; the CPU time measures the work. Flights
alternate (with, without, with, ...) so that both see the same conditions.

Usage: python docs/results/envelope/cpu_cost.py SCENARIO KIND [REPEAT]
"""

import sys
import time

import numpy as np

import flightctl
from sitl.closed_loop import fly


def cpu_ms_per_cycle(sc, kind: str, envelope: bool) -> float:
    c = flightctl.make_controller(kind, sc, envelope=envelope)
    start = time.process_time()
    res = fly(sc, c)
    return (time.process_time() - start) * 1e3 / len(res.t)


def main(name: str, kind: str, repeat: int) -> None:
    sc = flightctl.load_scenario(name)
    cpu_ms_per_cycle(sc, kind, True)            # compile / load once
    on, off = [], []
    for _ in range(repeat):
        on.append(cpu_ms_per_cycle(sc, kind, True))
        off.append(cpu_ms_per_cycle(sc, kind, False))
    print(f"{name} {kind}: CPU ms per cycle (whole loop: controller + plant), median of "
          f"{repeat}: envelope {np.median(on):.3f}, no envelope {np.median(off):.3f}, "
          f"ratio {np.median(on) / np.median(off):.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 3)
