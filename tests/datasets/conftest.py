import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

DATASETS = Path(__file__).resolve().parents[2].parent / "shared" / "datasets"
TEST1 = DATASETS / "tiers-uwb-relative-localization" / "case_4" / "ros2" / "test1"
SHORTBAG = DATASETS / "tiers-uwb-cooperative-mrs" / "recorded_data" / "20221011" / "shortbag"
PROCESSED = DATASETS / "tiers-uwb-cooperative-mrs" / "processed" / "20221011_processed.csv"
CASE1 = DATASETS / "tiers-uwb-relative-localization" / "case_1" / "final_data.csv"


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data set not present at {path} (../shared/datasets is optional; see docs/datasets.md)")
    return path
