"""Map the generated library's static functions (casadi_fN, in callgrind and nm as
<lib>_fN) to the CasADi Function names, for this tree's default joint filter library
(`_compiled` of track-B's vehicle, default iterations and window), with each one's code size.

    python names.py [CALLGRIND_OUT]    (with CALLGRIND_OUT: its top entries, named)
"""
import re
import subprocess
import sys
import tempfile

import casadi as ca

from flightctl.config import EstimationConfig
from flightctl.joint_estimation import joint_update
from flightctl.scenario import load_scenario

cfg = EstimationConfig()
vehicle = load_scenario("track-B").vehicle
with tempfile.TemporaryDirectory() as tmp:
    gen = ca.CodeGenerator("lib.c", {"with_header": False})
    gen.add(joint_update(vehicle, cfg.iterations, cfg.jump_window))
    gen.add(joint_update(vehicle, cfg.iterations, cfg.jump_window, True))
    src_path = gen.generate(tmp + "/")
    src = open(src_path).read()
    subprocess.run(["gcc", "-O3", "-fPIC", "-shared", src_path, "-o", tmp + "/lib.so", "-lm"],
                   check=True)
    nm = subprocess.run(["nm", "-S", "-t", "d", tmp + "/lib.so"], capture_output=True,
                        text=True).stdout
names = {m.group(2): m.group(1) for m in
         re.finditer(r"/\* (\w+):\(.*?\*/\nstatic int casadi_(f\d+)\(", src)}
sizes = {}
for line in nm.splitlines():
    parts = line.split()
    if len(parts) == 4 and parts[2] in "tT":
        m = re.search(r"lib_(f\d+)", parts[3])
        sizes[names.get(m.group(1), parts[3]) if m else parts[3]] = int(parts[1])
print("code bytes by function (largest first):")
for k, v in sorted(sizes.items(), key=lambda kv: -kv[1])[:16]:
    print(f"  {v:7d}  {k}")
if len(sys.argv) > 1:
    out = subprocess.run(["callgrind_annotate", sys.argv[1]], capture_output=True,
                         text=True).stdout
    for line in out.splitlines():
        m = re.search(r"_(f\d+)(\.\w+)*\s", line)
        if m and "joint_estimator" in line:
            line = line.split("???:")[0] + names.get(m.group(1), m.group(1))
        elif "???:" in line:
            line = line.split("[")[0]
        if re.match(r"\s*[\d,]+ \(", line):
            print(line[:110])
