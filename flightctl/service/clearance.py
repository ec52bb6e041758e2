"""Known obstacles for the level-and-descend regulator: where to stop, and when to descend.

The regulator flies without a position fix, on the last one dead-reckoned (`degraded.
DeadReckoning`). It does know the scene the flight was planned in: the aperture's wall (the
footprint slab above and below the gap of (37)) and the envelope's keep-out boxes. A flight
engineer's failsafe uses them, as an autopilot's exclusion fence does:

* **Where to stop** (`Clearance.plan`, once, when the regulator takes over): on the ray
  along the horizontal velocity at the current height, the vehicle stops about
  ``speed * REACTION_S + speed^2 / (2 BRAKE_M_S2) + a_fwd * TILT_REVERSAL_S^2 / 2`` ahead,
  a_fwd the forward acceleration of its tilt along the velocity (a vehicle pitched towards
  the wall keeps speeding up while the brake turns it round). If no obstacle (inflated by
  the margin) lies within twice that plus a drift allowance (`DRIFT_ALLOWANCE_M`), it holds
  there (HOLD; not back where it took over, which would re-cross what it just flew over).
  If one does:
  - PASS: it is the aperture's wall, nearer than the stopping distance (the brake cannot
    stop in front of it), the ray at the gap's height goes through the gap, and the gap's
    height can be reached before the wall (`Clearance._gap_reachable`: at most
    PASS_CLIMB_ACCELERATION_M_S2 from the present climb rate, within the time to the wall
    at the present speed and forward acceleration), or the wall is so near that nothing
    upright could stop for it (`HOPELESS_DECELERATION_M_S2`): hold beyond the wall, steering to the
    gap's height until past it (`HoldPlan.pass_z_m`), then brake and HOLD as above (the
    velocity must be down before the dead reckoning stops believing it);
  - otherwise STOP_SHORT: brake, and hold where it took over (known to be clear: it was
    there), so that whatever the brake overshoots it flies back from the obstacle. Below
    a gap it cannot climb to in time, the brake is the only chance.
* **When to descend** (`Clearance.climb_ref`, every cycle): never onto an obstacle. Over an
  inflated footprint with the obstacle below, the sink rate is limited to 0 (hold the
  height); while a PASS is not past the wall, the climb rate steers to the gap's height.

Boxes are axis-aligned, world ENU (z up); the margin inflates every face (the wall's only
horizontally: its gap stays as high as it is).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

BRAKE_M_S2 = 4.0
"""Mean horizontal deceleration the regulator's brake reaches (it levels first)."""
REACTION_S = 0.2
"""Time at the old speed before the braking attitude is reached."""
TILT_REVERSAL_S = 0.26
"""A vehicle tilted along its velocity keeps accelerating while the brake turns it round:
for about this long at the forward acceleration it had (g tan(tilt), its component along
the velocity). Fitted to the brake flown on the plant from the aperture's pitch-up (Fig. 5
dp and nominal, 0.16-2.2 m/s at 18-38 deg): the brake took 0.26-0.92 m where
speed * REACTION_S + speed^2 / (2 BRAKE_M_S2) alone said 0.04-1.05 m; with this term the
estimate is above the flown distance from 0.9 m/s on (0.14 m short of it at 0.16 m/s and
5 rad/s of pitch rate, where the rate rather than the tilt carries it on)."""
PASS_CLIMB_ACCELERATION_M_S2 = 1.5
"""Vertical acceleration a PASS is counted on to reach the gap's height. The rotors have
about 6.5 m/s^2 over hover at full thrust, but the regulator's climb loop (climb rate
steered at PASS_HEIGHT_GAIN_PER_S) and the tilt it holds leave much less: from 0.35 m
before the wall at 1.5 m/s, 0.25 m below the gap and climbing at 0.45 m/s, a PASS flew
into the wall (3 m/s^2 had counted it reachable) and the brake stopped short of it."""
PASS_CLIMB_MAX_M_S = 1.5
"""Largest climb rate a PASS asks for to reach the gap's height."""
PASS_HEIGHT_GAIN_PER_S = 4.0
"""Climb rate per metre of height error towards the gap."""
HOPELESS_DECELERATION_M_S2 = 15.0
"""A wall nearer than speed^2 / (2 * this) cannot be stopped for by anything upright (an
ideal controller, IPOPT, tilt <= 60 deg: about 15 m/s^2 at full thrust): there the gap is
the only chance, reachable or not by `_gap_reachable`'s rule (0.12 m before the wall at
3.5 m/s, 5 cm below the gap and climbing at 1.3 m/s: the brake's thrust cut flew it into
the wall below the gap, which its momentum had carried it through)."""
CLEAR_FACTOR = 2.0
DRIFT_ALLOWANCE_M = 0.8
"""An obstacle further ahead than CLEAR_FACTOR stopping distances + DRIFT_ALLOWANCE_M is
not in the way. The allowance is the dead reckoning's drift over a descent: about 0.2 m/s
for 4 s from a 0.5 deg IMU attitude bias and a 2 cm CoM offset (a Fig. 5 dp flight of
the aperture that stopped 0.25 m short of the wall drifted into it)."""
FAR_M = 1e3


