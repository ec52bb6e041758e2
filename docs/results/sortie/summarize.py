"""Tables of docs/results/sortie from the outcomes there: `python docs/results/sortie/summarize.py`.

sorties/*.json (run_sorties.sh: two-process SITL, judged by the plant) and
step_responses.json (python -m sitl.step_response) -> summary.md."""

import json
from pathlib import Path

from flightctl import load_scenario

HERE = Path(__file__).resolve().parent


def num(value, form: str = "{:.3f}") -> str:
    return "-" if value is None else form.format(value)


def sorties() -> list[str]:
    rows = ["| scenario | controller | dp | outcome | touchdown vz m/s | vh m/s | tilt deg | "
            "takeoff overshoot m | mission RMSE m | airborne RMSE m | ratio |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for f in sorted((HERE / "sorties").glob("*-ground.json")):
        scenario, rest = f.stem.split("-", 1) if not f.stem.startswith("track-A") else (
            "track-A", f.stem[len("track-A-"):])
        kind, case, _ = rest.rsplit("-", 2)
        g = json.loads(f.read_text())
        air_path = f.with_name(f.name.replace("-ground.json", "-air.json"))
        air = json.loads(air_path.read_text()) if air_path.exists() else {}
        td = g.get("touchdown") or {}
        top = g.get("takeoff_max_height_m")
        start_z = float(load_scenario(scenario).start[2])   # the takeoff height
        over = "-" if top is None or start_z is None else f"{max(top - start_z, 0):.3f}"
        rm, ra = g.get("rmse_to_reference_m"), air.get("rmse_to_reference_m")
        ratio = f"{rm / ra:.3f}" if rm and ra else "-"
        rows.append(f"| {scenario} | {kind} | {case} | {g['outcome']} | "
                    f"{num(td.get('vertical_speed_m_s'))} | "
                    f"{num(td.get('horizontal_speed_m_s'))} | {num(td.get('tilt_deg'), '{:.2f}')}"
                    f" | {over} | {num(rm, '{:.4f}')} | {num(ra, '{:.4f}')} | {ratio} |")
    return rows


def steps() -> list[str]:
    path = HERE / "step_responses.json"
    if not path.exists():
        return ["(not measured)"]
    rows = ["| controller | dp | step | rise s (10-90 %) | overshoot % | settling s (5 %) |"
            " QP failures |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in json.loads(path.read_text()):
        dp = "Fig. 5" if any(r["dp"]) else "0"
        step = {"x": "x +1 m", "y": "y +1 m", "z": "z +1 m", "yaw": "yaw +90 deg"}[r["axis"]]
        rows.append(f"| {r['controller']} | {dp} | {step} | {num(r['rise_s'], '{:.2f}')} | "
                    f"{num(r['overshoot_pct'], '{:.1f}')} | {num(r['settling_s'], '{:.2f}')} | "
                    f"{r['solver_failures']} |")
    return rows


def main() -> None:
    text = "\n".join([
        "# Whole sorties and OFFBOARD steps (issue 15)", "",
        "## Sorties, two-process SITL (lockstep), judged by the plant", "",
        "`sh docs/results/sortie/run_sorties.sh`: `flightctl sitl --ground-start --with-serve"
        " --serve-controller K --lockstep [--dp 0.02 -0.02 0 0.05]` (the service flies "
        "`--sortie`: idle 1 s, take off at 0.5 m/s, hold 1 s, the mission, hold 1 s, land "
        "at 0.3 m/s, disarm), and the same flight started in the air (`-air`, the RMSE "
        "baseline). The mission RMSE is the plant's against the scenario in time from the "
        "mission's start; the touchdown is the plant's truth at first contact.", "",
        *sorties(), "",
        "## OFFBOARD step responses (in process, the service's phase machine)", "",
        "`python -m sitl.step_response --json docs/results/sortie/step_responses.json`: "
        "take off to 1 m, hold at (0, 0, 1), at t = 6 s a 10 Hz setpoint stream stepping "
        "one axis; rise, overshoot and settling from the plant's true state.", "",
        *steps(), ""])
    (HERE / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
