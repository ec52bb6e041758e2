"""A whole sortie in one process: ground start, take off, the mission, land, disarm.

`flightctl sim --ground-start` and `campaign --ground-start` fly this: the same flight
phases as the service (`flightctl.service.phases`, `auto_sortie`: idle, take off to the
scenario's start height, hold, the mission, hold, land) against the plant with its ground
(`sitl.ground`), no network and no clock. The judgement is the plant's truth: the
touchdown (vertical and horizontal speed, tilt, landing or crash by the vehicle's ground
limits), the takeoff overshoot above its height, and the tracking RMSE of the mission part
against the scenario's reference in time from the mission's start.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from flightctl.config import ConfigError
from flightctl.controllers import Controller
from flightctl.scenario import Scenario
from flightctl.service.config import PhaseConfig
from flightctl.service.phases import FlightPhases, Phase, ground_state
from sitl.plant import Plant, PlantEvent

IN_FLIGHT_INIT_ITERATIONS = 5   # as the service's (re-)initialisation in a cycle
SORTIE_MARGIN_S = 30.0          # beyond the planned phases before the sortie times out


@dataclass
class SortieResult:
    scenario: str
    controller: str
    dp: list
    success: bool                 # landed (within the ground limits) and disarmed
    failure_reason: str | None
    touchdown: dict | None        # the plant's truth at the first touchdown after takeoff
    takeoff_overshoot_m: float | None   # max z in TAKEOFF and the HOLD after it - height
    takeoff_height_m: float | None
    mission_rmse_m: float | None  # mission part against the scenario in mission time
    mission_start_s: float | None
    flight_time_s: float
    solver_failures: int
    phases: list = field(default_factory=list)     # transitions (t, from, to, cause)
    refusals: list = field(default_factory=list)   # scripted commands refused (t, reason)
    t: np.ndarray | None = None
    x: np.ndarray | None = None
    u: np.ndarray | None = None

    def summary(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name not in ("t", "x", "u")}
        for k in ("t", "x", "u"):
            out[k] = getattr(self, k).tolist()
        return out


def fly_sortie(scenario: Scenario, controller: Controller, dp=None,
               phases_cfg: PhaseConfig | None = None, script=None,
               duration_s: float | None = None) -> SortieResult:
    """Fly a whole sortie of `scenario` from the ground with `controller`.

    Without a `script`, the phases fly it on their own (`auto_sortie`). A `script` is a
    list of (flight time s, action) with action(phases, t, x) -> Refusal | None, applied
    in order as the commands of a ground station would be (refusals are kept in
    `SortieResult.refusals`); the flight then lasts `duration_s` or until disarmed."""
    cfg = dataclasses.replace(phases_cfg or PhaseConfig(), auto_sortie=script is None)
    script = sorted(script or [], key=lambda e: e[0])
    refusals = []
    period = controller.period_s
    dp = np.zeros(4) if dp is None else np.asarray(dp, dtype=float)
    v = scenario.vehicle
    x = ground_state(scenario)
    plant = Plant(v, period, x, dp, 0.0, aperture=scenario.aperture,
                  floor_z_m=scenario.envelope.floor_z_m, ground=v.ground)
    phases = FlightPhases(cfg, scenario, v.hover_input)
    controller.rti.reference = phases.reference
    controller.rti.stage_floor = phases.stage_floor
    phases.arm(x, 0.0)
    controller.initialize(x, 0.0)
    climb = float(scenario.start[2]) - scenario.envelope.floor_z_m
    budget = duration_s or (4 * cfg.auto_hold_s + 2 * climb / cfg.climb_m_s
                            + climb / cfg.descent_m_s + scenario.duration_s + SORTIE_MARGIN_S)
    ts, xs, us = [], [], []
    u_last = None
    failure = "timeout"
    for k in range(int(round(budget / period))):
        t = k * period
        while script and script[0][0] <= t + 1e-9:
            refusal = script.pop(0)[1](phases, t, x)
            if refusal is not None:
                refusals.append({"t": t, "reason": refusal.reason})
        phases.advance(t, x, u_last)
        if phases.disarm_requested:
            failure = None
            break
        if phases.phase is Phase.IDLE:
            u = np.array(phases.idle_input)
        else:
            if phases.reinitialise:
                phases.reinitialise = False
                controller.initialize(x, t, max_iter=IN_FLIGHT_INIT_ITERATIONS)
            u = controller.feedback(x, t)
            if controller.estimator is not None and phases.near_ground(x):
                # a sample with the vehicle on (or touching) the floor holds the ground's
                # force, which the model has not: the estimator learns in the air only
                controller.estimation_gap()
            controller.prepare()
            if (not controller.last_status.ok
                    and controller.diagnostics.consecutive_failures >= controller.N - 1):
                failure = f"solver_failed:{controller.last_status.value}"
                break
        ts.append(t)
        xs.append(x)
        us.append(u)
        u_last = u
        step = plant.step(u)
        x = step.x
        if step.event not in (None, PlantEvent.TOUCHDOWN):
            failure = step.event.value
            break
    result = _judge(scenario, controller, dp, phases, plant, failure, np.array(ts),
                    np.array(xs), np.array(us))
    result.refusals = refusals
    return result


def _judge(scenario, controller, dp, phases, plant, failure, t, x, u) -> SortieResult:
    trans = list(phases.transitions)
    t_of = {}
    for tr in trans:                    # the first entry into each phase
        t_of.setdefault(tr.new, tr.at_s)
    takeoff_s = t_of.get(Phase.TAKEOFF)
    mission_s = t_of.get(Phase.MISSION)
    touchdown = next((td for td in plant.touchdowns
                      if takeoff_s is not None and td.t_s > takeoff_s), None)
    if failure is None and (touchdown is None or not touchdown.landed):
        failure = "crash" if touchdown is not None else "no_touchdown"
    overshoot = height = None
    if takeoff_s is not None:
        height = phases.takeoff_height_z
        end = mission_s if mission_s is not None else t_of.get(Phase.LAND, np.inf)
        window = (t >= takeoff_s) & (t < end)
        if np.any(window):
            overshoot = float(max(np.max(x[window, 2]) - height, 0.0))
    rmse = None
    if mission_s is not None:
        inside = (t >= mission_s) & (t < mission_s + scenario.duration_s - 1e-9)
        if np.any(inside):
            ref = scenario.reference(t[inside] - mission_s)[0]
            rmse = float(np.sqrt(np.mean(np.sum((x[inside, 0:3] - ref) ** 2, axis=1))))
    return SortieResult(
        scenario=scenario.name, controller=controller.kind, dp=dp.tolist(),
        success=failure is None, failure_reason=failure,
        touchdown=None if touchdown is None else dataclasses.asdict(touchdown),
        takeoff_overshoot_m=overshoot,
        takeoff_height_m=None if height is None else float(height - plant.floor_z_m),
        mission_rmse_m=rmse, mission_start_s=mission_s,
        flight_time_s=float(t[-1]) if len(t) else 0.0,
        solver_failures=controller.diagnostics.solver_failures,
        phases=[{"t": tr.at_s, "from": tr.old.value, "to": tr.new.value,
                 "cause": tr.cause.value} for tr in trans],
        t=t, x=x, u=u)


def format_summary(r: SortieResult) -> list[str]:
    td = r.touchdown
    lines = [f"{r.scenario} / {r.controller}  dp={r.dp}  sortie from the ground",
             f"  success: {r.success}" + (f" ({r.failure_reason})" if r.failure_reason
                                          else "")]
    if r.takeoff_overshoot_m is not None:
        lines.append(f"  takeoff to {r.takeoff_height_m:.2f} m: overshoot "
                     f"{r.takeoff_overshoot_m:.3f} m")
    if r.mission_rmse_m is not None:
        lines.append(f"  mission from t = {r.mission_start_s:.2f} s: RMSE to reference "
                     f"{r.mission_rmse_m:.4f} m")
    if td is not None:
        lines.append(f"  touchdown at t = {td['t_s']:.2f} s: {td['vertical_speed_m_s']:.3f} "
                     f"m/s down, {td['horizontal_speed_m_s']:.3f} m/s across, tilt "
                     f"{td['tilt_deg']:.2f} deg ({'landing' if td['landed'] else 'crash'})")
    lines.append("  phases: " + ", ".join(f"{p['to']} {p['t']:.2f}" for p in r.phases))
    lines.append(f"  QP failures: {r.solver_failures}; flight {r.flight_time_s:.2f} s")
    return lines


def main_from_args(args, scenario: Scenario, controller: Controller) -> int:
    """`flightctl sim --ground-start` (arguments from `flightctl.cli`)."""
    from flightctl.cli_common import human_stream, write_json
    from flightctl.provenance import provenance, scenario_settings

    if args.dp_at:
        raise ConfigError("--dp-at: goes with an airborne start (a sortie flies --dp "
                          "throughout)")
    for given, option in ((getattr(args, "rerun", None), "--rerun"),
                          (args.log_tubes, "--log-tubes")):
        if given:
            raise ConfigError(f"{option}: not with --ground-start (not built for sorties)")
    result = fly_sortie(scenario, controller, dp=args.dp)
    out = human_stream(args)
    for line in format_summary(result):
        print(line, file=out)
    if args.json:
        settings = scenario_settings(controller.scenario, controller_kind=controller.kind,
                                     dp=args.dp, ground_start=True)
        write_json(args.json, {**result.summary(), "provenance": provenance(settings)})
    return 0 if result.success else 1
