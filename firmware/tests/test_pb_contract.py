#!/usr/bin/env python3
"""ctest "pb_contract": the firmware's protobuf range envelopes (FORMAT 3) equal, byte for byte, what the
contract's generated Python code (locar.v1) serializes for the same values, and parse back to them.
Skips (exit 77) when the generated code is not importable."""
import subprocess
import sys

try:
    from locar.v1 import envelope_pb2, types_pb2
except ImportError as err:  # the SDK is not installed in this environment
    print(f"skip: locar.v1 not importable ({err})")
    sys.exit(77)

CASES = [  # self, sequence, report_ms, peer, range_mm, rssi (-128 = unknown), initiator, t_ms
    (1, 5, 1600, 2, 3012, -69, True, 1500),
    (513, 1, 0, 65534, -45, -128, False, 0),
    (7, 300, 4000000000, 9, 99999, 0, False, 3999999999),
    (7, 0, 12, 8, 0, -90, True, 11),
]


def expected(self_id, seq, report_ms, peer, mm, rssi, initiator, t_ms) -> bytes:
    sample = types_pb2.RangeSample(
        initiator_id=str(self_id if initiator else peer), responder_id=str(peer if initiator else self_id),
        time_s=t_ms / 1000.0, distance_m=mm / 1000.0)
    if rssi != -128:
        sample.rssi_dbm = float(rssi)
    env = envelope_pb2.Envelope(sender_id=str(self_id), sequence=seq, sent_time_s=report_ms / 1000.0, range=sample)
    return env.SerializeToString()


def main() -> int:
    out = subprocess.run([sys.argv[1]], check=True, capture_output=True, text=True).stdout.split()
    if len(out) != len(CASES):
        print(f"FAIL: {len(out)} vectors for {len(CASES)} cases")
        return 1
    for case, hexed in zip(CASES, out):
        got = bytes.fromhex(hexed)
        want = expected(*case)
        if got != want:
            print(f"FAIL {case}:\n firmware {got.hex(' ')}\n python   {want.hex(' ')}")
            return 1
        env = envelope_pb2.Envelope.FromString(got)
        assert env.WhichOneof("payload") == "range"
        print(f"ok {case}: {env.range.initiator_id}->{env.range.responder_id} {env.range.distance_m} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
