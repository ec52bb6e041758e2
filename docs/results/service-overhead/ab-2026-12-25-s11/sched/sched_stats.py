"""Where the service's main thread and the SITL ran, from `perf record -e sched:sched_switch
-e sched:sched_wakeup -e sched:sched_migrate_task -a` during a bench (run.sh), per policy.

    python sched_stats.py TAG.perf TAG.ps

TAG.ps: `ps -eLo pid,tid,cls,rtprio,psr,comm,args` lines of the serve and sitl processes.
Prints, for the serve main thread: its run intervals, how often consecutive ones were on
different CPUs (a migration: the next cycle starts on a cold L1/L2), preemptions
(switched out runnable), and what ran on its CPU while it slept, by task (time-weighted);
for the SITL: how much of its run time was on the CPU serve ran on last."""
import collections
import re
import subprocess
import sys

perf, ps = sys.argv[1], sys.argv[2]
serve = sitl = None
for line in open(ps):
    f = line.split()
    pid, tid = int(f[0]), int(f[1])
    if "serve" in line and pid == tid and serve is None:
        serve = pid
    elif "sitl" in line and pid == tid and "serve" not in line and sitl is None:
        sitl = pid
# the sitl's threads, the serve's other threads
threads = collections.defaultdict(set)
for line in open(ps):
    f = line.split()
    threads[int(f[0])].add(int(f[1]))
sitl_tids = threads.get(sitl, {sitl})
text = subprocess.run(["perf", "script", "-i", perf, "-F", "cpu,time,event,trace"],
                      capture_output=True, text=True).stdout
sw = re.compile(r"\[(\d+)\]\s+([\d.]+):\s+sched:sched_switch:\s+prev_comm=(.*?) prev_pid=(\d+) "
                r"prev_prio=(\d+) prev_state=(\S+) ==> next_comm=(.*?) next_pid=(\d+)")
running = {}      # cpu -> (pid, comm, since)
serve_runs = []   # (cpu, start, end, state at end)
occupancy = collections.Counter()       # on serve's last CPU while serve slept, by task
sitl_on_serve_cpu = sitl_total = 0.0
serve_last_cpu = None
serve_asleep_since = None
for m in sw.finditer(text):
    cpu, t = int(m[1]), float(m[2])
    prev_pid, prev_state, next_pid, next_comm = int(m[4]), m[6], int(m[8]), m[7]
    prev = running.get(cpu)
    if prev is not None:
        pid, comm, since = prev
        dt = t - since
        if pid in sitl_tids:
            sitl_total += dt
            if cpu == serve_last_cpu:
                sitl_on_serve_cpu += dt
        if serve_asleep_since is not None and cpu == serve_last_cpu and pid != serve:
            name = ("sitl" if pid in sitl_tids else "idle" if pid == 0 else
                    "serve (other thread)" if pid in threads.get(serve, ()) else comm)
            occupancy[name] += dt
    if prev_pid == serve:
        start = running.get(cpu, (None, None, t))[2]
        serve_runs.append((cpu, start, t, prev_state))
        serve_last_cpu = cpu
        serve_asleep_since = t
    if next_pid == serve:
        serve_asleep_since = None
    running[cpu] = (next_pid, next_comm, t)
long_runs = [r for r in serve_runs if r[2] - r[1] > 0.002]     # a cycle's work (> 2 ms)
moves = sum(1 for a, b in zip(serve_runs, serve_runs[1:], strict=False) if a[0] != b[0])
preempted = sum(1 for r in serve_runs if r[3].startswith("R"))
cycles_moved = 0
for i, r in enumerate(serve_runs[1:], 1):
    if r[2] - r[1] > 0.002 and serve_runs[i - 1][0] != r[0]:
        cycles_moved += 1
total = sum(occupancy.values())
print(f"serve pid {serve}, sitl pid {sitl} ({len(sitl_tids)} threads)")
print(f"serve run intervals {len(serve_runs)}, of them > 2 ms (cycles) {len(long_runs)}; "
      f"consecutive intervals on different CPUs {moves} ({moves / max(1, len(serve_runs)):.0%}); "
      f"cycles starting on another CPU than the interval before {cycles_moved} "
      f"({cycles_moved / max(1, len(long_runs)):.0%}); "
      f"switched out runnable (preempted) {preempted}")
print("on serve's CPU while it slept (share of the time):")
for name, dt in occupancy.most_common(8):
    print(f"  {name:24s} {dt / total:6.1%}")
print(f"sitl run time on serve's last CPU: {sitl_on_serve_cpu / max(sitl_total, 1e-9):.0%} "
      f"of {sitl_total * 1e3:.0f} ms")
