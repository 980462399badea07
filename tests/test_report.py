"""The report without a simulation: endings and exit status from the loop's state, one record
per object saying why it is left, strict SI JSON against report.schema.json, the figures,
the report page and progress lines."""

import dataclasses as dc
import io
import json
import math
import re

import cv2
import jsonschema
import numpy as np
import pytest

from conftest import observed, scene
from rearrange_drake import figures, report_page
from rearrange_drake.execution.state import Busy, Execution, MoveRecord, Phase
from rearrange_drake.models import TABLE_HEIGHT
from rearrange_drake.progress import Progress
from rearrange_drake.report import (EXIT_TIDY, EXIT_UNFINISHED, REPORT_VERSION, SCHEMA_PATH,
                                    RunReport, ending_of, ending_record, execution_record,
                                    exit_status, object_records, totals_record, wrap_yaw)
from rearrange_drake.scenario import ExecutionSpec, SimulationSpec, max_duration_for
from rearrange_drake.scene import CameraModel, GoalScene, GoalSlot, Move, Plan, SceneObservation

SCHEMA = json.loads(SCHEMA_PATH.read_text())
TOL = ExecutionSpec()  # 5 mm, 0.02 rad


def test_the_schema_is_a_valid_json_schema():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    assert SCHEMA["properties"]["version"] == {"const": REPORT_VERSION}


def test_yaws_lie_in_one_range():
    for yaw in np.linspace(-10, 10, 401):
        w = wrap_yaw(yaw)
        assert -math.pi < w <= math.pi
        assert (math.cos(w), math.sin(w)) == pytest.approx((math.cos(yaw), math.sin(yaw)))
    assert wrap_yaw(-math.pi) == pytest.approx(math.pi)
    assert wrap_yaw(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)  # [0, 2 pi) headings too


def test_the_cap_scales_with_the_number_of_objects_unless_given():
    auto = SimulationSpec()
    assert auto.max_duration == 0  # no fixed 2 s default
    assert max_duration_for(auto, 0) < max_duration_for(auto, 1) < max_duration_for(auto, 6)
    # The robot needs 12-20 simulated s per object, a few to park and look.
    assert max_duration_for(auto, 6) >= 6 * 20 + 10
    assert max_duration_for(SimulationSpec(max_duration=7.5), 6) == 7.5


def _fork_scene():
    obs, goal = scene([observed(0, "fork", (0.1, 0.1), 0.0)],
                      [GoalSlot("fork", (0.1, -0.1), 0.0)], [0])
    return obs, goal


def test_endings_follow_from_the_loop_state():
    obs, goal = _fork_scene()
    move = Move(0, "fork", "ur3", (0.1, 0.1, 0.0), (0.1, -0.1, 0.0), False)
    done = Execution(phase=Phase.DONE, round=1, reason="every object is within tolerance")
    assert ending_of(done, goal, Plan((), 1), obs) == "done"
    assert ending_of(dc.replace(done, round=0), goal, Plan((), 1), obs) == "nothing_to_do"
    assert ending_of(Execution(phase=Phase.MOVE, round=1), goal, Plan((move,), 1), obs) == \
        "time_limit"
    assert ending_of(Execution(phase=Phase.WAIT_PLAN), goal, Plan((), 0), obs) == "time_limit"
    spent = dc.replace(done, round=3, reason="max_rounds (3) spent")
    assert ending_of(spent, goal, Plan((move,), 4), obs) == "max_rounds"
    invalid = GoalScene((), (-1,), 1, "", "", (), -1, 0.0, None, "no imagined scene matched")
    gave_up = Execution(phase=Phase.DONE, reason="nothing more can be moved")
    assert ending_of(gave_up, invalid, Plan((), 1, ((0, "fork", "no goal"),)), obs) == "no_goal"
    empty = SceneObservation((), 1, 2.0, None, TABLE_HEIGHT)
    nothing = GoalScene((), (), 1, "", "", (), -1, 0.0, None, "nothing on the table to tidy")
    assert ending_of(dc.replace(done, round=0), nothing, Plan((), 1), empty) == "nothing_to_do"


def _pose(x, y, yaw):
    return {"xyz_m": [x, y, TABLE_HEIGHT], "yaw_rad": yaw, "tilt_rad": 0.0}


