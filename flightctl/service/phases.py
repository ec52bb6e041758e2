"""Flight phases: what the MPC is asked to fly, from one boot to the next.

A pure state machine beside the failsafe (`flightctl.service.failsafe` decides whether the
controller's command is flown at all; this module decides what the controller tracks)::

    DISARMED --arm, on the ground (z within on_ground_height_m of the floor)--> IDLE
    DISARMED --arm, in the air (the stand of `flightctl sitl`)--> MISSION from flight time 0
    IDLE      rotors at idle_input_fraction of hover, no QP
      NAV_TAKEOFF (height, or the default)  --> TAKEOFF (the controller initialised here)
    TAKEOFF   a vertical move to the height at climb_m_s (acceleration-limited)
      the move done and |z - height| <= takeoff_tolerance_m --> HOLD
    HOLD      a fixed point and yaw (where the reference was: no jump)
      MISSION_START (within mission_start_tolerance_m of the scenario's start) --> MISSION
      SET_POSITION_TARGET_LOCAL_NED (accepted)   --> OFFBOARD
    MISSION   the scenario's reference, in time from the moment it started
      its duration over                           --> HOLD at its end
    OFFBOARD  the newest setpoint, extrapolated over the horizon (p + v tau + a tau^2 / 2,
              yaw + yaw_rate tau), tau at most setpoint_timeout_s
      no new setpoint for setpoint_timeout_s      --> HOLD at the last reference point
    HOLD/MISSION/OFFBOARD --TRAJECTORY_REPRESENTATION_WAYPOINTS (accepted)--> TRAJECTORY
    TRAJECTORY through up to 5 points in order, one acceleration-limited move per leg at
              the point's speed (|vel|, or trajectory_speed_m_s), stopping at each
      the last point reached                      --> HOLD there
    TAKEOFF/HOLD/MISSION/OFFBOARD/TRAJECTORY --NAV_LOITER_UNLIM--> HOLD; --NAV_LAND--> LAND
    any phase in the air --the failsafe recovers (`failsafe_recovered`)--> from LEVEL:
              HOLD where the vehicle is; from DESCEND, or in LAND: LAND from there
    LAND      a vertical move to land_sink_m below the floor at descent_m_s
      touchdown (estimate within touchdown_height_m of the floor, |vz| below
      touchdown_speed_m_s, collective command below touchdown_thrust_fraction of hover,
      all for touchdown_s)                        --> DISARMED (the loop disarms)

Every phase the vehicle flies is a reference the MPC tracks, with its tubes and the
envelope; nothing is an open-loop thrust ramp. The floor row (z >= floor + margin) would
make the ground unreachable, so near the ground the plan's floor follows the reference:
per stage, floor_i = min(floor_z + floor_margin, z_ref_i). It keeps its margin whenever
the reference does (hold, mission, offboard: the row is unchanged), fades with the
takeoff and landing references and with a hold's climb back to the margin (a hold asked
below it), and the reference itself is always feasible. The landing
reference ends below the ground, so that on contact the MPC lowers its thrust (a plan
into the floor it cannot follow), which is what the touchdown detector sees; the plant's
ground holds the vehicle.

While the failsafe flies (LEVEL, DESCEND, HANDOVER) the loop refuses every phase command but
hold and land, and every setpoint and trajectory (`FAILSAFE_ALLOWS`): what they would start
would not be flown, and on recovery the vehicle holds anyway.

Commands are judged here (`request`): a `Refusal` refuses one, and nothing changes.
Every setpoint is checked against the envelope (floor + margin, ceiling, geofence,
keep-out boxes with their margin, speeds) over its extrapolation window before it is
accepted. Every transition is recorded (`transitions`), announced by the loop as a
STATUSTEXT ``flightctl phase <name>: <cause>`` and shown in the heartbeat's custom_mode
(`Phase.custom_mode`).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightctl.config import EnvelopeConfig
from flightctl.model import hover_state
from flightctl.scenario import Scenario
from flightctl.service.config import PhaseConfig

PHASE_ANNOUNCEMENT = "flightctl phase "
MISSION_ANNOUNCEMENT = PHASE_ANNOUNCEMENT + "mission"
SETPOINT_CHECK_SAMPLES = 6
"""Points of a setpoint's extrapolation window checked against the envelope."""


