"""ServerConfig loading, token table and the team's deterministic merge helpers (no network)."""

from __future__ import annotations

import math

import pytest

from locar.errors import ConfigError
from locar_server.auth import TokenTable, bearer_token
from locar_server.config import ServerConfig, config_from_dict, load_config
from locar_server.localization_team import TeamState, VioEvent, first_tick_index, phone_seed


def test_config_file_round_trip(tmp_path):
    path = tmp_path / "serve.toml"
    path.write_text(
        '[server]\naddress = "0.0.0.0:6000"\nestimate_rate_hz = 5.0\n'
        '[teams]\nteam-a = "tok"\nteam-b = ["old", "new"]\n'
        '[mqtt]\nurl = "mqtt://127.0.0.1:1883"\nusername = "srv"\nestimate_rate_hz = 2.0\n'
        '[filter]\ndisplay_particles = 8\n'
    )
    config = load_config(path)
    assert config.address == "0.0.0.0:6000" and config.estimate_rate_hz == 5.0
    assert dict(config.tokens) == {"team-a": ("tok",), "team-b": ("old", "new")}
    assert config.broker_url == "mqtt://127.0.0.1:1883" and config.broker_username == "srv"
    assert config.mqtt_estimate_rate_hz == 2.0
    assert config.filter_config().display_particles == 8


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"server": {"estimate_rte_hz": 5}}, "server.estimate_rte_hz"),
        ({"mqtt": {"uri": "x"}}, "mqtt.uri"),
        ({"serv": {}}, "serv"),
        ({"teams": {"team-a": ""}}, "teams.team-a"),
        ({"server": {"estimate_rate_hz": -1.0}}, "estimate_rate_hz"),
        ({"mqtt": {"estimate_rate_hz": 0.0}}, "mqtt_estimate_rate_hz"),
        ({"server": {"max_message_bytes": 10}}, "max_message_bytes"),
        ({"server": {"tls_cert": "a.pem"}}, "tls_cert"),
        ({"server": {"invalid_sample_policy": "ignore"}}, "invalid_sample_policy"),
    ],
)
def test_config_errors_name_the_key(data, key):
    with pytest.raises(ConfigError) as info:
        config_from_dict(data)
    assert info.value.key == key


def test_token_table_and_bearer_parsing():
    table = TokenTable({"team-a": ("t1", "t2"), "team-b": ("t3",)})
    assert table.team_for("t2") == "team-a" and table.team_for("t3") == "team-b" and table.team_for("x") is None
    assert bearer_token([("authorization", "Bearer abc")]) == "abc"
    assert bearer_token([("authorization", "bearer  abc ")]) == "abc"
    assert bearer_token([("authorization", "Basic abc")]) is None
    assert bearer_token([]) is None


def test_phone_seed_is_stable_and_distinct():
    assert phone_seed(0, "team-a", "alice") == phone_seed(0, "team-a", "alice")
    seeds = {phone_seed(s, t, n) for s in (0, 1) for t in ("a", "b") for n in ("x", "y")}
    assert len(seeds) == 8 and all(0 <= s < 2**63 for s in seeds)


def test_first_tick_index_is_exact():
    for rate in (10.0, 3.0, 60.0, 7.5):
        for t in (0.0, 0.1, 0.3, 100.0, 100.05, 123.456789, -2.5):
            k = first_tick_index(t, rate)
            assert k / rate >= t and (k - 1) / rate < t


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class RecordingLocalizer:
    """Records the calls a phone filter makes (the real RelativeLocalizer is exercised end to end)."""

    def __init__(self, node: str) -> None:
        self.node, self.calls = node, []

    def add_vio(self, node, t, position, orientation, tracking=True):
        self.calls.append(("vio", node, t))

    def add_range_between(self, initiator, responder, t, distance_m, **quality):
        self.calls.append(("range", initiator, responder, t))
        return True

    def add_static_peer(self, node):
        self.calls.append(("static", node))

    def flush(self, until_t=None):
        self.calls.append(("flush", until_t))

    def estimates(self):
        return {}