def _three_objects():
    """A fork at its slot, a knife mid-carry, an apple out of reach: the plant's objects, the
    last observation, the goal and the plan made from it."""
    objects = [{"name": "fork_0", "class": "fork", "initial": _pose(0.1, 0.1, 0.0),
                "final": _pose(0.1002, -0.1, 0.001)},
               {"name": "knife_0", "class": "knife", "initial": _pose(-0.1, 0.1, 0.5),
                "final": _pose(-0.15, 0.02, 0.7)},
               {"name": "apple_0", "class": "apple", "initial": _pose(0.4, 0.28, 0.0),
                "final": _pose(0.4, 0.28, 0.0)}]
    obs, goal = scene([observed(0, "fork", (0.1, -0.1), 0.0),
                       observed(1, "knife", (-0.1, 0.1), 0.5),
                       observed(2, "apple", (0.4, 0.28), 0.0)],
                      [GoalSlot("fork", (0.1, -0.1), 0.0), GoalSlot("knife", (-0.2, -0.1), 0.0),
                       GoalSlot("apple", (0.0, 0.0), 0.0)], [0, 1, 2])
    knife = Move(1, "knife", "ur3", (-0.1, 0.1, 0.5), (-0.2, -0.1, 0.0), False)
    plan = Plan((knife,), 1, ((2, "apple", "no arm reaches where it stands"),))
    fork_move = MoveRecord(1, 0, "fork", "ur3", False, 2.0, 14.0, True, ((0.1, 0.1),),
                           (0.1, 0.1, 0.0), (0.1, -0.1, 0.0))
    knife_move = MoveRecord(1, 1, "knife", "ur3", False, 14.0, 30.0, True, ((-0.1, 0.1),),
                            (-0.1, 0.1, 0.5), (-0.2, -0.1, 0.0))
    ex = Execution(phase=Phase.MOVE, round=1, records=(fork_move, knife_move),
                   busy=(Busy("ur3", 30.0, None, 1, (0, 0, 0, 0)),))
    return objects, obs, goal, plan, ex


def test_an_upturned_object_on_its_slot_is_not_within_tolerance():
    # random_both_3 of the dense tables: a cup knocked over, then carried upside down onto
    # its slot, was counted tidy on its position and yaw alone.
    objects, obs, goal, plan, ex = _three_objects()
    objects[0]["final"] = {**objects[0]["final"], "tilt_rad": 3.1407}
    fork = next(r for r in object_records(objects, goal, ex, plan, obs, TOL, "done")
                if r["name"] == "fork_0")
    assert fork["position_error_m"] <= TOL.position_tolerance and not fork["within_tolerance"]
    assert fork["status"] == "out_of_tolerance"
    assert "tilted 3.14 rad from upright" in fork["reason"]


def test_each_object_says_whether_it_is_within_tolerance_and_why_not():
    objects, obs, goal, plan, ex = _three_objects()
    rows = {r["name"]: r for r in object_records(objects, goal, ex, plan, obs, TOL,
                                                 "time_limit")}
    fork, knife, apple = rows["fork_0"], rows["knife_0"], rows["apple_0"]
    assert fork["status"] == "within_tolerance" and fork["reason"] is None
    assert fork["position_error_m"] == pytest.approx(0.0002) and fork["arms"] == ["ur3"]
    assert knife["status"] == "out_of_tolerance" and knife["reachable"]
    assert knife["reason"].endswith("time ran out while ur3 moved it")
    assert knife["position_error_m"] == pytest.approx(math.hypot(0.05, 0.12), abs=1e-6)
    assert apple["status"] == "out_of_reach" and not apple["reachable"]
    assert apple["reason"] == "no arm reaches where it stands" and apple["bystander"]
    # One record per object: initial, goal, final, errors together.
    assert knife["initial"] == objects[1]["initial"] and knife["goal"] == {
        "xy_m": [-0.2, -0.1], "yaw_rad": 0.0}
    # Exit 0 only when the loop ended on its own and every reachable object is tidy.
    assert exit_status("time_limit", rows.values()) == EXIT_UNFINISHED
    assert exit_status("done", rows.values()) == EXIT_UNFINISHED  # the knife
    tidy_knife = dict(knife, within_tolerance=True, status="within_tolerance")
    assert exit_status("done", [fork, tidy_knife, apple]) == EXIT_TIDY  # the apple: no reach
    assert exit_status("max_rounds", [fork, tidy_knife, apple]) == EXIT_UNFINISHED