class Phase(enum.Enum):
    DISARMED = "disarmed"
    IDLE = "idle"            # armed on the ground, rotors at idle
    TAKEOFF = "takeoff"
    HOLD = "hold"
    MISSION = "mission"
    OFFBOARD = "offboard"
    LAND = "land"
    TRAJECTORY = "trajectory"   # waypoints sent as a whole (TRAJECTORY_REPRESENTATION_...)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode: the phase's index (0 DISARMED .. 6 LAND, 7 TRAJECTORY)."""
        return _CUSTOM_MODE[self._name_]

    @property
    def flies(self) -> bool:
        """The MPC flies this phase (IDLE and DISARMED send fixed commands)."""
        return self not in (Phase.DISARMED, Phase.IDLE)


# the members as module constants for `FlightPhases.advance` (every cycle): `Phase.X` goes
# through EnumType.__getattr__'s lookup hook, ~0.4 us a time on the VM
_IDLE, _TAKEOFF, _HOLD, _MISSION = Phase.IDLE, Phase.TAKEOFF, Phase.HOLD, Phase.MISSION
_OFFBOARD, _LAND, _TRAJECTORY = Phase.OFFBOARD, Phase.LAND, Phase.TRAJECTORY

_CUSTOM_MODE = {p._name_: i for i, p in enumerate(Phase)}
"""`Phase.custom_mode` by member name, worked out once (it is read every cycle, for the
heartbeat; `list(Phase).index` walked the enum each time)."""


class PhaseCause(enum.Enum):
    ARMED_ON_GROUND = "armed on the ground"
    ARMED_AIRBORNE = "armed in the air"
    TAKEOFF_COMMAND = "takeoff"
    HEIGHT_REACHED = "height reached"
    MISSION_COMMAND = "mission start"
    MISSION_DONE = "mission done"
    SETPOINT = "setpoint"
    SETPOINT_TIMEOUT = "setpoint stream lost"
    HOLD_COMMAND = "hold"
    LAND_COMMAND = "land"
    AUTO = "sortie"
    TOUCHDOWN = "touchdown"
    DISARMED = "disarmed"
    TRAJECTORY = "trajectory"
    TRAJECTORY_DONE = "trajectory done"
    FAILSAFE_RECOVERED = "failsafe recovered"


class PhaseRequest(enum.Enum):
    """Phase commands (their MAVLink command ids: `flightctl.service.commands`)."""

    TAKEOFF = "takeoff"
    LAND = "land"
    MISSION = "mission"
    HOLD = "hold"


FAILSAFE_ALLOWS = frozenset({PhaseRequest.HOLD, PhaseRequest.LAND})
"""Phase commands accepted while the failsafe flies the vehicle."""


@dataclass(frozen=True)
class Refusal:
    """Why a command or setpoint is refused; `invalid`: its parameters are (MAV_RESULT
    DENIED), else the phase does not allow it now (TEMPORARILY_REJECTED)."""

    reason: str
    invalid: bool = False


@dataclass(frozen=True)
class PhaseTransition:
    at_s: float
    old: Phase
    new: Phase
    cause: PhaseCause

    def __str__(self) -> str:
        return f"{self.old.value} -> {self.new.value} ({self.cause.value})"

    @property
    def text(self) -> str:
        return f"{PHASE_ANNOUNCEMENT}{self.new.value}: {self.cause.value}"


@dataclass(frozen=True)
class Waypoint:
    """One point of a trajectory sent as a whole (ENU); speed and yaw None: the defaults
    (`trajectory_speed_m_s`, the yaw held)."""

    position_enu_m: np.ndarray
    speed_m_s: float | None = None
    yaw_enu_rad: float | None = None


@dataclass(frozen=True)
class Setpoint:
    """A decoded SET_POSITION_TARGET_LOCAL_NED in the controller's frame (ENU, yaw from
    east, counter-clockwise); None where the type mask ignores the field."""

    position_enu_m: np.ndarray | None = None
    velocity_enu_m_s: np.ndarray | None = None
    acceleration_enu_m_s2: np.ndarray | None = None
    yaw_enu_rad: float | None = None
    yaw_rate_enu_rad_s: float | None = None


