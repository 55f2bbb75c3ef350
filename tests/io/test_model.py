"""Recording helpers on the in-memory model."""

import numpy as np
import pytest

from locar.errors import LocarInputError
from tests.eval.eval_synthetic import make_recording


def test_without_nodes_removes_every_trace_of_a_node_and_keeps_the_rest():
    rec = make_recording(mobile=2, static=2, beacons=1, duration_s=5.0)
    gone = rec.ids_of_kind("static")[0]
    out = rec.without_nodes([gone])
    assert gone not in out.node_ids and len(out.nodes) == len(rec.nodes) - 1
    assert gone not in set(out.vio.node.tolist()) | set(out.groundtruth.node.tolist())
    assert gone not in set(out.ranges.initiator.tolist()) | set(out.ranges.responder.tolist())
    kept = ~((rec.ranges.initiator == gone) | (rec.ranges.responder == gone))
    assert 0 < kept.sum() < len(rec.ranges)
    np.testing.assert_array_equal(out.ranges.range_m, rec.ranges.range_m[kept])
    np.testing.assert_array_equal(out.ranges.t, rec.ranges.t[kept])
    other = rec.ids_of_kind("mobile")[0]
    np.testing.assert_array_equal(out.vio.for_node(other).position, rec.vio.for_node(other).position)
    assert rec.without_nodes([]) is rec
    assert gone in rec.node_ids  # the original is untouched


def test_without_nodes_names_an_unknown_id():
    rec = make_recording(mobile=2, static=0, beacons=0, duration_s=2.0)
    with pytest.raises(LocarInputError, match="unknown node.*ghost"):
        rec.without_nodes(["ghost"])
