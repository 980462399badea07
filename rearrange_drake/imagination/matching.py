"""Observed objects to goal slots: an optimal assignment per class (duplicates included)."""

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

YAW_WEIGHT = 0.02  # m of travel one radian of turning is worth
UNASSIGNABLE = 1e6
OUT_OF_REACH = 1e3  # m-equivalent: a pair no arm can carry is taken only when nothing else is


def assign(observed, slots, carriable=None) -> list[int]:
    """For each observed (label, xy, yaw), the index of its slot, or -1.

    Only same-class pairs are allowed; the total travel (plus a little for turning) is minimal,
    so two forks swap slots only when that is shorter (scipy's linear_sum_assignment).
    carriable(pick_xy, place_xy) -> bool, when given, makes a pair it refuses cost
    OUT_OF_REACH more: of two forks before two arms, each goes to the slot its own arm
    reaches even where the other's is nearer (test_imagination:
    test_matching_keeps_each_object_within_its_arms_reach).
    """
    if not observed or not slots:
        return [-1] * len(observed)
    cost = np.full((len(observed), len(slots)), UNASSIGNABLE)
    for i, (label, xy, yaw) in enumerate(observed):
        for j, (s_label, s_xy, s_yaw) in enumerate(slots):
            if label == s_label:
                turn = abs(math.remainder(yaw - s_yaw, 2 * math.pi))
                cost[i, j] = math.hypot(xy[0] - s_xy[0], xy[1] - s_xy[1]) + YAW_WEIGHT * turn
                if carriable is not None and not carriable(xy, s_xy):
                    cost[i, j] += OUT_OF_REACH
    rows, cols = linear_sum_assignment(cost)
    out = [-1] * len(observed)
    for r, c in zip(rows, cols):
        if cost[r, c] < UNASSIGNABLE:
            out[r] = int(c)
    return out