def yaw_quaternion(yaw_rad: np.ndarray) -> np.ndarray:
    """q_enu_flu (K, 4) of a pure yaw (K,)."""
    yaw = np.asarray(yaw_rad, dtype=float)
    q = np.zeros((*yaw.shape, 4))
    q[..., 0], q[..., 3] = np.cos(yaw / 2), np.sin(yaw / 2)
    return q


def yaw_of(q_enu_flu: np.ndarray) -> float:
    w, x, y, z = q_enu_flu
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def ground_state(scenario: Scenario) -> np.ndarray:
    """At rest on the floor below the scenario's start (the `--ground-start` state)."""
    start = np.array(scenario.start, dtype=float)
    start[2] = scenario.envelope.floor_z_m
    return hover_state(start)


Reference = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(position (K, 3), velocity (K, 3), q_d (K, 4)) at K times, as `Scenario.reference`."""


class Hold:
    """A fixed point and yaw."""

    def __init__(self, position_m: np.ndarray, yaw_rad: float):
        self.position_m, self.yaw_rad = np.array(position_m, dtype=float), float(yaw_rad)

    def __call__(self, t_s: np.ndarray) -> Reference:
        k = len(t_s)
        return (np.broadcast_to(self.position_m, (k, 3)).copy(), np.zeros((k, 3)),
                yaw_quaternion(np.full(k, self.yaw_rad)))

    def done(self, t_s: float) -> bool:
        return True


class Move:
    """A straight move from `start` to `end` beginning at `t0_s`, at most `speed_m_s` and
    `acceleration_m_s2` (a trapezoidal speed profile, a triangle when short), yaw held."""

    def __init__(self, start_m, end_m, t0_s: float, speed_m_s: float,
                 acceleration_m_s2: float, yaw_rad: float):
        self.start, self.end = np.array(start_m, dtype=float), np.array(end_m, dtype=float)
        self.t0_s, self.yaw_rad = t0_s, float(yaw_rad)
        d = float(np.linalg.norm(self.end - self.start))
        self.length_m = d
        self.unit = (self.end - self.start) / d if d > 0 else np.zeros(3)
        a = acceleration_m_s2
        v = min(speed_m_s, math.sqrt(a * d))         # the triangle's peak when short
        self.v, self.a = v, a
        self.t_ramp = v / a if v > 0 else 0.0
        self.t_cruise = (d - v * self.t_ramp) / v if v > 0 else 0.0
        self.duration_s = 2 * self.t_ramp + self.t_cruise

    def distance(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance along, speed) at times tau since the start."""
        v, a, tr, tc = self.v, self.a, self.t_ramp, self.t_cruise
        tau = np.clip(tau, 0.0, self.duration_s)
        up = tau <= tr
        down = tau >= tr + tc
        s = np.where(up, 0.5 * a * tau**2,
                     np.where(down, self.length_m - 0.5 * a * np.maximum(
                         self.duration_s - tau, 0.0)**2, 0.5 * a * tr**2 + v * (tau - tr)))
        speed = np.where(up, a * tau, np.where(down, a * np.maximum(self.duration_s - tau,
                                                                     0.0), v))
        return s, speed

    def __call__(self, t_s: np.ndarray) -> Reference:
        s, speed = self.distance(np.asarray(t_s) - self.t0_s)
        return (self.start + s[:, None] * self.unit, speed[:, None] * self.unit,
                yaw_quaternion(np.full(len(s), self.yaw_rad)))

    def done(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.duration_s - 1e-9


class Chain:
    """Moves one after the other (each starts where and when the one before ends)."""

    def __init__(self, moves: list[Move]):
        self.moves = moves
        self.starts = np.array([m.t0_s for m in moves])

    def __call__(self, t_s: np.ndarray) -> Reference:
        t_s = np.asarray(t_s, dtype=float)
        which = np.clip(np.searchsorted(self.starts, t_s, side="right") - 1, 0,
                        len(self.moves) - 1)
        pos, vel, q = np.zeros((len(t_s), 3)), np.zeros((len(t_s), 3)), np.zeros((len(t_s), 4))
        for i in np.unique(which):
            sel = which == i
            pos[sel], vel[sel], q[sel] = self.moves[i](t_s[sel])
        return pos, vel, q

    def done(self, t_s: float) -> bool:
        return self.moves[-1].done(t_s)


class Mission:
    """The scenario's reference in time from `t0_s`."""

    def __init__(self, scenario: Scenario, t0_s: float):
        self.scenario, self.t0_s = scenario, t0_s

    def __call__(self, t_s: np.ndarray) -> Reference:
        return self.scenario.reference(np.asarray(t_s) - self.t0_s)

    def done(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.scenario.duration_s - 1e-9


class Extrapolated:
    """A setpoint received at `t0_s`, extrapolated: p + v tau + a tau^2 / 2, v + a tau,
    yaw + yaw_rate tau, with tau = t - t0 clipped to [0, tau_max_s]."""

    def __init__(self, position_m, velocity_m_s, acceleration_m_s2, yaw_rad: float,
                 yaw_rate_rad_s: float, t0_s: float, tau_max_s: float):
        self.p, self.v, self.a = (np.array(position_m, float), np.array(velocity_m_s, float),
                                  np.array(acceleration_m_s2, float))
        self.yaw, self.yaw_rate = float(yaw_rad), float(yaw_rate_rad_s)
        self.t0_s, self.tau_max_s = t0_s, tau_max_s

    def __call__(self, t_s: np.ndarray) -> Reference:
        tau = np.clip(np.asarray(t_s, float) - self.t0_s, 0.0, self.tau_max_s)[:, None]
        moving = (np.asarray(t_s, float) - self.t0_s < self.tau_max_s)[:, None]
        pos = self.p + self.v * tau + 0.5 * self.a * tau**2
        vel = np.where(moving, self.v + self.a * tau, 0.0)
        return pos, vel, yaw_quaternion(self.yaw + self.yaw_rate * tau[:, 0])

    def done(self, t_s: float) -> bool:
        return True


def envelope_reason(env: EnvelopeConfig, positions_m: np.ndarray,
                    velocities_m_s: np.ndarray) -> str | None:
    """Why these positions (K, 3) / velocities (K, 3) leave the envelope, or None."""
    p, v = np.atleast_2d(positions_m), np.atleast_2d(velocities_m_s)
    floor = env.floor_z_m + env.floor_margin_m
    if np.any(p[:, 2] < floor - 1e-9):
        return f"z {p[:, 2].min():.2f} m below the floor margin {floor:.2f}"
    if env.ceiling_z_m is not None and np.any(p[:, 2] > env.ceiling_z_m):
        return f"z {p[:, 2].max():.2f} m above the ceiling {env.ceiling_z_m:.2f}"
    gf = env.geofence
    if gf is not None and (np.any(p < np.array(gf.lower)) or np.any(p > np.array(gf.upper))):
        return "outside the geofence"
    for k, box in enumerate(env.keep_out):
        m = env.keep_out_margin_m
        inside = np.all((p > np.array(box.lower) - m) & (p < np.array(box.upper) + m), axis=1)
        if np.any(inside):
            return f"in keep-out box {k}"
    if np.any(np.hypot(v[:, 0], v[:, 1]) > env.max_speed_horizontal_m_s + 1e-9):
        return f"horizontal speed above {env.max_speed_horizontal_m_s:g} m/s"
    if np.any(np.abs(v[:, 2]) > env.max_speed_vertical_m_s + 1e-9):
        return f"vertical speed above {env.max_speed_vertical_m_s:g} m/s"
    return None


TRANSITIONS_KEPT = 256


class FlightPhases:
    """The phase machine. The loop calls `arm`, then per cycle `advance` (automatic
    transitions) with the estimate and the last command; commands come through `request`
    and setpoints through `setpoint`. `reference` and `stage_floor` are what the RTI
    tracks and keeps (`flightctl.rti.RTI.reference` / `.stage_floor`)."""

    def __init__(self, cfg: PhaseConfig, scenario: Scenario, hover_input: float):
        self.cfg = cfg
        self.scenario = scenario
        self.envelope = scenario.envelope
        self.floor_z_m = scenario.envelope.floor_z_m
        self.hover_input = hover_input
        self.phase = Phase.DISARMED
        self.profile: Callable = Hold(scenario.start, 0.0)
        self._entered_s = 0.0
        self.takeoff_height_z = float(scenario.start[2])
        self._touchdown_since: float | None = None
        self._last_setpoint_s = -math.inf
        self._mission_flown = False
        self.reinitialise = False        # the loop initialises the controller (TAKEOFF)
        self.disarm_requested = False    # the loop disarms (touchdown, land on the ground)
        self.transitions: deque[PhaseTransition] = deque(maxlen=TRANSITIONS_KEPT)
        self.transition_count = 0

    # -- transitions ----------------------------------------------------------------------
    def _enter(self, phase: Phase, t_s: float, cause: PhaseCause, profile=None) -> None:
        if profile is not None:
            self.profile = profile
        if phase is not self.phase:
            self.transitions.append(PhaseTransition(t_s, self.phase, phase, cause))
            self.transition_count += 1
            self.phase = phase
            self._entered_s = t_s
            self._touchdown_since = None

    def arms_airborne(self, x: np.ndarray) -> bool:
        """Whether arming at the estimate x (13,) flies the mission at once (held on a
        stand), not IDLE on the ground."""
        return float(x[2]) - self.floor_z_m > self.cfg.on_ground_height_m

    def arm(self, x: np.ndarray, t_s: float) -> None:
        """Armed at flight time t_s with the estimate x (13,)."""
        self.disarm_requested = self.reinitialise = False
        self._mission_flown = False
        if not self.arms_airborne(x):
            self._enter(Phase.IDLE, t_s, PhaseCause.ARMED_ON_GROUND,
                        Hold(x[0:3], yaw_of(x[6:10])))
        else:   # airborne (held on a stand): fly the mission from now, as before phases
            self._mission_flown = True
            self._enter(Phase.MISSION, t_s, PhaseCause.ARMED_AIRBORNE,
                        Mission(self.scenario, t_s))

    def disarmed(self, t_s: float) -> None:
        self.disarm_requested = self.reinitialise = False
        self._enter(Phase.DISARMED, t_s, PhaseCause.DISARMED)

    def hold_here(self, t_s: float, cause: PhaseCause, x: np.ndarray | None = None) -> None:
        """HOLD where the reference is now (no jump in the reference), or (a hold command)
        where the estimate x is, moved inside the floor margin, ceiling and geofence as a
        recovery hold is: the plan's floor row holds the vehicle above the margin anyway,
        and a hold point below it would leave the reference fighting that row."""
        pos, _, q = self.profile(np.array([t_s]))
        if x is None:
            self._enter(Phase.HOLD, t_s, cause, Hold(pos[0], yaw_of(q[0])))
        else:
            self._hold_inside_envelope(t_s, cause, np.array(x[0:3], dtype=float), yaw_of(q[0]))

    def failsafe_recovered(self, t_s: float, x: np.ndarray, descending: bool) -> None:
        """The failsafe gave the vehicle back at flight time t_s, estimate x (13,), from
        DESCEND (`descending`) or LEVEL. Nothing it interrupted is resumed: a mission's or a
        trajectory's reference ran on while the regulator flew, and chasing it was the most
        violent manoeuvre of the flight (track-A, ODOMETRY stopped 1 s: 41 deg and 2.4 m/s
        after the recovery, against 31 deg and 1.5 m/s before the fault). As an autopilot
        stays in its failsafe mode until the pilot chooses another: from DESCEND, or while
        landing, LAND from where the vehicle is (a hold at the floor margin from 6 cm up
        was a full-thrust hop); from LEVEL, HOLD where it is (inside the floor margin,
        ceiling and geofence). A sortie then lands (`advance`: the mission counts as
        flown)."""
        if not self.phase.flies:
            return
        if descending or self.phase is Phase.LAND:
            self._land(t_s, PhaseCause.FAILSAFE_RECOVERED, x)
            return
        self._mission_flown = True
        self._hold_inside_envelope(t_s, PhaseCause.FAILSAFE_RECOVERED,
                                   np.array(x[0:3], dtype=float), yaw_of(x[6:10]))

    def _hold_inside_envelope(self, t_s: float, cause: PhaseCause, position_m: np.ndarray,
                              yaw_rad: float) -> None:
        """HOLD at the point of the envelope nearest to position_m (3,). When that is not
        position_m itself (a vehicle below the floor margin or outside the geofence), the
        reference gets there by an acceleration-limited move at climb_m_s, not a jump: the
        floor row follows the reference, so the plan stays feasible on the way. A hold
        point at the margin 15 cm above a vehicle aborting its landing was a full-thrust
        hop, with slacks on the floor row in every cycle (docs/results/faults/
        aborted-landing-skim-probe)."""
        target = self._inside_envelope(position_m)
        if np.array_equal(target, position_m):
            profile: Hold | Move = Hold(target, yaw_rad)
        else:
            profile = Move(position_m, target, t_s, self.cfg.climb_m_s,
                           self.cfg.acceleration_m_s2, yaw_rad)
        self._enter(Phase.HOLD, t_s, cause, profile)

    def _inside_envelope(self, position_m: np.ndarray) -> np.ndarray:
        """The nearest point to position_m (3,) above the floor margin, below the
        ceiling and inside the geofence: a hold point the plan can reach."""
        env, p = self.envelope, position_m.copy()
        if env.geofence is not None:
            p = np.clip(p, env.geofence.lower, env.geofence.upper)
        p[2] = max(p[2], env.floor_z_m + env.floor_margin_m)
        if env.ceiling_z_m is not None:
            p[2] = min(p[2], env.ceiling_z_m)
        return p

    def _takeoff(self, x: np.ndarray, t_s: float, height_m: float | None,
                 cause: PhaseCause) -> None:
        z = self.floor_z_m + (height_m if height_m is not None else
                              self.cfg.takeoff_height_m if self.cfg.takeoff_height_m
                              is not None else float(self.scenario.start[2]) - self.floor_z_m)
        self.takeoff_height_z = z
        start = np.array(x[0:3], dtype=float)
        self._enter(Phase.TAKEOFF, t_s, cause,
                    Move(start, [start[0], start[1], z], t_s, self.cfg.climb_m_s,
                         self.cfg.acceleration_m_s2, yaw_of(x[6:10])))
        self.reinitialise = True

    def _land(self, t_s: float, cause: PhaseCause, x: np.ndarray | None = None) -> None:
        """Down from where the reference is, or (a land command) from the estimate x: a
        vehicle far from its reference lands where it is."""
        pos, _, q = self.profile(np.array([t_s]))
        if x is not None:
            pos = np.array([x[0:3]])
        end = [pos[0, 0], pos[0, 1], self.floor_z_m - self.cfg.land_sink_m]
        self._enter(Phase.LAND, t_s, cause,
                    Move(pos[0], end, t_s, self.cfg.descent_m_s, self.cfg.acceleration_m_s2,
                         yaw_of(q[0])))

    def _mission(self, t_s: float, cause: PhaseCause) -> None:
        self._mission_flown = True
        self._enter(Phase.MISSION, t_s, cause, Mission(self.scenario, t_s))
        self.reinitialise = True   # a few Gauss-Newton iterations onto the new reference

    # -- per cycle ------------------------------------------------------------------------
    def advance(self, t_s: float, x: np.ndarray, u_last: np.ndarray | None) -> None:
        """Automatic transitions at flight time t_s, estimate x (13,), last command u."""
        c, ph = self.cfg, self.phase
        in_phase_s = t_s - self._entered_s
        if ph is _IDLE and c.auto_sortie and in_phase_s >= c.auto_hold_s:
            self._takeoff(x, t_s, None, PhaseCause.AUTO)
        elif ph is _TAKEOFF:
            if (self.profile.done(t_s)
                    and abs(float(x[2]) - self.takeoff_height_z) <= c.takeoff_tolerance_m):
                self.hold_here(t_s, PhaseCause.HEIGHT_REACHED)
        elif ph is _MISSION and self.profile.done(t_s):
            self.hold_here(t_s, PhaseCause.MISSION_DONE)
        elif ph is _OFFBOARD and t_s - self._last_setpoint_s >= c.setpoint_timeout_s:
            self.hold_here(t_s, PhaseCause.SETPOINT_TIMEOUT)
        elif ph is _TRAJECTORY and self.profile.done(t_s):
            self.hold_here(t_s, PhaseCause.TRAJECTORY_DONE)
        elif ph is _HOLD and c.auto_sortie and in_phase_s >= c.auto_hold_s:
            if not self._mission_flown and self.mission_reason(t_s) is None:
                self._mission(t_s, PhaseCause.AUTO)
            else:
                self._land(t_s, PhaseCause.AUTO)
        elif ph is _LAND:
            self._detect_touchdown(t_s, x, u_last)

    def _detect_touchdown(self, t_s: float, x: np.ndarray, u_last) -> None:
        c = self.cfg
        low_thrust = (u_last is not None and float(np.mean(u_last))
                      <= c.touchdown_thrust_fraction * self.hover_input)
        down = (float(x[2]) - self.floor_z_m <= c.touchdown_height_m
                and abs(float(x[5])) <= c.touchdown_speed_m_s and low_thrust)
        if not down:
            self._touchdown_since = None
            return
        if self._touchdown_since is None:
            self._touchdown_since = t_s
        if t_s - self._touchdown_since >= c.touchdown_s - 1e-9:
            self.disarm_requested = True
            self._enter(Phase.DISARMED, t_s, PhaseCause.TOUCHDOWN)

    def near_ground(self, x) -> bool:
        """On or just above the floor (the touchdown height): resting is possible. `x`:
        the state (13,), an array or its 13 floats."""
        return float(x[2]) - self.floor_z_m <= self.cfg.touchdown_height_m

    # -- what the controller tracks -------------------------------------------------------
    def reference(self, t_s: np.ndarray) -> Reference:
        return self.profile(np.asarray(t_s, dtype=float))

    def stage_floor(self, t_s: np.ndarray) -> np.ndarray | None:
        """Per stage, the plan's floor: min(floor + margin, z_ref); None: unchanged."""
        climbing_to_hold = self.phase is Phase.HOLD and isinstance(self.profile, Move)
        if self.phase not in (Phase.TAKEOFF, Phase.LAND) and not climbing_to_hold:
            return None
        z_ref = self.profile(np.asarray(t_s, dtype=float))[0][:, 2]
        return np.minimum(self.floor_z_m + self.envelope.floor_margin_m, z_ref)

    @property
    def idle_input(self) -> list[float]:
        return [self.cfg.idle_input_fraction * self.hover_input] * 4

    # -- commands -------------------------------------------------------------------------
    def mission_reason(self, t_s: float) -> Refusal | None:
        pos = self.profile(np.array([t_s]))[0][0]
        gap = float(np.linalg.norm(pos - self.scenario.start))
        if gap > self.cfg.mission_start_tolerance_m:
            return Refusal(f"{gap:.2f} m from the mission start")
        return None

    def request(self, request: PhaseRequest, t_s: float, x: np.ndarray | None,
                height_m: float | None = None) -> Refusal | None:
        """Apply a phase command at flight time t_s; a `Refusal` refuses it (nothing
        changes). `height_m`: the takeoff height above the floor (None: the default)."""
        ph = self.phase
        if ph is Phase.DISARMED:
            return Refusal("disarmed")
        if request is PhaseRequest.TAKEOFF:
            if ph is not Phase.IDLE:
                return Refusal(f"not on the ground ({ph.value})")
            if x is None:
                return Refusal("no estimate")
            if height_m is not None and not (math.isfinite(height_m) and height_m > 0):
                return Refusal(f"height {height_m} m: expected > 0", invalid=True)
            z = self.floor_z_m + (height_m if height_m is not None else
                                  (self.cfg.takeoff_height_m or
                                   float(self.scenario.start[2]) - self.floor_z_m))
            target = np.array([[x[0], x[1], z]])
            reason = envelope_reason(self.envelope, target, np.zeros((1, 3)))
            if reason is not None:
                return Refusal(reason, invalid=True)
            self._takeoff(x, t_s, z - self.floor_z_m, PhaseCause.TAKEOFF_COMMAND)
        elif request is PhaseRequest.LAND:
            if ph is Phase.IDLE:
                self.disarm_requested = True
                self._enter(Phase.DISARMED, t_s, PhaseCause.LAND_COMMAND)
            elif ph is not Phase.LAND:
                self._land(t_s, PhaseCause.LAND_COMMAND, x)
        elif request is PhaseRequest.HOLD:
            if ph is Phase.IDLE:
                return Refusal("on the ground")
            self.hold_here(t_s, PhaseCause.HOLD_COMMAND, x)
        elif request is PhaseRequest.MISSION:
            if ph not in (Phase.HOLD, Phase.OFFBOARD, Phase.TRAJECTORY):
                return Refusal(f"not holding ({ph.value})")
            reason = self.mission_reason(t_s)
            if reason is not None:
                return reason
            self._mission(t_s, PhaseCause.MISSION_COMMAND)
        return None

    def trajectory(self, points: list[Waypoint], t_s: float) -> Refusal | None:
        """Fly through `points` in order from where the reference is now, one
        acceleration-limited move per leg (stopping at each point), then HOLD at the last.
        Checked whole against the envelope (every leg sampled every 5 cm, its speed)
        before it is accepted; a `Refusal` changes nothing."""
        ph = self.phase
        if ph not in (Phase.HOLD, Phase.MISSION, Phase.OFFBOARD, Phase.TRAJECTORY):
            return Refusal(f"trajectories only in the air ({ph.value})")
        if not 1 <= len(points) <= 5:
            return Refusal(f"{len(points)} points: expected 1..5", invalid=True)
        pos_now, _, q_now = self.profile(np.array([t_s]))
        start, yaw, t0 = pos_now[0], yaw_of(q_now[0]), t_s
        moves = []
        for k, wp in enumerate(points):
            speed = self.cfg.trajectory_speed_m_s if wp.speed_m_s is None else wp.speed_m_s
            yaw = yaw if wp.yaw_enu_rad is None else wp.yaw_enu_rad
            if not (np.all(np.isfinite(wp.position_enu_m)) and math.isfinite(speed)
                    and speed > 0 and math.isfinite(yaw)):
                return Refusal(f"point {k}: non-finite or speed <= 0", invalid=True)
            move = Move(start, wp.position_enu_m, t0, speed, self.cfg.acceleration_m_s2, yaw)
            samples = max(2, int(move.length_m / 0.05) + 2)
            along = move.start + np.linspace(0, 1, samples)[:, None] * (move.end - move.start)
            reason = envelope_reason(self.envelope, along, (move.v * move.unit)[None])
            if reason is not None:
                return Refusal(f"point {k}: {reason}", invalid=True)
            moves.append(move)
            start, t0 = move.end, t0 + move.duration_s
        self._enter(Phase.TRAJECTORY, t_s, PhaseCause.TRAJECTORY, Chain(moves))
        return None

    def setpoint(self, sp: Setpoint, t_s: float) -> Refusal | None:
        """An OFFBOARD setpoint at flight time t_s; a `Refusal` refuses it."""
        ph = self.phase
        if ph not in (Phase.HOLD, Phase.MISSION, Phase.OFFBOARD, Phase.TRAJECTORY):
            return Refusal(f"setpoints only in the air ({ph.value})")
        pos_now, _, q_now = self.profile(np.array([t_s]))
        p = pos_now[0] if sp.position_enu_m is None else sp.position_enu_m
        v = np.zeros(3) if sp.velocity_enu_m_s is None else sp.velocity_enu_m_s
        a = np.zeros(3) if sp.acceleration_enu_m_s2 is None else sp.acceleration_enu_m_s2
        yaw = yaw_of(q_now[0]) if sp.yaw_enu_rad is None else sp.yaw_enu_rad
        rate = 0.0 if sp.yaw_rate_enu_rad_s is None else sp.yaw_rate_enu_rad_s
        values = np.concatenate([p, v, a, [yaw, rate]])
        if not np.all(np.isfinite(values)):
            return Refusal("non-finite field", invalid=True)
        if abs(rate) > self.cfg.max_yaw_rate_rad_s:
            return Refusal(f"yaw rate above {self.cfg.max_yaw_rate_rad_s:g} rad/s",
                           invalid=True)
        profile = Extrapolated(p, v, a, yaw, rate, t_s, self.cfg.setpoint_timeout_s)
        window = t_s + np.linspace(0.0, self.cfg.setpoint_timeout_s, SETPOINT_CHECK_SAMPLES)
        pos, vel, _ = profile(window)
        reason = envelope_reason(self.envelope, pos, vel)
        if reason is not None:
            return Refusal(reason, invalid=True)
        # a reference that jumps every cycle costs the QP its warm start (deadline-cut
        # solves, the failsafe flying) and put the vehicle into the ground
        jump_m = float(np.linalg.norm(p - pos_now[0]))
        if jump_m > self.cfg.max_setpoint_jump_m:
            return Refusal(f"position {jump_m:.2f} m from the reference, more than "
                           f"{self.cfg.max_setpoint_jump_m:g} m (send a trajectory)",
                           invalid=True)
        self._last_setpoint_s = t_s
        self._enter(Phase.OFFBOARD, t_s, PhaseCause.SETPOINT, profile)
        return None