def test_every_move_of_an_object_moved_through_a_buffer_keeps_its_name():
    from rearrange_drake.report import move_records
    # Two phones; phone_0 goes to a buffer spot, phone_1 takes its place, phone_0 goes on
    # towards its goal (a grasp there failed once) and is corrected from 5 cm short of it:
    # each move is named for the phone it carried.
    objects = [{"name": "cell_phone_0", "class": "cell phone", "initial": _pose(0.1, 0.1, 0.0),
                "final": _pose(-0.2, 0.1, 0.0)},
               {"name": "cell_phone_1", "class": "cell phone", "initial": _pose(0.1, -0.1, 0.0),
                "final": _pose(0.1, 0.1, 0.0)}]
    record = lambda k, frm, to, grasped, buffer=False: MoveRecord(
        1, k, "cell phone", "ur3", buffer, 0.0, 1.0, grasped, (), frm, to)
    records = [record(0, (0.1, 0.1, 0.0), (0.3, 0.25, 0.0), True, buffer=True),
               record(1, (0.1, -0.1, 0.0), (0.1, 0.1, 0.0), True),
               record(0, (0.301, 0.249, 0.0), (-0.2, 0.1, 0.0), False),
               record(0, (0.302, 0.25, 0.0), (-0.25, 0.1, 0.0), True),
               record(0, (-0.249, 0.1, 0.0), (-0.2, 0.1, 0.0), True)]
    names = [m["object"] for m in move_records(records, objects)]
    assert names == ["cell_phone_0", "cell_phone_1"] + ["cell_phone_0"] * 3


def test_a_push_tried_again_keeps_its_objects_name():
    """A push that did not move the phone (its arm's differential IK stuck) is planned again
    from where the phone still lay, and the phone then carried on: all three moves are the
    phone's (a push may leave its object at either end)."""
    from rearrange_drake.report import move_records
    objects = [{"name": "cell_phone_0", "class": "cell phone", "initial": _pose(0.21, 0.03, 0.0),
                "final": _pose(0.02, 0.05, 0.0)},
               {"name": "cell_phone_1", "class": "cell phone", "initial": _pose(-0.2, 0.0, 0.0),
                "final": _pose(-0.2, 0.0, 0.0)}]
    push = MoveRecord(1, 0, "cell phone", "ur3", True, 0.0, 1.0, None, (), (0.21, 0.03, 2.7),
                      (0.256, 0.007, 2.7), push=True)
    carry = MoveRecord(3, 0, "cell phone", "tiago", False, 2.0, 3.0, True, (),
                       (0.2558, 0.0077, 2.7), (0.02, 0.05, 0.0))
    names = [m["object"] for m in move_records([push, push, carry], objects)]
    assert names == ["cell_phone_0"] * 3


def test_an_object_whose_grasps_failed_says_so():
    objects, obs, goal, plan, ex = _three_objects()
    failed = dc.replace(ex.records[1], grasped=False)
    ex = dc.replace(ex, records=(ex.records[0], failed), busy=())
    rows = {r["name"]: r for r in object_records(objects, goal, ex, plan, obs, TOL,
                                                 "max_rounds")}
    assert rows["knife_0"]["reason"].endswith(
        "when the last round was spent; 1 of its grasps closed on nothing")
    assert rows["fork_0"]["reason"] is None


def test_a_robot_that_saw_an_object_tidy_is_told_apart_from_one_left_undone():
    objects, obs, goal, plan, ex = _three_objects()
    done = Execution(phase=Phase.DONE, round=2, records=ex.records)
    # The last look saw the knife at its slot; the plant has it 7 mm off: perception's error.
    seen = SceneObservation((obs.objects[0], dc.replace(obs.objects[1], xy=(-0.2, -0.1), yaw=0.0),
                             obs.objects[2]), 2, 40.0, None, TABLE_HEIGHT)
    objects[1]["final"] = _pose(-0.207, -0.1, 0.0)
    rows = object_records(objects, dc.replace(goal, capture_id=2), done,
                          Plan((), 2, plan.unmovable), seen, TOL, "done")
    knife = rows[1]
    assert knife["status"] == "out_of_tolerance"
    assert knife["reason"] == ("7.0 mm and 0.000 rad from its goal; the last look saw it 0.0 mm "
                               "and 0.000 rad off, within tolerance")
    ending = ending_record("done", dc.replace(done, reason="every object is within tolerance"),
                           goal, 150.0, rows)
    assert ending == {"name": "done", "exit_status": EXIT_UNFINISHED, "left": ["knife_0"],
                      "out_of_reach": ["apple_0"],
                      "reason": "every object is within tolerance as the robot saw it; in the "
                                "plant 1 reachable object(s) are out of tolerance"}


