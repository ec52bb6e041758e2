"""What the service accepts from and says to its peers on the bus: commands, their
acknowledgements, status texts and the heartbeat's system status.

* Commands (COMMAND_LONG, COMMAND_INT) addressed to our system and component are taken only
  from the configured command sources (`link.command_sources`, system/component pairs;
  component 0 means any component of that system). Every one of them is answered with a
  COMMAND_ACK: ACCEPTED, DENIED (not a command source, or invalid parameters: a takeoff
  height outside the envelope), UNSUPPORTED (a command we do not implement) or
  TEMPORARILY_REJECTED (arming without an estimate or while two estimate streams conflict,
  a phase command the flight phase does not allow now). Every rejection is also a
  STATUSTEXT, so a ground station shows why.
  Phase commands (`PHASE_COMMANDS`: NAV_TAKEOFF with the height above the floor in
  param7, NaN for the default; NAV_LAND; MISSION_START; NAV_LOITER_UNLIM to hold) are
  judged and applied by the flight phases (`phase_judge`, `flightctl.service.phases`).
* SET_POSITION_TARGET_LOCAL_NED (`setpoint_source_ok`): only from a command source and
  addressed to us; a refused one gets a STATUSTEXT (a setpoint has no ACK in MAVLink).
* The ACK goes back on the link the command came in on (the vehicle's or the ground
  station's); status texts go out on every link.
* Every failsafe transition is a STATUSTEXT (severity by the mode entered).
* HEARTBEAT system_status follows the failsafe mode: STANDBY disarmed, ACTIVE nominal,
  CRITICAL while the command is degraded (fallback, level, descend), EMERGENCY once handed
  over to the autopilot.

Commands addressed to another system or component, or broadcast, are not ours and get no
answer (the MAVLink command protocol: only the addressee acknowledges).
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

from flightctl.service.failsafe import Mode, Transition, announcement
from flightctl.service.phases import PhaseRequest, Refusal
from hw_interface._mavlink import mavlink

log = logging.getLogger("flightctl.serve")

STATUSTEXT_MAX_CHARS = 50
"""STATUSTEXT.text is 50 bytes; longer texts would need chunking (id/chunk_seq)."""

HEARTBEAT_STATUS = {
    Mode.DISARMED: mavlink.MAV_STATE_STANDBY,
    Mode.NOMINAL: mavlink.MAV_STATE_ACTIVE,
    Mode.FALLBACK: mavlink.MAV_STATE_CRITICAL,
    Mode.LEVEL: mavlink.MAV_STATE_CRITICAL,
    Mode.DESCEND: mavlink.MAV_STATE_CRITICAL,
    Mode.HANDOVER: mavlink.MAV_STATE_EMERGENCY,
}

_TRANSITION_SEVERITY = {
    Mode.DISARMED: mavlink.MAV_SEVERITY_NOTICE,
    Mode.NOMINAL: mavlink.MAV_SEVERITY_INFO,
    Mode.FALLBACK: mavlink.MAV_SEVERITY_WARNING,
    Mode.LEVEL: mavlink.MAV_SEVERITY_CRITICAL,
    Mode.DESCEND: mavlink.MAV_SEVERITY_CRITICAL,
    Mode.HANDOVER: mavlink.MAV_SEVERITY_EMERGENCY,
}


FORCE_DISARM = 21196.0
"""COMPONENT_ARM_DISARM param2 that forces a disarm in flight (PX4's and ArduPilot's magic
number): an operator's emergency stop. Without it a disarm is refused while flying, as PX4
refuses it ("Disarming denied: not landed"): on an unsigned link one packet from a command
source's id would otherwise stop the rotors in the air."""


class Request(enum.Enum):
    """What an accepted command asks of the loop."""

    ARM = "arm"
    DISARM = "disarm"
    PHASE = "phase"        # applied by the flight phases already


PHASE_COMMANDS = {
    mavlink.MAV_CMD_NAV_TAKEOFF: PhaseRequest.TAKEOFF,
    mavlink.MAV_CMD_NAV_LAND: PhaseRequest.LAND,
    mavlink.MAV_CMD_MISSION_START: PhaseRequest.MISSION,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM: PhaseRequest.HOLD,
}


@dataclass(frozen=True)
class CommandResult:
    request: Request | None
    result: int                     # MAV_RESULT
    reason: str = ""


