"""Scratch instrumentation (never committed into the service): perf_counter_ns stamps at
the segment ends of `Service.cycle` in a COPY of a tree (a finer split than the ninth
session's `ab-2026-12-24-s9/phases/instrument.py`), dumped as JSON at exit to
$S10_PHASES (per controller cycle: (segment, ns) pairs, then ("fb_ms", us) and
("prep_ms", us): the controller's own timers). Each segment is named after the mark that
ends it.

    python instrument.py TREE_COPY
"""
import sys

p = sys.argv[1] + '/flightctl/service/loop.py'
s = open(p).read()
POLL = ("            self._handle(self.link.poll(POLL_MAX_MESSAGES, NEWEST_ONLY), tick_s, "
        "start_perf)\n")
if POLL in s:
    s = s.replace(POLL, "            _m = self.link.poll(POLL_MAX_MESSAGES, NEWEST_ONLY)\n"
                  "            _T.append(('poll', time.perf_counter_ns()))\n"
                  "            self._handle(_m, tick_s, start_perf)\n")
marks = [
 ("        received_perf = clock.perf_s()\n", "handle"),
 ("        est_ok = estimate is EstimateState.VALID\n", "state"),
 ("        est_ok = estimate is _VALID\n", "state"),
 ("        flight_t = deadline_s - self._arm_tick_s\n", "decision"),
 ("        ctrl = self.controller\n", "phases"),
 ("            x = np.array(tracker.estimate.x)\n", "pre_fb"),
 ("            fb_end_cpu = time.thread_time()\n", "feedback"),
 ("        out = fs.command(u_ctrl if idle_u is None else idle_u, u_reg)\n", "command"),
 ("        u_model, armed = out if out is not None else (None, fs.armed)\n", "encode"),
 ("            sent_perf = clock.perf_s()            # the command is on the wire\n", "send"),
 ("                or self._vehicle_failsafe)\n", "after_send", "        "),
 ("        hb_status, hb_mode = heartbeat_fields(fs.mode)\n", "hb_fields"),
 ("        hb_status, hb_mode, custom_mode = hb[2], hb[3], hb[4]\n", "hb_fields"),
 ("        tracker.consumed()\n", "heartbeat"),
 ("        if ran:\n            ctrl.prepare()\n", "prepare"),
 ("        end_perf = clock.perf_s()\n", "end"),
]
for line, name, *indent in marks:
    if s.count(line) != 1:
        continue           # the other tree's spelling of this mark
    ind = indent[0] if indent else line[:len(line) - len(line.lstrip())]
    s = s.replace(line, line + f"{ind}_T.append(('{name}', time.perf_counter_ns()))\n")
START = "        clock = self.clock\n        start_perf = clock.perf_s()\n"
assert START in s
s = s.replace(START, START.replace(
    "start_perf =", "_T.clear()\n        _T.append(('start', time.perf_counter_ns()))\n"
    "        start_perf ="))
END = "        self._prewarm_in_slack(tick_s, deadline_s, est_ok)\n        return rec\n"
assert END in s
s = s.replace(END, END.replace(
    "        return rec\n",
    "        if ran and rec.flight_t_s is not None:\n"
    "            _ROWS.append([(n, t - _T[i][1]) for i, (n, t) in enumerate(_T[1:])]\n"
    "                         + [('fb_ms', fb_ms * 1e6),\n"
    "                            ('prep_ms', (rec.preparation_ms or 0) * 1e6),\n"
    "                            ('work', (end_perf - start_perf) * 1e9)])\n"
    "        return rec\n"))
s = s.replace("\n@dataclass\nclass ServiceParts", '''
_T: list = []
_ROWS: list = []


def _dump():
    import json
    import os
    out = os.environ.get("S10_PHASES")
    if out and _ROWS:
        with open(out, "w") as f:
            json.dump(_ROWS, f)


import atexit  # noqa: E402

atexit.register(_dump)


@dataclass
class ServiceParts''', 1)
open(p, 'w').write(s)