def time_to_travel_s(distance_m: float, speed_m_s: float, acceleration_m_s2: float) -> float:
    """Time to cover `distance_m` from `speed_m_s` at a constant `acceleration_m_s2` >= 0."""
    if acceleration_m_s2 < 1e-9:
        return distance_m / speed_m_s
    return (math.sqrt(speed_m_s ** 2 + 2.0 * acceleration_m_s2 * distance_m) - speed_m_s) \
        / acceleration_m_s2


class Plan(enum.Enum):
    HOLD = "hold"              # nothing in the way: stop where the braking ends
    STOP_SHORT = "stop short"  # an obstacle near: brake, hold where it took over
    PASS = "pass"              # too close to stop, lined up with the gap: go through


@dataclass(frozen=True)
class Obstacle:
    lower_m: tuple[float, float, float]
    upper_m: tuple[float, float, float]
    wall: bool = False         # part of the aperture's wall (PASS may go through its gap)

    def inflated(self, margin_m: float) -> Obstacle:
        """Every face out by `margin_m`; the wall only horizontally (its gap is a gap)."""
        m = np.array([margin_m, margin_m, 0.0 if self.wall else margin_m])
        return Obstacle(tuple((np.asarray(self.lower_m) - m).tolist()),
                        tuple((np.asarray(self.upper_m) + m).tolist()), self.wall)

    def over_footprint(self, xy) -> bool:
        return (self.lower_m[0] <= xy[0] <= self.upper_m[0]
                and self.lower_m[1] <= xy[1] <= self.upper_m[1])

    def ray_entry_m(self, origin, direction_xy) -> float | None:
        """Distance along the horizontal unit ray from `origin` (x, y, z) at which it enters
        the box (0 if it starts inside), None if it misses."""
        if not self.lower_m[2] <= origin[2] <= self.upper_m[2]:
            return None
        t_in, t_out = 0.0, math.inf
        for i in (0, 1):
            o, d = float(origin[i]), float(direction_xy[i])
            lo, hi = self.lower_m[i], self.upper_m[i]
            if abs(d) < 1e-12:
                if not lo <= o <= hi:
                    return None
                continue
            a, b = (lo - o) / d, (hi - o) / d
            t_in, t_out = max(t_in, min(a, b)), min(t_out, max(a, b))
        return t_in if t_in <= t_out else None

    def ray_exit_m(self, origin, direction_xy) -> float:
        """Distance along the ray at which its footprint is left (the ray meets it)."""
        t_out = math.inf
        for i in (0, 1):
            d = float(direction_xy[i])
            if abs(d) >= 1e-12:
                a = (self.lower_m[i] - float(origin[i])) / d
                b = (self.upper_m[i] - float(origin[i])) / d
                t_out = min(t_out, max(a, b))
        return t_out


@dataclass(frozen=True)
class HoldPlan:
    kind: Plan
    hold_xy_m: np.ndarray                 # (2,) where the regulator holds
    pass_z_m: float | None = None         # PASS: the gap's height until past the wall
    pass_origin_xy_m: np.ndarray | None = None
    pass_direction_xy: np.ndarray | None = None
    pass_exit_m: float = 0.0              # PASS: past the wall beyond this distance