def test_totals_are_si_and_null_where_there_is_no_figure():
    objects, obs, goal, plan, ex = _three_objects()
    no_goal = GoalScene((), (-1, -1, -1), 1, "", "", (), -1, 0.0, None, "nothing matched")
    rows = object_records(objects, no_goal, ex, Plan((), 1), obs, TOL, "no_goal")
    assert {r["status"] for r in rows} == {"no_goal"}
    section = execution_record(ex, plan, objects, last_observation=obs)
    totals = totals_record(rows, section)
    assert totals["position_error_m_mean"] is None and totals["yaw_error_rad_max"] is None
    assert totals["collision_push_m_max"] is None and totals["collisions"] == 0
    assert section["unmovable"] == [{"object": "apple_0", "class": "apple",
                                     "why": "no arm reaches where it stands"}]
    assert [m["object"] for m in section["moves"]] == ["fork_0", "knife_0"]
    assert section["moves"][1]["t_start_s"] == 14.0


def test_reports_are_strict_json():
    with pytest.raises(ValueError):  # NaN is not JSON (Node's JSON.parse rejects it)
        RunReport({"realtime_factor": float("nan")}).to_json()


# ---------------------------------------------------------------- figures and the page

CAMERA = CameraModel(640, 480, 579.4, 579.4, 320.0, 240.0,
                     np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, TABLE_HEIGHT + 1.0],
                               [0, 0, 0, 1.0]]))


def _data() -> dict:
    objects, obs, goal, plan, ex = _three_objects()
    rows = object_records(objects, goal, ex, plan, obs, TOL, "time_limit")
    section = execution_record(ex, plan, objects, last_observation=obs)
    return {"scenario": {"name": "three", "source": "three.yaml", "seed": 0},
            "versions": {"rearrange_drake": "0", "drake": "1", "python": "3", "numpy": "2"},
            "ending": {"name": "time_limit", "reason": "the 30 s limit came", "exit_status": 3,
                       "left": ["knife_0"], "out_of_reach": ["apple_0"]},
            "tolerances": {"position_m": 0.005, "yaw_rad": 0.02, "tilt_rad": 0.05},
            "simulation": {"simulated_s": 30.0, "max_duration_s": 30.0,
                           "max_duration_automatic": False, "realtime_factor": None},
            "wall_time_s": 12.0, "robots": [{"name": "ur3", "kind": "ur3"}],
            "objects": rows, "totals": totals_record(rows, section), "execution": section,
            "perception": {"backend": "geometric", "captures": [
                {"capture_id": 1, "t_s": 1.9, "error": None, "objects": []}]},
            "goal": {"valid": True, "reason": None, "prompt": "a tidy table", "tidiness": 0.9,
                     "slots": [{"class": s.label, "xy_m": list(s.xy), "yaw_rad": s.yaw}
                               for s in goal.slots], "candidates": []},
            "timings": {"build_s": 1.0, "stage_s": {"perception": 0.5}, "stage_calls": {
                "perception": 1}}, "files": ["report.json", "replay.html"]}, ex


def _share(png: bytes, rgb_hex: str) -> float:
    image = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR),
                         cv2.COLOR_BGR2RGB).astype(int)
    want = np.array([int(rgb_hex[k:k + 2], 16) for k in (1, 3, 5)])
    return float(np.mean(np.abs(image - want).sum(axis=2) < 40))


def test_the_figures_mark_goals_reached_and_missed():
    data, ex = _data()
    table = np.full((480, 640, 3), 235, np.uint8)
    pngs = figures.run_figures(data, CAMERA, table, table, table, ex.records)
    assert set(pngs) == {"initial.png", "final.png", "imagined.png", "paths.png", "overlay.png"}
    for png in pngs.values():  # a title above and a legend below the 640 x 480 image
        image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (int(figures.FIG_SIZE[1] * figures.DPI),
                               int(figures.FIG_SIZE[0] * figures.DPI), 3)
    final = pngs["final.png"]
    assert _share(final, figures.WITHIN) > 0  # the fork's goal, reached
    assert _share(final, figures.OUTSIDE) > _share(final, figures.WITHIN)  # knife, apple: not
    assert _share(pngs["initial.png"], figures.OUTSIDE) == 0  # no goals at the start
    assert _share(pngs["paths.png"], figures.ARM_COLOURS[0]) > 0  # the UR3's colour
    no_image = figures.run_figures(data, CAMERA, table, table, None, ex.records)
    assert "overlay.png" not in no_image and "imagined.png" not in no_image


