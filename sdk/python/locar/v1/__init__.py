"""Generated code of the locar.v1 contract (``proto/locar/v1/*.proto``).

Regenerate with ``python3 scripts/gen_proto.py``; never edit the ``*_pb2*`` files by hand
(tests/contract fails when they are stale). Import the modules you need, e.g.
``from locar.v1 import envelope_pb2, types_pb2``; this package imports nothing eagerly so that
``import locar`` stays cheap.
"""