def vio(node, t):
    return VioEvent(t, node, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def test_watermark_orders_sources_and_waits_for_silent_joiners_until_they_stall():
    clock = FakeClock()
    team = TeamState("t", make_localizer=RecordingLocalizer, stall_timeout_s=1.0, clock=clock)
    a = team.add_phone("a", 10.0)
    team.add_phone("b", 10.0)
    team.push("a", vio("a", 1.00), local=True)
    team.push("a", vio("a", 1.25), local=True)
    # b joined but sent nothing: nothing may be released yet.
    assert team.release()[0] == []
    team.push("b", vio("b", 1.10), local=True)
    events, until = team.release()
    assert [(e.node, e.t) for e in events] == [("a", 1.00)] and until == 1.10
    ticks = team.process(events, until)
    assert [t.t for t in ticks if t.display == "a"] == [1.0]
    assert a.localizer.calls == [("vio", "a", 1.00), ("flush", 1.0)]
    # b goes silent: after the stall timeout a alone moves the watermark.
    clock.now = 2.0
    team.push("a", vio("a", 1.6), local=True)
    events, until = team.release()
    assert [(e.node, e.t) for e in events] == [("b", 1.10), ("a", 1.25)]
    # A sample older than the release point is late (still delivered, counted).
    assert team.push("b", vio("b", 1.2), local=True) is False and team.stats.late == 1
    assert math.isfinite(until)


def test_a_churn_of_silent_joiners_holds_the_team_back_for_a_bounded_share_of_the_time():
    """A phone stuck in a join-and-drop loop (or ids invented to join and say nothing) is always a
    fresh silent joiner; each one alone would hold the watermark for up to the stall timeout."""
    clock = FakeClock()
    team = TeamState("t", make_localizer=RecordingLocalizer, stall_timeout_s=1.0, clock=clock)
    team.add_phone("a", 10.0)
    held_steps, steps = 0, 300
    for k in range(steps):  # 30 s in 0.1 s steps; a new silent joiner every 0.5 s, each gone after 0.4 s
        clock.now = k * 0.1
        if k % 5 == 0:
            team.add_phone(f"silent-{k}", 10.0)
        if k % 5 == 4:
            team.remove_phone(f"silent-{k - 4}")
        team.push("a", vio("a", 100.0 + clock.now), local=True)
        team.release()
        held_steps += team.released_until < 100.0 + clock.now - 0.05
    # The first second holds (the budget is the stall timeout), then about a tenth of the time.
    assert 10 <= held_steps <= 0.15 * steps, held_steps
    assert team.stats.silent_hold_capped > 0.6 * steps  # silent joiners are there in 4 steps of 5
    # Once the churn stops, a newcomer that sends nothing holds again (the budget refilled).
    for name in list(team.sources):
        if name.startswith("silent-"):
            team.remove_phone(name)
    for k in range(steps, steps + 120):
        clock.now = k * 0.1
        team.push("a", vio("a", 100.0 + clock.now), local=True)
        team.release()
    team.add_phone("late-joiner", 10.0)
    team.push("a", vio("a", 100.0 + clock.now + 0.1), local=True)
    assert team.release()[0] == []


def test_ranges_that_waited_too_long_are_shed_but_vio_is_kept():
    from locar_server.localization_team import RangeEvent

    clock = FakeClock()
    team = TeamState("t", make_localizer=RecordingLocalizer, max_lag_s=2.0, clock=clock)
    team.add_phone("a", 10.0)
    team.push("a", vio("a", 1.0), local=True, arrival=0.0)
    team.push("a", RangeEvent(1.0, "a", "b", 3.0), local=True, arrival=0.0)
    team.push("a", RangeEvent(1.1, "a", "b", 3.0), local=True, arrival=2.5)
    team.push("a", vio("a", 2.0), local=True, arrival=2.5)
    clock.now = 3.0  # the first two waited 3 s, the others 0.5 s (a is silent: everything is released)
    events, _ = team.release()
    assert [(type(e).__name__, e.t) for e in events] == [("VioEvent", 1.0), ("RangeEvent", 1.1), ("VioEvent", 2.0)]
    assert team.stats.shed == 1 and team.sources["a"].shed == 1


def test_remote_sources_are_capped():
    team = TeamState("t", make_localizer=RecordingLocalizer, max_remote_sources=1, clock=FakeClock())
    team.add_phone("a", 10.0)
    assert team.push("r1", vio("r1", 1.0), local=False)
    assert not team.push("r2", vio("r2", 1.0), local=False)
    assert team.stats.remote_refused == 1 and "r2" not in team.sources
    assert team.push("r1", vio("r1", 1.1), local=False)


def test_peer_vio_is_thinned_but_resets_are_kept():
    from locar_server.localization_team import PhoneFilter

    phone = PhoneFilter("a", RecordingLocalizer("a"), 10.0, peer_vio_rate_hz=10.0)
    own = [VioEvent(1.0 + k / 60, "a", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)) for k in range(12)]
    peer = [VioEvent(1.0 + k / 60, "b", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), relocalized=(k == 3)) for k in range(12)]
    kept = [e for e in sorted(own + peer, key=lambda e: (e.t, e.node)) if phone.wants(e)]
    assert sum(e.node == "a" for e in kept) == 12
    # b: 10 Hz, the reset at 1.05 kept and the 10 Hz grid restarting from it.
    assert [round(e.t, 4) for e in kept if e.node == "b"] == [1.0, 1.05, 1.15]


def test_an_exchange_both_phones_uploaded_reaches_each_filter_once():
    """Both boards report every exchange, so phones a and b both upload the a-b range; each phone's
    filter (a real RelativeLocalizer) keeps its own board's report and drops the teammate's copy."""
    from locar.core.config import FilterConfig
    from locar.localizer import RelativeLocalizer
    from locar_server.localization_team import RangeEvent

    def make(node, **_site):
        return RelativeLocalizer(node, config=FilterConfig(display_particles=4, target_particles=32,
                                                           target_particles_min=16), seed=0)

    team = TeamState("t", make_localizer=make, clock=FakeClock())
    phones = {node: team.add_phone(node, 10.0) for node in ("a", "b")}
    for node in ("a", "b"):
        team.push(node, vio(node, 1.0), local=True)
    team.push("a", RangeEvent(1.20, "a", "b", 3.00), local=True)  # a's board: a initiated
    team.push("b", RangeEvent(1.21, "a", "b", 3.03), local=True)  # b's board: the same exchange
    team.push("b", RangeEvent(1.50, "b", "a", 3.10), local=True)  # an exchange only b's board reported
    for node in ("a", "b"):
        team.push(node, vio(node, 2.0), local=True)
    events, until = team.release()
    assert [e.reported_by for e in events if isinstance(e, RangeEvent)] == ["a", "b", "b"]
    team.process(events, until)
    for node in ("a", "b"):
        stats = phones[node].localizer.stats()
        assert (node, stats["ranges_received"], stats["duplicate_ranges"]) == (node, 2, 1)
