"""The launch's runtime figures: the gaps between a robot's poses."""

from __future__ import annotations

import pytest

from nrobotic.messages import Pose
from nrobotic.platform.launch import _quantiles, pose_gaps_s
from nrobotic.platform.rundata import RunData


def test_pose_gaps_are_per_robot_by_stamp_whatever_the_order_of_arrival() -> None:
    data = RunData()
    stamps = {"a": [0.0, 0.05, 0.10, 0.60, 0.65], "b": [1.0, 1.05]}
    for rid, ss in stamps.items():
        for s in reversed(ss):  # arrival order does not matter
            data.add_pose(Pose(stamp_ns=int(s * 1e9), robot_id=rid, x=0.0, y=0.0,
                              theta=0.0))
    gaps = sorted(pose_gaps_s(data))
    assert gaps == pytest.approx([0.05, 0.05, 0.05, 0.05, 0.5])
    q = _quantiles(gaps)
    assert q["n"] == 5 and q["max"] == pytest.approx(0.5)
    assert pose_gaps_s(RunData()) == []
