"""The phone-side check-in flow of a ground-truth round, as a pure state machine.

The reference app (Swift) and Python clients (simulated phones) run the same machine; shared test
vectors (``locar.testvectors``) pin their agreement. Time is the session clock in seconds.

    IDLE --round_opened--> GO_TO_TAG --tag held >= hold_s at >= min_confidence--> SUBMITTING
    SUBMITTING --accepted--> CHECKED_IN          SUBMITTING --rejected--> GO_TO_TAG (with reason)
    any --round_closed / deadline passed--> IDLE
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum


class FlowState(str, Enum):
    IDLE = "idle"
    GO_TO_TAG = "go_to_tag"
    SUBMITTING = "submitting"
    CHECKED_IN = "checked_in"


@dataclass(frozen=True)
class FlowConfig:
    min_confidence: float = 0.8
    hold_s: float = 1.0  # the tag must stay detected this long (users walking past don't count)


@dataclass(frozen=True)
class Flow:
    """Immutable snapshot; every transition returns a new one plus the actions to perform."""

    state: FlowState = FlowState.IDLE
    round_id: str = ""
    instruction: str = ""
    deadline_s: float = 0.0
    tag_id: int | None = None
    seen_since_s: float | None = None
    message: str = ""


def step(flow: Flow, event: dict, config: FlowConfig = FlowConfig()) -> tuple[Flow, list[str]]:
    """Apply one event (``{"type": ..., ...}``); returns (new flow, actions).

    Events: ``round_opened`` (round_id, instruction, deadline_s), ``tag_seen`` (t, tag_id, confidence),
    ``tag_lost`` (t), ``submit_result`` (accepted, reason), ``round_closed`` (round_id), ``tick`` (t).
    Actions: ``show_instruction``, ``submit_check_in``, ``show_accepted``, ``show_rejected``,
    ``round_over``. Unknown events are ignored (returned as no action), never raised on.
    """
    kind = event.get("type")
    if kind == "round_opened":
        fresh = Flow(FlowState.GO_TO_TAG, str(event["round_id"]), str(event.get("instruction", "")), float(event["deadline_s"]))
        return fresh, ["show_instruction"]
    if flow.state is FlowState.IDLE:
        return flow, []
    if kind == "round_closed" and event.get("round_id") == flow.round_id:
        return Flow(message="round closed"), ["round_over"]
    if kind in ("tick", "tag_seen", "tag_lost") and float(event["t"]) > flow.deadline_s:
        return Flow(message="round timed out"), ["round_over"]
    if flow.state is FlowState.GO_TO_TAG:
        if kind == "tag_seen":
            t = float(event["t"])
            if float(event["confidence"]) < config.min_confidence:
                return replace(flow, tag_id=None, seen_since_s=None), []
            if flow.tag_id != event["tag_id"] or flow.seen_since_s is None:
                flow = replace(flow, tag_id=int(event["tag_id"]), seen_since_s=t)
            if t - flow.seen_since_s >= config.hold_s:
                return replace(flow, state=FlowState.SUBMITTING), ["submit_check_in"]
            return flow, []
        if kind == "tag_lost":
            return replace(flow, tag_id=None, seen_since_s=None), []
        return flow, []
    if flow.state is FlowState.SUBMITTING and kind == "submit_result":
        if event.get("accepted"):
            return replace(flow, state=FlowState.CHECKED_IN, message="checked in"), ["show_accepted"]
        return replace(flow, state=FlowState.GO_TO_TAG, tag_id=None, seen_since_s=None, message=str(event.get("reason", "rejected"))), ["show_rejected"]
    return flow, []
