"""The LocAR serial backend against a fake board on a real pseudo-terminal (conftest.FakeLocarBoard):
typed AT commands and checked replies, every report format, reboot detection, unplug/replug."""

import random
import time

import numpy as np
import pytest

from locar.driver.base import NeighbourEvent, RangeReading
from locar.driver.serial_link import SerialLink, parse_key_values, parse_status
from locar.errors import CommandError, DeviceError, DeviceNotFoundError, LocarInputError


def _wait(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def _collect(link, seconds):
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        event = link.poll(0.05)
        if event is not None:
            out.append(event)
    return out


def _ranges(events):
    return [e for e in events if isinstance(e, RangeReading)]


@pytest.fixture
def link_to(request):
    links = []

    def make(board, **kwargs):
        link = SerialLink(str(board.link), command_timeout_s=1.0, reconnect_interval_s=0.05, **kwargs)
        link.open(timeout_s=3)
        links.append(link)
        return link

    yield make
    for link in links:
        link.close()


def test_typed_commands_send_the_documented_lines_and_parse_replies(fake_board, link_to):
    board = fake_board(board_id=7)
    link = link_to(board)
    assert link.board_id == 7 and link.node_id == "0x0007"  # probed with AT+ID on open
    link.set_id(12)
    link.set_rate(50)
    link.set_timeout(9000)
    link.calibrate(16450)
    link.start_uwb()
    assert board.commands[-5:] == ["AT+ID 12", "AT+RATE 50", "AT+TIMEOUT 9000", "AT+CALIBRATE 16450", "AT+STARTUWB"]
    assert link.node_id == "0x000C"
    status = link.status()
    assert status["state"] == "active" and status["period_ms"] == 50 and status["neighbors"] == 2
    assert link.version()["firmware"] == "0.1.0" and link.version()["report"] == "1"
    neighbours = link.neighbors()
    assert [(n.node, n.range_m, n.wants_ranging) for n in neighbours] == [("0x0003", 2.5, True), ("0x0009", 7.125, True), ("0x002C", None, False)]
    assert link.board_time_ms() >= 0


def test_status_reads_uart_dropped_when_the_board_sends_it_and_works_without_it(fake_board, link_to):
    board = fake_board()
    link = link_to(board)
    older = link.status()  # firmware from before the key: everything else still parses
    assert "uart_dropped" not in older and older["settings"] == "loaded" and older["period_ms"] == 100
    board.uart_dropped = 4294967295
    newer = link.status()
    assert newer["uart_dropped"] == 4294967295 and newer["settings"] == "loaded"
    assert {k: v for k, v in newer.items() if k != "uart_dropped"} == older


def test_counters_reads_every_counter_of_at_counters_and_an_older_board_refuses_the_command(fake_board, link_to):
    board = fake_board()
    link = link_to(board)
    board.counters = {"uart_dropped": 0, "uart_rx_dropped": 4294967295, "bad_lines": 2, "bad_frames": 5,
                      "tx_errors": 1, "foreign_frames": 40, "adverts_heard": 7}
    assert link.counters() == board.counters
    assert board.commands[-1] == "AT+COUNTERS"
    assert "bad_lines" not in link.status()  # AT+STATUS is as it was
    board.counters = None  # firmware from before AT+COUNTERS
    with pytest.raises(CommandError, match="unknown command AT\\+COUNTERS"):
        link.counters()
    assert link.command("AT") == []  # still in step


def test_parse_key_values_keeps_firmware_integers_and_never_raises_on_mutated_lines():
    line = ("state=active,ble=1,uwb=1,wish=0,neighbors=2,period_ms=100,energy_mj=1600,rejected=0,"
            "settings=defaults-empty,uart_dropped=4294967295")
    fields = parse_key_values(line)
    assert fields["state"] == "active" and fields["settings"] == "defaults-empty"
    assert fields["neighbors"] == 2 and fields["uart_dropped"] == 4294967295
    # integers only as the firmware writes them; anything else stays text, nothing is guessed
    assert parse_key_values("a=+7,b= 7,c=7_0,d=1.5,e=,f=-3,=9,g,h=x=1") == {
        "a": "+7", "b": " 7", "c": "7_0", "d": "1.5", "e": "", "f": -3, "h": "x=1"}
    rnd = random.Random(5)
    alphabet = "=,-+_ .0123456789abcdefxyz\x00\udcff"
    for _ in range(3000):
        text = list(line)
        for _ in range(rnd.randint(1, 6)):
            text.insert(rnd.randrange(len(text) + 1), rnd.choice(alphabet))
            if rnd.random() < 0.5:
                del text[rnd.randrange(len(text))]
        for key, value in parse_key_values("".join(text)).items():
            assert key and "," not in key and "=" not in key
            assert isinstance(value, str) or (type(value) is int and abs(value) < 10**20)
    # the same decoder reads +COUNTERS payloads; parse_status is its older name, kept for callers
    assert parse_key_values("uart_dropped=0,bad_lines=4294967295") == {"uart_dropped": 0, "bad_lines": 4294967295}
    assert parse_status is parse_key_values


def test_a_binary_reply_spanning_several_frames_is_collected_until_ok(fake_board, link_to):
    # 32 neighbours: AT+NEIGHBORS is about 1.3 KB, more than two 512-byte REPLY frames
    board = fake_board(peers={60000 + i: 1.0 + i for i in range(32)})
    link = link_to(board)
    link.set_format("binary")
    before = board.reply_frames
    neighbours = link.neighbors()
    assert board.reply_frames - before >= 3
    assert [n.node for n in neighbours] == [f"0x{60000 + i:04X}" for i in range(32)] + ["0x002C"]
    assert [n.range_m for n in neighbours[:32]] == [1.0 + i for i in range(32)]
    assert link.command("AT") == []  # the link is still in step: nothing of the long reply is left over


def test_error_replies_and_silence_raise_command_error(fake_board, link_to):
    board = fake_board()
    link = link_to(board)
    with pytest.raises(CommandError) as info:
        link.command("AT+BOGUS")
    assert info.value.reply.startswith("ERROR unknown command AT+BOGUS")
    with pytest.raises(CommandError, match="expected a node id"):
        link.command("AT+ID 0")
    board.mute = True
    started = time.monotonic()
    with pytest.raises(CommandError, match="no complete reply within 0.3 s"):
        link.command("AT+STATUS", timeout_s=0.3)
    assert time.monotonic() - started < 1.0
    board.mute = False
    assert link.get_id() == 7  # a late reply of the timed-out command is not taken for this one


def test_a_late_reply_is_not_taken_for_the_next_commands(fake_board, link_to):
    board = fake_board(board_id=7)
    link = link_to(board)
    board.reply_delay_s = 0.4
    with pytest.raises(CommandError, match="no complete reply"):
        link.command("AT+STATUS", timeout_s=0.2)
    assert link.get_id() == 7  # the +STATUS reply arriving first is recognised and dropped
    assert link.late_replies == 1
    with pytest.raises(CommandError, match="no complete reply"):
        link.command("AT+NEIGHBORS", timeout_s=0.2)
    with pytest.raises(CommandError, match="unknown command AT\\+BOGUS"):
        link.command("AT+BOGUS", timeout_s=2.0)  # an unnamed ERROR is this command's own
    assert link.late_replies == 2


def test_a_late_bare_ok_does_not_acknowledge_the_next_command(fake_board, link_to):
    # A setting's whole reply is "OK": nothing in it names its command. Before resynchronisation the late
    # OK of AT+STOPUWB was taken for the unknown command's reply, and every later reply came one behind.
    board = fake_board(board_id=7)
    link = link_to(board)
    board.reply_delay_s = 0.4
    with pytest.raises(CommandError, match="no complete reply") as info:
        link.command("AT+STOPUWB", timeout_s=0.2)
    assert info.value.timed_out
    with pytest.raises(CommandError, match="unknown command AT\\+BOGUS") as info:
        link.command("AT+BOGUS", timeout_s=3.0)
    assert not info.value.timed_out
    assert link.late_replies == 1
    board.reply_delay_s = 0.0
    link.set_rate(100)
    assert board.rate_ms == 100 and link.get_id() == 7
    assert board.commands[-5:] == ["AT+STOPUWB", "AT+VERSION", "AT+BOGUS", "AT+RATE 100", "AT+ID"]  # one resync only


def test_an_unanswered_resync_keeps_the_command_unsent(fake_board, link_to):
    board = fake_board(board_id=7)
    link = link_to(board)
    board.mute = True
    with pytest.raises(CommandError, match="no complete reply"):
        link.command("AT+RATE 100", timeout_s=0.2)
    with pytest.raises(CommandError, match="out of step .* did not answer AT\\+VERSION") as info:
        link.set_rate(200)
    assert info.value.timed_out
    assert "AT+RATE 200" not in board.commands  # a board that does not answer is not sent more settings
    board.mute = False
    link.set_rate(300)
    assert board.rate_ms == 300 and link.get_id() == 7


def test_settings_are_validated_before_anything_is_sent(fake_board, link_to):
    board = fake_board()
    link = link_to(board)
    sent = len(board.commands)
    for call in (lambda: link.set_rate(5), lambda: link.set_id(0), lambda: link.set_format("xml"),
                 lambda: link.set_channel(6), lambda: link.configure(rate=100), lambda: link.command("AT\r\nAT+REBOOT")):
        with pytest.raises(LocarInputError):
            call()
    assert len(board.commands) == sent


@pytest.mark.parametrize("fmt", ["text", "json", "binary"])
def test_ranges_arrive_in_every_format_with_host_and_board_time(fake_board, link_to, fmt):
    board = fake_board(board_id=7, peers={3: 2.5, 8: 7.125})
    link = link_to(board)
    link.set_format(fmt)
    link.start_uwb()
    assert link.status()["state"] == "active"  # replies decode in the new format too
    before = time.time()
    ranges = _ranges(_collect(link, 0.5))
    assert len(ranges) >= 6
    pairs = {(r.initiator, r.responder, r.distance_m) for r in ranges}
    # peer 3 is odd: the fake reports it as an exchange the board initiated
    assert pairs == {("0x0007", "0x0003", 2.5), ("0x0008", "0x0007", 7.125)}
    assert all(r.rssi_dbm == -70.0 and r.board_time_s is not None for r in ranges)
    # host time = board time + a latency-robust offset: close to when it arrived, never in the future
    assert all(before - 0.2 < r.host_time_s <= time.time() + 0.01 for r in ranges)
    assert link.decoder.skipped_bytes == 0 and link.decoder.bad_lines == 0
    proto = ranges[0].to_proto()
    assert proto.distance_m == ranges[0].distance_m and proto.initiator_id == ranges[0].initiator


def test_reboot_by_banner_and_by_timestamps_resyncs_and_resumes_ranging(fake_board, link_to):
    board = fake_board(board_id=7, peers={3: 2.0})
    link = link_to(board)
    link.start_uwb()
    assert _ranges(_collect(link, 1.2))
    offset_before = link.board_clock.offset_s
    board.reboot(banner=True)  # the board forgets it was ranging; the link restarts it
    events = _collect(link, 0.8)
    reboots = [e for e in events if isinstance(e, NeighbourEvent) and e.kind == "board_reboot"]
    assert len(reboots) == 1 and "boot banner" in reboots[0].detail
    assert _wait(lambda: board.ranging, 2.0)
    after = _ranges(_collect(link, 0.5))
    assert after and all(r.board_time_s < 2.0 for r in after)
    assert link.board_clock.offset_s == pytest.approx(offset_before + 1.2, abs=0.3)
    # a reboot whose banner was lost (cable out at the time) shows as timestamps going back
    board.reboot(banner=False)
    board.ranging = True
    events = _collect(link, 0.5)
    reboots = [e for e in events if isinstance(e, NeighbourEvent) and e.kind == "board_reboot"]
    assert len(reboots) == 1 and "went back" in reboots[0].detail
    assert link.reboots == 2


def test_streammode_0_repeats_are_dropped_and_old_ranges_are_not_reboots(fake_board, link_to):
    board = fake_board(board_id=7, peers={3: 2.0, 4: 4.0})
    board.stale_peers = {4}  # peer 4 went quiet: its last range is repeated with its old time
    link = link_to(board)
    link.start_uwb()
    time.sleep(1.3)  # the repeated measurement is now more than a second older than the fresh ones
    events = _collect(link, 0.6)
    ranges = _ranges(events)
    assert len([r for r in ranges if r.initiator == "0x0004"]) == 1  # delivered once, not every tick
    assert len([r for r in ranges if r.responder == "0x0003"]) >= 5
    assert link.repeated_reports >= 20 and link.reboots == 0
    assert not [e for e in events if isinstance(e, NeighbourEvent) and e.kind == "board_reboot"]


def test_unplug_and_replug_keeps_the_stream(fake_board, link_to):
    board = fake_board(board_id=5, peers={6: 3.0}, fmt=2)
    link = link_to(board)
    link.start_uwb()
    assert _ranges(_collect(link, 0.3))
    board.unplug()
    with pytest.raises(DeviceError):  # no port: commands fail clearly instead of hanging
        link.command("AT+STATUS", timeout_s=0.3)
    time.sleep(0.3)
    board.plug()
    events = _collect(link, 1.0)
    kinds = [e.kind for e in events if isinstance(e, NeighbourEvent)]
    assert "disconnected" in kinds and kinds[-1] == "connected"
    assert _ranges(events[kinds.index("disconnected"):]), "ranges continue after the replug"
    assert link.status()["state"] == "active"
    assert link.disconnects == 1 and link.connects == 2


def test_open_fails_clearly_without_a_port(tmp_path):
    link = SerialLink(str(tmp_path / "nothing"), reconnect_interval_s=0.05)
    with pytest.raises(DeviceNotFoundError) as info:
        link.open(timeout_s=0.3)
    assert info.value.identifier == str(tmp_path / "nothing")


def test_open_fails_clearly_when_nothing_answers_like_a_locar_board(fake_board):
    board = fake_board()
    board.mute = True
    link = SerialLink(str(board.link), command_timeout_s=0.3)
    with pytest.raises(CommandError, match="AT\\+ID.*LocAR firmware.*--backend pans"):
        link.open(timeout_s=2)
    assert link._thread is None


def test_a_second_program_on_the_same_port_is_refused(fake_board, link_to):
    board = fake_board()
    link_to(board)
    second = SerialLink(str(board.link), reconnect_interval_s=0.05)
    with pytest.raises(DeviceNotFoundError, match="exclusively lock"):
        second.open(timeout_s=0.3)


def test_a_backlog_read_on_connecting_maps_to_the_measurement_times(fake_board):
    board = fake_board(board_id=7, peers={3: 2.0})
    board.ranging = True  # ranging before any host reads: the reports wait in the pty
    time.sleep(1.0)
    link = SerialLink(str(board.link), command_timeout_s=1.0, probe=False)
    link.open(timeout_s=2)
    try:
        ranges = _ranges(_collect(link, 0.3))
    finally:
        link.close()
    backlog = [r for r in ranges if r.board_time_s < 0.9]
    assert len(backlog) >= 10
    offsets = [r.host_time_s - r.board_time_s for r in backlog]
    # one offset for all of them (they arrived at once but were measured 50 ms apart)
    assert max(offsets) - min(offsets) < 0.02
    assert backlog[-1].host_time_s - backlog[0].host_time_s > 0.5


@pytest.mark.parametrize("fmt", [0, 2])
def test_line_noise_on_the_port_is_skipped_and_counted_not_fatal(fake_board, link_to, fmt):
    board = fake_board(board_id=7, peers={3: 2.0}, fmt=fmt)
    link = link_to(board)
    link.start_uwb()
    rng = np.random.default_rng(11)
    for _ in range(20):
        board.write(rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes() + b"\r\n")
        time.sleep(0.02)
    ranges = _ranges(_collect(link, 0.6))
    assert ranges and all(r.distance_m == 2.0 for r in ranges)  # noise never turns into a range
    assert link.decoder.skipped_bytes > 0 and link.handler_errors == 0
    assert link.get_id() == 7  # and commands still work


def _format3_frame(t_s: float, distance_m: float = 1.0) -> bytes:
    from locar.driver import framing
    from locar.v1 import envelope_pb2

    env = envelope_pb2.Envelope(sender_id="7")
    env.range.initiator_id, env.range.responder_id = "7", "3"
    env.range.time_s, env.range.distance_m = t_s, distance_m
    record = env.SerializeToString()
    return framing.encode_frame(framing.FRAME_RANGE_PB, bytes([len(record)]) + record)


def test_a_poison_report_neither_kills_the_link_nor_takes_its_chunk_along(fake_board, link_to):
    # A FORMAT 3 range at time_s=inf and a JSON line with t_ms=1e400 used to raise OverflowError out of
    # the decoder: the rest of the chunk was lost uncounted, and the bad bytes stayed at the front of the
    # decoder's buffer, so nothing (ranges or command replies) was ever decoded again.
    from locar.driver import framing

    board = fake_board(board_id=7, peers={})
    link = link_to(board)

    def good(t_ms):
        return framing.encode_text(framing.RangeReport(7, 3, 4.2, -80, t_ms, True))

    poison_json = b'{"v":1,"type":"range","t_ms":1e400,"self":7,"peer":3,"range_m":1.0,"rssi":-80,"role":"I"}\r\n'
    board.write(good(1000) + _format3_frame(float("inf")) + good(1100) + poison_json + good(1200))
    board.write(_format3_frame(2.5, 2.0) + good(1300))
    ranges = _ranges(_collect(link, 0.5))
    assert [(r.board_time_s, r.distance_m) for r in ranges] == [(1.0, 4.2), (1.1, 4.2), (1.2, 4.2), (2.5, 2.0), (1.3, 4.2)]
    assert link.decoder.bad_records == 1 and link.decoder.bad_lines == 1 and link.handler_errors == 0
    assert link.get_id() == 7  # replies still decode


class _Replies:
    """Make a fake board answer some commands with the given reply lines."""

    def __init__(self, board, replies: dict[str, list[str]]):
        self.board, self.replies, self.execute = board, replies, board.execute
        board.execute = self

    def __call__(self, line: str) -> None:
        if line in self.replies:
            return self.board.reply(self.replies[line])
        return self.execute(line)


@pytest.mark.parametrize(
    "command, reply, call",
    [
        ("AT+ID", "+ID:banana", lambda link: link.get_id()),
        ("AT+ID", "+ID:70000", lambda link: link.get_id()),
        ("AT+TIME", "+TIME:soon", lambda link: link.board_time_ms()),
        ("AT+TIME", "+TIME:-5", lambda link: link.board_time_ms()),
        ("AT+NEIGHBORS", "+NEIGHBOR:x,-80,1.0,5,1,3,0", lambda link: link.neighbors()),
        ("AT+NEIGHBORS", "+NEIGHBOR:70000,-80,1.0,5,1,3,0", lambda link: link.neighbors()),
        ("AT+NEIGHBORS", "+NEIGHBOR:3,-80,far,5,1,3,0", lambda link: link.neighbors()),
        ("AT+NEIGHBORS", "+NEIGHBOR:3,-80,nan,5,1,3,0", lambda link: link.neighbors()),
        ("AT+NEIGHBORS", "+NEIGHBOR:3,-80,1.0,5,1,3,1e9", lambda link: link.neighbors()),
    ],
)
def test_a_malformed_reply_raises_command_error_naming_command_and_reply(fake_board, link_to, command, reply, call):
    board = fake_board(board_id=7)
    link = link_to(board)
    _Replies(board, {command: [reply, "OK"]})
    with pytest.raises(CommandError) as info:
        call(link)
    assert info.value.command == command and reply in info.value.reply
    board.execute = board.execute.execute
    assert link.get_id() == 7  # the link is still in step


def test_open_closes_the_link_when_the_probe_reply_is_malformed(fake_board):
    board = fake_board(board_id=7)
    _Replies(board, {"AT+ID": ["+ID:banana", "OK"]})
    link = SerialLink(str(board.link), command_timeout_s=1.0)
    with pytest.raises(CommandError, match="'AT\\+ID' failed: malformed reply '\\+ID:banana'"):
        link.open(timeout_s=2)
    assert link._thread is None
    second = SerialLink(str(board.link), probe=False)  # the port is free again (it is opened exclusively)
    second.open(timeout_s=2)
    second.close()


def test_open_closes_the_link_whatever_the_probe_raises(fake_board, monkeypatch):
    board = fake_board(board_id=7)
    link = SerialLink(str(board.link), command_timeout_s=1.0)

    def broken_probe():
        raise RuntimeError("a bug in the probe")

    monkeypatch.setattr(link, "get_id", broken_probe)
    with pytest.raises(RuntimeError, match="a bug in the probe"):
        link.open(timeout_s=2)
    assert link._thread is None
    second = SerialLink(str(board.link), probe=False)
    second.open(timeout_s=2)
    second.close()