class CommandHandler:
    """Authorises and answers commands; the loop acts on the returned `Request`.

    Parameters
    ----------
    link
        Has `mav` and `send`.
    system_id, component_id : int
        Ours: only commands addressed to exactly this pair are handled.
    sources : iterable of (system, component)
        Who may command us; component 0 is any component of that system.
    """

    def __init__(self, link, system_id: int, component_id: int, sources):
        self.link = link
        self.system_id, self.component_id = system_id, component_id
        self.sources = frozenset((int(s), int(c)) for s, c in sources)
        self.counts = {"accepted": 0, "denied": 0, "unsupported": 0,
                       "temporarily_rejected": 0}
        self.extra_links: list = []      # also get status texts (a ground station's link)
        # (PhaseRequest, height_m or None) -> Refusal | None; None: phase commands unsupported
        self.phase_judge = None
        # () -> bool: the vehicle is in the air (a disarm then needs FORCE_DISARM)
        self.in_flight = lambda: False

    def addressed_to_us(self, msg) -> bool:
        """Our system, and our component or all of them (MAV_COMP_ID_ALL, which the MAVLink
        spec says every component processes; PX4's receiver does the same). A broadcast to
        all systems (target_system 0) is not a command to this vehicle."""
        return (msg.target_system == self.system_id
                and msg.target_component in (self.component_id, mavlink.MAV_COMP_ID_ALL))

    def allowed(self, system: int, component: int) -> bool:
        return (system, component) in self.sources or (system, 0) in self.sources

    def handle(self, msg, arm_refusal: str | None, link=None) -> Request | None:
        """Answer one COMMAND_LONG/COMMAND_INT (on `link`, where it came from; default the
        vehicle's); return what the loop should do. `arm_refusal`: why arming is
        temporarily refused now (no estimate, conflicting estimate streams), or None."""
        if not self.addressed_to_us(msg):
            return None
        link = self.link if link is None else link
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        outcome = self._decide(msg, src, arm_refusal)
        link.send(link.mav.command_ack_encode(msg.command, outcome.result, 0, 0, *src))
        name = _command_name(msg.command)
        if outcome.result == mavlink.MAV_RESULT_ACCEPTED:
            self.counts["accepted"] += 1
            log.info("%s from %d/%d: accepted", name, *src)
        else:
            key = {mavlink.MAV_RESULT_DENIED: "denied",
                   mavlink.MAV_RESULT_UNSUPPORTED: "unsupported"}.get(
                outcome.result, "temporarily_rejected")
            self.counts[key] += 1
            log.warning("%s from %d/%d: %s (%s)", name, *src, key, outcome.reason)
            self.status_text(mavlink.MAV_SEVERITY_WARNING,
                             f"{name.removeprefix('MAV_CMD_')} {key}: {outcome.reason}")
        return outcome.request

    def _decide(self, msg, src, arm_refusal: str | None) -> CommandResult:
        if not self.allowed(*src):
            return CommandResult(None, mavlink.MAV_RESULT_DENIED,
                                 f"{src[0]}/{src[1]} not a command source")
        phase_request = PHASE_COMMANDS.get(msg.command)
        if phase_request is not None and self.phase_judge is not None:
            height = float(msg.param7) if phase_request is PhaseRequest.TAKEOFF else None
            refusal: Refusal | None = self.phase_judge(
                phase_request, None if height is None or height != height else height)
            if refusal is None:
                return CommandResult(Request.PHASE, mavlink.MAV_RESULT_ACCEPTED)
            return CommandResult(None, mavlink.MAV_RESULT_DENIED if refusal.invalid
                                 else mavlink.MAV_RESULT_TEMPORARILY_REJECTED, refusal.reason)
        if msg.command != mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return CommandResult(None, mavlink.MAV_RESULT_UNSUPPORTED, "not implemented")
        if msg.param1 >= 0.5:
            if arm_refusal is not None:
                return CommandResult(None, mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                     arm_refusal)
            return CommandResult(Request.ARM, mavlink.MAV_RESULT_ACCEPTED)
        if msg.param2 != FORCE_DISARM and self.in_flight():
            # the reason fits STATUSTEXT's 50 characters after "COMPONENT_ARM_DISARM denied: "
            return CommandResult(None, mavlink.MAV_RESULT_DENIED,
                                 f"flying (force {FORCE_DISARM:.0f})")
        return CommandResult(Request.DISARM, mavlink.MAV_RESULT_ACCEPTED)

    def setpoint_source_ok(self, msg) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED addressed to us from a command source."""
        return self.addressed_to_us(msg) and self.allowed(msg.get_srcSystem(),
                                                           msg.get_srcComponent())

    def status_text(self, severity: int, text: str) -> None:
        data = text.encode("ascii", "replace")[:STATUSTEXT_MAX_CHARS]
        for link in [self.link, *self.extra_links]:
            link.send(link.mav.statustext_encode(severity, data))

    def announce(self, transition: Transition) -> None:
        """A STATUSTEXT for one failsafe transition."""
        self.status_text(_TRANSITION_SEVERITY[transition.new],
                         announcement(transition.new, transition.cause.value))


def heartbeat_fields(mode: Mode) -> tuple[int, int]:
    """(system_status, base_mode) of our HEARTBEAT in failsafe mode `mode`."""
    base_mode = 0 if mode is Mode.DISARMED else mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return HEARTBEAT_STATUS[mode], base_mode


def _command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"
