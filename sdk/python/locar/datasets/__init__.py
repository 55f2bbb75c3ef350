"""Importers of public UWB data sets, range-model fitting and antenna-delay calibration.

- :func:`import_tiers_bag` — a ROS 2 bag in the TIERS layout -> :class:`locar.io.model.Recording`.
- :func:`read_range_table` — plain CSV range tables (TIERS ``processed/*.csv``, ``case_1/final_data.csv``,
  or the generic ``t,initiator,responder,range_m,true_range_m`` form) -> :class:`RangePairs`.

Heavy imports (rosbags, scipy) happen inside the functions that need them.
"""

from __future__ import annotations

from locar.datasets.tiers import import_tiers_bag

__all__ = ["import_tiers_bag"]
