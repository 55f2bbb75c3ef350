"""The stock-PANS serial backend against a fake PANS board on a real pty: TLV polling and the shell's
lec stream; the pure lec parser on bytes written from the documented line layout."""

import time

import pytest

from locar.driver.base import NeighbourEvent, RangeReading
from locar.driver.pans_serial import LecParser, PansSerialLink
from locar.errors import LocarInputError


def _collect(link, seconds):
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        event = link.poll(0.05)
        if event is not None:
            out.append(event)
    return out


def test_lec_line_decodes_to_distances_and_other_lines_are_skipped():
    parser = LecParser()
    stream = b"dwm> lec\r\ndwm> DIST,2,AN0,0C1D,1.00,2.00,0.50,3.14,AN1,00A1,0.00,0.00,0.00,12.05,POS,0.50,0.60,0.70,55\r\n"
    stream += b"DIST,1,AN0,zz,1,2,3,4\r\nDIST,1,AN0,0001,0.00,0.00,0.00,0.99\r\n"
    got = [item for i in range(len(stream)) for item in parser.feed(stream[i : i + 1])]
    assert [[(d.node_address, d.distance_m) for d in g] for g in got] == [[(0x0C1D, 3.14), (0x00A1, 12.05)], [(1, 0.99)]]
    assert got[0][0].anchor_position_m == (1.0, 2.0, 0.5)
    assert parser.skipped_lines == 2  # the echoed "dwm> lec" and the malformed id


def test_tlv_polling_yields_distances_at_most_at_10_hz(fake_pans_board):
    board = fake_pans_board(distances=[(0x0C1D, 4.321, 90), (0x00A1, 0.987, 70)])
    link = PansSerialLink(str(board.link), own_id="0xBEEF", reconnect_interval_s=0.05)
    link.open(timeout_s=3)
    try:
        started = time.monotonic()
        events = _collect(link, 1.0)
        elapsed = time.monotonic() - started
    finally:
        link.close()
    ranges = [e for e in events if isinstance(e, RangeReading)]
    assert {(r.initiator, r.responder, r.distance_m, r.quality) for r in ranges} == {("0xBEEF", "0x0C1D", 4.321, 90.0), ("0xBEEF", "0x00A1", 0.987, 70.0)}
    assert 5 <= board.requests <= 10 * elapsed + 2
    assert link.tlv.skipped_bytes == 0


def test_tlv_link_survives_unplug(fake_pans_board):
    board = fake_pans_board(distances=[(5, 2.0, 100)])
    link = PansSerialLink(str(board.link), reconnect_interval_s=0.05)
    link.open(timeout_s=3)
    try:
        assert any(isinstance(e, RangeReading) for e in _collect(link, 0.4))
        board.unplug()
        time.sleep(0.3)
        board.plug()
        events = _collect(link, 0.8)
    finally:
        link.close()
    kinds = [e.kind for e in events if isinstance(e, NeighbourEvent)]
    assert kinds[:1] == ["disconnected"] and "connected" in kinds
    assert isinstance(events[-1], RangeReading)


def test_lec_mode_enters_the_shell_and_parses_the_stream(fake_pans_board):
    board = fake_pans_board(distances=[(0x1234, 6.5, 100)])
    link = PansSerialLink(str(board.link), mode="lec", own_id="me")
    link.open(timeout_s=3)
    try:
        events = _collect(link, 0.8)
    finally:
        link.close()
    assert board.shell and board.lec
    ranges = [e for e in events if isinstance(e, RangeReading)]
    assert ranges and all((r.initiator, r.responder, r.distance_m) == ("me", "0x1234", 6.5) for r in ranges)


def test_pans_link_refuses_rates_pans_cannot_deliver():
    with pytest.raises(LocarInputError, match="10 Hz"):
        PansSerialLink("/dev/null", poll_interval_s=0.05)
    with pytest.raises(LocarInputError, match="mode"):
        PansSerialLink("/dev/null", mode="uci")


def test_the_locar_backend_on_a_pans_board_says_which_backend_to_use(fake_pans_board):
    from locar.driver.serial_link import SerialLink
    from locar.errors import CommandError

    board = fake_pans_board(distances=[(5, 2.0, 100)])
    with pytest.raises(CommandError, match="--backend pans"):
        SerialLink(str(board.link), command_timeout_s=0.3).open(timeout_s=2)


def test_lec_entries_with_bad_values_are_dropped_and_counted_and_the_rest_of_the_line_kept():
    parser = LecParser()
    stream = (b"DIST,3,AN0,1A2B,0,0,0,nan,AN1,0002,0,0,0,2.50,AN2,0003,0,0,0,inf,POS,0,0,0,50\r\n"
              b"DIST,2,AN0,12345,0,0,0,2.0,AN1,0004,0,0,0,-1.0\r\n"  # a 17-bit address, a negative distance
              b"DIST,1,AN0,0005,nan,0,0,1.0\r\n"  # a NaN anchor position
              b"DIST,1,AN0,0x06,0,0,0,1.0\r\n"  # not hex as PANS prints it: the whole line is malformed
              b"DIST,1,AN0,0007,0,0,0,7.0\r\n")
    got = [[(d.node_address, d.distance_m) for d in g] for g in parser.feed(stream)]
    assert got == [[(2, 2.5)], [], [], [(7, 7.0)]]
    assert parser.bad_distances == 5 and parser.skipped_lines == 1


def test_lec_bad_entries_do_not_take_the_rest_of_the_chunk_along(fake_pans_board):
    # an address beyond 16 bits used to raise in board_node_id inside the decoding loop: the rest of the
    # chunk was lost (and a NaN distance was delivered as a reading)
    board = fake_pans_board(distances=[])
    link = PansSerialLink(str(board.link), mode="lec", own_id="me")
    link.open(timeout_s=3)
    try:
        time.sleep(0.3)
        board.write(b"DIST,1,AN0,1A2B,0,0,0,nan\r\nDIST,1,AN0,12345,0,0,0,2.0\r\n"
                    b"DIST,1,AN0,0003,0,0,0,3.0\r\nDIST,1,AN0,0004,0,0,0,4.0\r\n")
        ranges = [e for e in _collect(link, 0.5) if isinstance(e, RangeReading)]
    finally:
        link.close()
    assert [(r.responder, r.distance_m) for r in ranges] == [("0x0003", 3.0), ("0x0004", 4.0)]
    assert link.lec.bad_distances == 2 and link.handler_errors == 0
