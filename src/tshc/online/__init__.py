"""Online use of trained controllers: the controller a user runs step by step (:class:`Controller`), setpoints
served through goal tuples and control mirroring, partitioned controllers and routes (:mod:`tshc.online.route`).

Modules: :mod:`~tshc.online.controller` (reset, act, done, simulate, drive from a start pose),
:mod:`~tshc.online.setpoints` (plan, drive, act_setpoint, :class:`Plan`), :mod:`~tshc.online.mirror` (control
mirroring by the plant's symmetry), :mod:`~tshc.online.poses` (poses, start-pose distance, obstacles),
:mod:`~tshc.online.partitions` (partitioned files and their dispatcher)."""

from tshc.online.controller import Controller, angle_branches
from tshc.online.mirror import in_reflected_half, mirror_controls, mirror_obstacles, mirror_state
from tshc.online.partitions import (
    DISPATCH_RULES,
    PARTITION_FORMAT,
    PartitionedController,
    check_partition,
    is_partition,
    load_any,
    read_partition,
)
from tshc.online.poses import HEADING_WEIGHT, check_pose, nearest_start, obstacles_from, start_distance
from tshc.online.setpoints import Plan, SetpointError, normalised_cost, setpoint_errors

__all__ = [
    "DISPATCH_RULES",
    "HEADING_WEIGHT",
    "PARTITION_FORMAT",
    "Controller",
    "PartitionedController",
    "Plan",
    "SetpointError",
    "angle_branches",
    "check_partition",
    "check_pose",
    "in_reflected_half",
    "is_partition",
    "load_any",
    "mirror_controls",
    "mirror_obstacles",
    "mirror_state",
    "nearest_start",
    "normalised_cost",
    "obstacles_from",
    "read_partition",
    "setpoint_errors",
    "start_distance",
]
