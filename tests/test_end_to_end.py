"""Whole runs in physics: the cutlery table tidied within tolerance, and the e2e benchmark's
figures."""

import json
import math

import jsonschema
import pytest

from rearrange_drake.batch.runs import build_runs
from rearrange_drake.bench.e2e import _summary, random_table, run_case
from rearrange_drake.execution.state import MoveRecord
from rearrange_drake.report import SCHEMA_PATH, UPRIGHT_TOLERANCE, move_owners
from rearrange_drake.run import run_scenario
from rearrange_drake.scenario import load_scenario, scenario_from_dict

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
SCHEMA = json.loads(SCHEMA_PATH.read_text())


@pytest.mark.slow
def test_cutlery_is_tidied_within_tolerance(tmp_path):
    # Under the automatic cap (150 s for 4 objects): it ends on its own, well before.
    scenario = load_scenario(ROOT / "scenarios" / "cutlery_ur3.yaml", ["outputs.replay=false"])
    report = run_scenario(scenario, tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    jsonschema.validate(saved, SCHEMA)
    assert saved["ending"]["name"] == "done" and report.exit_status == 0
    assert saved["ending"]["left"] == [] and saved["ending"]["out_of_reach"] == []
    assert saved["goal"]["valid"] and saved["execution"]["loop_end"] == \
        "every object is within tolerance"
    assert saved["simulation"]["simulated_s"] < 0.5 * saved["simulation"]["max_duration_s"]
    tol = scenario.execution
    assert saved["tolerances"] == {"position_m": tol.position_tolerance,
                                   "yaw_rad": tol.yaw_tolerance, "tilt_rad": UPRIGHT_TOLERANCE}
    ex = saved["execution"]
    for obj in saved["objects"]:
        assert obj["within_tolerance"] and obj["status"] == "within_tolerance", obj["name"]
        assert obj["position_error_m"] <= tol.position_tolerance
        assert obj["yaw_error_rad"] <= tol.yaw_tolerance
        assert obj["arms"] == ["ur3"] and not obj["bystander"]
    assert all(m["grasped"] and m["tracked"] for m in ex["moves"])
    # Each object moved once in the first round; through the kinect camera an object seen
    # more than position_tolerance - position_margin off its slot is corrected once in a
    # later round (fork_1 seen 3.2 mm off: the loop aims inside the tolerance it is judged by).
    names = sorted(o["name"] for o in saved["objects"])
    assert sorted(m["object"] for m in ex["moves"] if m["round"] == 1) == names
    corrections = [m["object"] for m in ex["moves"] if m["round"] > 1]
    assert len(set(corrections)) == len(corrections) and len(corrections) <= 1
    # The first look, with the arm parked, saw every object.
    assert len(saved["perception"]["captures"][0]["objects"]) == 4
    # The contact log saw the gripper hold each object; anything else it touched, it did not
    # push (a finger may brush a neighbour for a sample as it lets go).
    assert ex["arm_contact_samples"] > 4 * 20
    assert all(c["samples"] <= 3 for c in ex["collisions"])
    assert (saved["totals"]["bystander_disturbance_m_max"] or 0.0) <= 0.005
    # Every stage was timed, and physics is what is left of the simulation's wall time.
    stages = saved["timings"]["stage_s"]
    assert {"perception", "imagination", "planning", "trajectories", "parking",
            "physics_and_control"} <= set(stages)
    assert sum(stages.values()) == pytest.approx(saved["timings"]["simulate_s"], rel=0.01)
    assert {"initial.png", "final.png", "imagined.png", "paths.png", "overlay.png",
            "report.html"} <= set(saved["files"])


@pytest.mark.slow
def test_two_arms_end_on_their_own_under_the_automatic_cap(tmp_path):
    """mixed_two_arms: 7 moves shared by a UR3 and a TIAGo, about 132 simulated s (it used to
    hit a fixed 120 s limit mid-move and exit 0)."""
    scenario = load_scenario(ROOT / "scenarios" / "mixed_two_arms.yaml", ["outputs.replay=false"])
    report = run_scenario(scenario, tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    jsonschema.validate(saved, SCHEMA)
    assert saved["ending"]["name"] == "done" and report.exit_status == 0, saved["ending"]
    assert saved["simulation"]["simulated_s"] < saved["simulation"]["max_duration_s"]
    assert {o["status"] for o in saved["objects"]} == {"within_tolerance"}
    assert {m["arm"] for m in saved["execution"]["moves"]} == {"ur3", "tiago"}
    # The first look comes with both arms parked: every object seen (at t = 0, 5 of 6).
    assert len(saved["perception"]["captures"][0]["objects"]) == 6


@pytest.mark.slow
def test_an_object_out_of_every_arms_reach_is_reported_and_the_rest_tidied(tmp_path):
    path = tmp_path / "far_apple.yaml"
    path.write_text("""
name: far_apple
robots: [{kind: ur3, base_xyz: [0.0, -0.42, 0.75], base_yaw_deg: 90}]
objects:
  - {label: fork, xy: [-0.15, -0.15], yaw_deg: 30}
  - {label: knife, xy: [0.06, -0.12], yaw_deg: 120}
  - {label: apple, xy: [0.38, 0.26]}
outputs: {replay: false}
""")
    report = run_scenario(load_scenario(path), tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    jsonschema.validate(saved, SCHEMA)
    ex = saved["execution"]
    assert saved["goal"]["valid"]
    assert [(u["object"], u["class"], u["why"]) for u in ex["unmovable"]] == [
        ("apple_0", "apple", "no arm reaches where it stands")]
    by_class = {o["class"]: o for o in saved["objects"]}
    assert by_class["fork"]["within_tolerance"] and by_class["knife"]["within_tolerance"]
    apple = by_class["apple"]
    assert not apple["within_tolerance"] and apple["moved_m"] < 0.002
    assert apple["status"] == "out_of_reach" and not apple["reachable"]
    assert apple["reason"] == "no arm reaches where it stands"
    # The rest is tidy and the apple no arm reaches does not count against the run: exit 0.
    assert ex["loop_end"] == "nothing more can be moved"
    assert saved["ending"] == {"name": "done", "reason": "nothing more can be moved",
                               "exit_status": 0, "left": [], "out_of_reach": ["apple_0"]}
    assert report.exit_status == 0


@pytest.mark.slow
def test_a_fork_against_a_phone_is_pushed_apart_then_both_tidied(tmp_path):
    """A fork lying against a phone's long side (1 mm apart), both askew: no grasp of either
    fits beside the other, so the first move pushes one along its length (motion.push); the
    next capture sees them apart and the second round tidies both, with no unplanned
    contact and the other object left where it lay."""
    path = tmp_path / "pair.yaml"
    path.write_text("""
name: fork_against_phone
robots: [{kind: ur3, base_xyz: [0.0, -0.42, 0.75], base_yaw_deg: 90}]
objects:
  - {label: cell phone, xy: [0.05, -0.12], yaw_deg: 35}
  - {label: fork, xy: [0.0222, -0.0803], yaw_deg: 35}
  - {label: spoon, xy: [-0.2, -0.1], yaw_deg: 70}
camera: {noise: none}
outputs: {replay: false}
""")
    report = run_scenario(load_scenario(path), tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    jsonschema.validate(saved, SCHEMA)
    assert saved["ending"]["name"] == "done" and report.exit_status == 0
    assert all(o["within_tolerance"] for o in saved["objects"])
    moves = saved["execution"]["moves"]
    first = moves[0]
    assert first["pushed"] and first["grasped"] is None and first["round"] == 1
    assert all(not m["pushed"] and m["grasped"] for m in moves[1:])
    assert saved["execution"]["collisions"] == [] and saved["execution"]["grasp_retries"] == 0
    other = "fork" if first["class"] == "cell phone" else "cell phone"
    seen = [{o["class"]: o["xy_m"] for o in c["objects"]}
            for c in saved["perception"]["captures"][:2]]
    assert math.dist(seen[0][other], seen[1][other]) < 0.002  # the push left it lying
    assert math.dist(seen[1][first["class"]], first["place"]["xy_m"]) < 0.003  # pushed there


def test_a_move_record_names_the_object_it_carried():
    record = MoveRecord(1, 0, "fork", "ur3", False, 0.0, 5.0, True, (), (0.10, 0.20, 0.0),
                        (-0.20, 0.00, 1.0))
    fork = lambda name, initial, final: {"name": name, "class": "fork",
                                         "initial": {"xyz_m": [*initial, 0.75]},
                                         "final": {"xyz_m": [*final, 0.75]}}
    picked = fork("picked", (0.11, 0.21), (0.3, 0.3))
    placed = fork("placed", (0.4, 0.4), (-0.19, 0.01))
    bystander = fork("bystander", (0.15, 0.20), (0.15, 0.20))
    assert move_owners([record], [bystander, placed, picked]) == ["picked"]  # where it stood
    assert move_owners([record], [bystander, placed]) == ["placed"]  # where it ended
    assert move_owners([record], [bystander]) == [None]


def test_contacts_no_move_explains_are_collisions():
    from rearrange_drake.report import collisions
    move = MoveRecord(1, 0, "fork", "ur3", False, 2.0, 10.0, True, (), (0.10, 0.20, 0.0),
                      (-0.20, 0.00, 1.0))
    fork = {"name": "fork_0", "class": "fork"}
    cup = {"name": "cup_0", "class": "cup"}
    touches = [(3.0 + 0.05 * k, "ur3", "fork_0", 0.1 - 0.01 * k, 0.2) for k in range(20)]
    touches += [(12.0, "ur3", "fork_0", -0.2, 0.0),  # after the move: the arm came back
                (4.0, "ur3", "cup_0", 0.3, 0.0), (4.05, "ur3", "cup_0", 0.3, 0.0),
                (5.0, "tiago", "fork_0", -0.05, 0.1)]  # the other arm, mid-carry
    hits = {(h["arm"], h["object"]): h for h in collisions(touches, [move], [fork, cup])}
    assert set(hits) == {("ur3", "cup_0"), ("ur3", "fork_0"), ("tiago", "fork_0")}
    assert hits[("ur3", "cup_0")]["samples"] == 2
    assert hits[("ur3", "fork_0")]["t_first_s"] == 12.0
    assert hits[("ur3", "fork_0")]["samples"] == 1
    assert hits[("ur3", "cup_0")]["pushed_m"] == 0.0  # its samples: no edges given
    # With the contact log's edges, a push is measured from just before the contact to just
    # after it (the object moves between samples: here 12 mm, all of it unsampled).
    edges = [(3.95, "ur3", "cup_0", 0.3, 0.0), (4.1, "ur3", "cup_0", 0.312, 0.0)]
    hits = {(h["arm"], h["object"]): h for h in collisions(touches, [move], [fork, cup], edges)}
    assert hits[("ur3", "cup_0")]["pushed_m"] == pytest.approx(0.012)
    assert hits[("ur3", "fork_0")]["pushed_m"] == 0.0


def test_random_tables_are_valid_scenarios_of_three_to_six_objects():
    counts = set()
    for seed in range(4):
        for setup in ("ur3", "tiago", "both"):
            scenario = scenario_from_dict(random_table(setup, seed, 10.0), "<test>")
            counts.add(len(scenario.objects))
            assert len(scenario.robots) == (2 if setup == "both" else 1)
    assert counts == {3, 4, 5, 6}


@pytest.mark.slow
def test_an_e2e_case_reads_the_run_report():
    """bench e2e's figures come from report.json's keys (SI there; its metric names stay)."""
    (spec,) = build_runs(tables=[("ur3", random_table("ur3", 0, 2.5))])
    case = run_case(spec)
    assert case["case"] == "random_ur3_0" and case["objects"] == 3
    assert case["end"] == "time_limit" and case["exit_status"] == 3  # 2.5 s: cut short
    assert case["within_tolerance"] == 0 and case["moves"] <= 1
    assert case["sim_s"] == pytest.approx(2.5)
    assert case["bystander_disturbance_mm"] < 1.0 and case["collision_push_mm"] == 0.0
    # The goal came with the first look (1.9 s): three errors, in cm as the metrics keep them.
    assert case["no_goal"] == 0 and len(case["position_error_cm"]) == 3
    assert max(case["position_error_cm"]) > 1.0  # tens of cm: m in report.json, times 100
    assert "physics_and_control" in case["stage_s"]
    # Robot time per object moved (issue 19): the moves' t_end - t_start summed over the arms,
    # over the distinct objects they carried; wall time per object on the table.
    assert case["objects_moved"] == min(case["moves"], 1)
    assert case["robot_s_per_object"] is None if not case["moves"] else \
        case["robot_s_per_object"] == pytest.approx(case["robot_s"])
    assert case["wall_s_per_object"] == pytest.approx(case["wall_s"] / 3, abs=0.01)
    metrics = _summary([case])
    assert metrics["within_tolerance_share"] == 0.0 and metrics["runs"] == 1


def test_e2e_summary_pools_objects_and_takes_medians():
    case = lambda n, within, pos, wall: {
        "setup": "ur3", "objects": n, "within_tolerance": within, "position_error_cm": pos,
        "yaw_error_rad": [0.001] * n, "no_goal": 0, "unmovable": 0, "buffer_moves": 0,
        "rounds": 1, "grasp_retries": 0, "bystander_disturbance_mm": 0.0, "wall_s": wall,
        "realtime_factor": 1.0, "collision_push_mm": wall / 100}
    m = _summary([case(4, 4, [0.1] * 4, 60.0), case(4, 3, [0.1, 0.1, 0.1, 2.0], 80.0),
                  case(3, 3, [0.2] * 3, 30.0)])
    assert m["within_tolerance_share"] == pytest.approx(10 / 11)
    assert m["position_error_cm_max"] == 2.0
    assert m["wall_s_4_objects_median"] == 70.0  # the 3-object run does not count
    assert m["collision_push_mm_max"] == 0.8
    assert math.isnan(_summary([])["position_error_cm_mean"])
    # Robot seconds per object moved: the median over the runs that moved one.
    runs = [dict(case(4, 4, [0.1] * 4, 60.0), robot_s_per_object=s) for s in (4.0, 9.0, None)]
    assert _summary(runs)["robot_s_per_object_median"] == 6.5
    assert math.isnan(_summary([case(4, 4, [0.1] * 4, 60.0)])["robot_s_per_object_median"])


def test_robot_time_per_object_counts_each_object_once():
    """Two moves of one object (a buffer move, then to its slot) and one of another: the
    robot's seconds summed over both arms, over two objects."""
    from rearrange_drake.batch.task import figures

    class Report:  # a RunReport's fields that figures() reads
        execution = {"moves": [
            {"object": "fork_0", "class": "fork", "buffer": True, "t_start_s": 2.0,
             "t_end_s": 8.0},
            {"object": "fork_0", "class": "fork", "buffer": False, "t_start_s": 8.0,
             "t_end_s": 13.0},
            {"object": "cup_0", "class": "cup", "buffer": False, "t_start_s": 3.0,
             "t_end_s": 10.0}], "unmovable": [], "rounds": 1, "grasp_retries": 0,
            "arms_together_s": 5.0}
        objects = [{"position_error_m": 0.001, "yaw_error_rad": 0.0, "goal": {},
                    "status": "within_tolerance", "reason": None}] * 3
        totals = {"within_tolerance": 3, "bystander_disturbance_m_max": None, "collisions": 0,
                  "collision_push_m_max": None, "arm_self_contacts": 0}
        ending, exit_status, sim_time_s, realtime_factor = "done", 0, 30.0, 0.5
        timings = {"stage_s": {}}

    f = figures(Report(), 60.0, "t", "both")
    assert f["robot_s"] == 18.0 and f["objects_moved"] == 2 and f["robot_s_per_object"] == 9.0
    assert f["wall_s_per_object"] == 20.0 and f["buffer_moves"] == 1