class Clearance:
    """The scene's obstacles, inflated by `margin_m`, and the stop/descend rules above."""

    def __init__(self, obstacles: tuple[Obstacle, ...] = (), margin_m: float = 0.1,
                 gap_z_m: float | None = None, gap_half_height_m: float = 0.0):
        self.obstacles = tuple(o.inflated(margin_m) for o in obstacles)
        self.margin_m = margin_m
        self.gap_z_m = gap_z_m
        self.gap_half_height_m = gap_half_height_m

    @classmethod
    def of_scenario(cls, scenario, margin_m: float = 0.1) -> Clearance:
        """The aperture's wall (inflated by `margin_m`) and the envelope's keep-out boxes
        (inflated by the larger of `margin_m` and the envelope's own keep-out margin)."""
        obstacles = []
        a = scenario.aperture
        if a is not None:
            lo_z, hi_z = a.center_z - a.half_height, a.center_z + a.half_height
            for z0, z1 in ((-FAR_M, lo_z), (hi_z, FAR_M)):
                obstacles.append(Obstacle((a.x_range[0], a.y_range[0], z0),
                                          (a.x_range[1], a.y_range[1], z1), wall=True))
        env = scenario.envelope
        extra = max(0.0, env.keep_out_margin_m - margin_m)
        for box in env.keep_out:
            obstacles.append(Obstacle(tuple(v - extra for v in box.lower),
                                      tuple(v + extra for v in box.upper)))
        return cls(tuple(obstacles), margin_m, None if a is None else a.center_z,
                   0.0 if a is None else a.half_height)

    @staticmethod
    def stopping_distance_m(speed_m_s: float, forward_acceleration_m_s2: float = 0.0) -> float:
        """Distance to a stop: at the old speed for REACTION_S, the forward acceleration
        of the tilt for TILT_REVERSAL_S, then BRAKE_M_S2."""
        a = max(0.0, forward_acceleration_m_s2)
        return (speed_m_s * REACTION_S + speed_m_s ** 2 / (2.0 * BRAKE_M_S2)
                + 0.5 * a * TILT_REVERSAL_S ** 2)

    def plan(self, position_m, velocity_xy_m_s, acceleration_xy_m_s2=(0.0, 0.0),
             climb_m_s: float = 0.0) -> HoldPlan:
        """Where to hold, from the position (x, y, z), horizontal velocity, the horizontal
        acceleration of the current tilt and the climb rate at take-over."""
        r = np.asarray(position_m, dtype=float)
        v = np.asarray(velocity_xy_m_s, dtype=float)[0:2]
        speed = float(np.hypot(*v))
        if speed < 1e-3:
            return HoldPlan(Plan.HOLD, self.off_obstacles(r[0:2], r[2]))
        d = v / speed
        forward_m_s2 = max(0.0, float(np.dot(np.asarray(acceleration_xy_m_s2, float)[0:2], d)))
        stop = self.stopping_distance_m(speed, forward_m_s2)
        reach = CLEAR_FACTOR * stop + DRIFT_ALLOWANCE_M
        hits = [(t, o) for o in self.obstacles
                if (t := o.ray_entry_m(r, d)) is not None and t < reach]
        if not hits:
            return HoldPlan(Plan.HOLD, self.off_obstacles(r[0:2] + d * stop, r[2]))
        t_hit, first = min(hits, key=lambda h: h[0])
        # t_hit 0: already in the wall's margin band, where no brake stops in front of it
        if (first.wall and self.gap_z_m is not None and 0.0 <= t_hit < stop
                and (t_hit < speed ** 2 / (2.0 * HOPELESS_DECELERATION_M_S2)
                     or self._gap_reachable(r[2], climb_m_s, time_to_travel_s(
                         t_hit + self.margin_m, speed, forward_m_s2)))):
            exit_m = first.ray_exit_m(r, d)
            through = np.array([r[0], r[1], self.gap_z_m])
            if all(o.ray_entry_m(through, d) is None
                   or o.ray_entry_m(through, d) > exit_m + stop for o in self.obstacles):
                return HoldPlan(Plan.PASS, r[0:2] + d * (exit_m + stop), self.gap_z_m,
                                r[0:2].copy(), d, exit_m)
        return HoldPlan(Plan.STOP_SHORT, self.off_obstacles(r[0:2], r[2]))

    def _gap_reachable(self, z_m: float, climb_m_s: float, time_s: float) -> bool:
        """Whether the height can be inside the gap (|z - gap_z| <= half height) when the
        wall is reached in `time_s` (the present speed and tilt kept, the margin not
        counted): at
        most PASS_CLIMB_ACCELERATION_M_S2 towards it, at most PASS_CLIMB_MAX_M_S. A vehicle
        below a gap it cannot climb to in time brakes instead (STOP_SHORT): a PASS flies it
        into the wall at full speed, the brake at least tries."""
        error = self.gap_z_m - z_m
        if abs(error) <= self.gap_half_height_m:
            return True
        need = abs(error) - self.gap_half_height_m
        rate = climb_m_s if error > 0 else -climb_m_s       # towards the gap
        a, vmax = PASS_CLIMB_ACCELERATION_M_S2, PASS_CLIMB_MAX_M_S
        rate = min(rate, vmax)
        t_cap = max(0.0, (vmax - rate) / a)               # until the climb rate is capped
        if time_s <= t_cap:
            reach = rate * time_s + 0.5 * a * time_s ** 2
        else:
            reach = rate * t_cap + 0.5 * a * t_cap ** 2 + vmax * (time_s - t_cap)
        return reach >= need

    def off_obstacles(self, xy: np.ndarray, z_m: float) -> np.ndarray:
        """Move a hold point out of the footprint of an obstacle below it (the descent
        would land on it): to the nearest face of the inflated footprint."""
        xy = np.array(xy, dtype=float)
        for o in self.obstacles:
            if o.lower_m[2] <= z_m and o.over_footprint(xy):
                faces = [(xy[0] - o.lower_m[0], 0, o.lower_m[0] - 1e-3),
                         (o.upper_m[0] - xy[0], 0, o.upper_m[0] + 1e-3),
                         (xy[1] - o.lower_m[1], 1, o.lower_m[1] - 1e-3),
                         (o.upper_m[1] - xy[1], 1, o.upper_m[1] + 1e-3)]
                _, axis, value = min(faces)
                xy[axis] = value
        return xy

    def past(self, plan: HoldPlan | None, position_m) -> bool:
        """Whether a PASS has left the wall's footprint behind."""
        if plan is None or plan.kind is not Plan.PASS:
            return False
        r = np.asarray(position_m, dtype=float)
        return float(np.dot(r[0:2] - plan.pass_origin_xy_m, plan.pass_direction_xy)) \
            > plan.pass_exit_m

    def blocked(self, plan: HoldPlan | None, position_m) -> bool:
        """Whether the way from the position to the plan's hold point, level at the
        present height, goes through an obstacle (its footprint without the margin: a
        vehicle in the margin band beside it is not inside it). A PASS before the wall is
        the way through the gap, never blocked.

        A vehicle that went on through the gap after a STOP_SHORT (it could not stop and
        its momentum carried it through) must not fly back to its take-over point through
        the wall (the aperture at 51 deg, faults at 0.5 s: back through it 2.2 s later)."""
        if plan is None or (plan.kind is Plan.PASS and not self.past(plan, position_m)):
            return False
        r = np.asarray(position_m, dtype=float)
        way = np.asarray(plan.hold_xy_m, dtype=float) - r[0:2]
        length = float(np.hypot(*way))
        if length < 1e-6:
            return False
        m = np.array([self.margin_m, self.margin_m, 0.0])
        for o in self.obstacles:
            pad = m if o.wall else np.array([self.margin_m] * 3)
            core = Obstacle(tuple(np.asarray(o.lower_m) + pad), tuple(np.asarray(o.upper_m) - pad),
                            o.wall)
            t = core.ray_entry_m(r, way / length)
            if t is not None and 0.0 < t < length:
                return True
        return False

    def climb_ref(self, plan: HoldPlan | None, position_m, climb_ref_m_s: float) -> float:
        """This cycle's climb rate: the regulator's, towards the gap's height during a PASS,
        and never down onto an obstacle below."""
        r = np.asarray(position_m, dtype=float)
        if plan is not None and plan.kind is Plan.PASS and not self.past(plan, r):
            return float(np.clip(PASS_HEIGHT_GAIN_PER_S * (plan.pass_z_m - r[2]),
                                 -PASS_CLIMB_MAX_M_S, PASS_CLIMB_MAX_M_S))
        if climb_ref_m_s < 0.0 and any(o.lower_m[2] <= r[2] and o.over_footprint(r[0:2])
                                       for o in self.obstacles):
            return 0.0
        return climb_ref_m_s