def test_the_report_page_holds_every_object_its_status_and_a_link_to_the_replay():
    data, ex = _data()
    page = report_page.render(data, {"final.png": b"\x89PNG fake"})
    table = page.split('<table id="objects">')[1].split("</table>")[0]
    assert table.count("<tr>") == 4  # the header and one row per object
    assert '<td class="status-out_of_reach">out of reach</td>' in table
    assert "time ran out while ur3 moved it" in table
    assert page.count('<rect class="move"') == len(data["execution"]["moves"])
    assert 'src="data:image/png;base64,' in page  # self-contained: nothing to fetch
    assert not re.search(r'(src|href)="(https?:)?//', page)
    assert 'href="replay.html"' in page and "ended: time_limit" in page
    data["files"] = ["report.json"]
    assert 'href="replay.html"' not in report_page.render(data, {})


# ---------------------------------------------------------------- progress

class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_progress_draws_a_bar_with_time_left_on_a_terminal():
    stream, clock = io.StringIO(), _Clock()
    progress = Progress(stream, tty=True, clock=clock)
    progress.sim(0.0, 150.0, "park, round 0", expected_end=50.0)
    clock.t = 10.0
    progress.sim(10.0, 150.0, "move, round 1", "1 move(s)", expected_end=50.0)
    line = stream.getvalue().split("\r")[-1]
    assert "|#####-" in line and "10.0 s of ~50 s (cap 150 s)" in line
    assert "~0:40 left" in line  # 40 simulated s to go at 1 wall s per simulated s
    progress.sim(20.0, 150.0, "done, round 1", final=True, expected_end=20.0)
    assert stream.getvalue().endswith("\n")


def test_progress_without_a_terminal_is_a_line_per_phase():
    stream = io.StringIO()
    progress = Progress(stream, tty=False, clock=_Clock())
    for k in range(50):
        progress.sim(0.1 * k, 60.0, "park, round 0" if k < 30 else "wait_plan, round 0")
    progress.sim(5.0, 60.0, "done, round 0", final=True)
    assert stream.getvalue().splitlines() == [
        "[simulate] t =   0.00 s (cap 60 s)  park, round 0",
        "[simulate] t =   3.00 s (cap 60 s)  wait_plan, round 0",
        "[simulate] t =   5.00 s (cap 60 s)  done, round 0"]
    quiet = io.StringIO()
    Progress(quiet, enabled=False).sim(1.0, 2.0, "park")
    assert quiet.getvalue() == ""


def test_bench_progress_counts_runs_and_estimates_the_rest():
    stream, clock = io.StringIO(), _Clock()
    progress = Progress(stream, tty=False, clock=clock)
    progress.count(0, 4, "runs", "bench e2e")
    clock.t = 30.0
    progress.count(1, 4, "runs", "bench e2e")
    assert stream.getvalue().splitlines()[-1] == \
        "[bench e2e] 1/4 runs done in 0:30, ~1:30 left"


def test_arm_self_contacts_merge_a_pairs_samples_into_episodes():
    from rearrange_drake.report import EPISODE_GAP, arm_self_contacts
    samples = [(1.0, "tiago", "body", "tiago", "torso_lift_link"),
               (1.05, "tiago", "body", "tiago", "torso_lift_link"),
               (1.05, "ur3", "left_finger", "ur3", "upper_arm_link"),
               (1.05 + 2 * EPISODE_GAP, "tiago", "body", "tiago", "torso_lift_link")]
    out = {tuple(e["bodies"]): e for e in arm_self_contacts(samples)}
    assert out[("body", "torso_lift_link")] == {
        "arms": ["tiago", "tiago"], "bodies": ["body", "torso_lift_link"], "t_first_s": 1.0,
        "t_last_s": round(1.05 + 2 * EPISODE_GAP, 3), "samples": 3, "episodes": 2}
    assert out[("left_finger", "upper_arm_link")]["episodes"] == 1
    assert arm_self_contacts([]) == []
