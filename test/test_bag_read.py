"""Reading fjr bags (fjr_bag/bag_read.py); a simulated run's bag: test_simulate.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from fjr_bag.bag_read import read_run
from fjr_bag.errors import BagError


def test_read_run_rejects_non_bags(tmp_path: Path) -> None:
    with pytest.raises(BagError):
        read_run(tmp_path)
