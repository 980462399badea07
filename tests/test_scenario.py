"""Scenario loading: shipped scenarios are valid; every bad input is a one-line error naming
the file and the key; the CLI turns it into exit code 2 without a traceback."""

import subprocess
import sys

import pytest

from rearrange_drake.geometry import obbs_overlap
from rearrange_drake.robots import arms_reaching
from rearrange_drake.scenario import ScenarioError, load_scenario, object_corners

from conftest import SCENARIOS

BASE = """
robots:
  - kind: ur3
    base_xyz: [0.0, -0.42, 0.75]
    base_yaw_deg: 90
"""


def test_at_least_three_shipped_scenarios():
    names = {p.stem for p in SCENARIOS}
    assert {"cutlery_ur3", "fruit_desk_tiago", "mixed_two_arms"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenario_loads(path):
    scenario = load_scenario(path)
    assert scenario.robots and scenario.objects
    assert len({o.name for o in scenario.objects}) == len(scenario.objects)


def test_robot_kinds_of_shipped_scenarios():
    kinds = {p.stem: sorted(r.kind for r in load_scenario(p).robots) for p in SCENARIOS}
    assert kinds["cutlery_ur3"] == ["ur3"]
    assert kinds["fruit_desk_tiago"] == ["tiago"]
    assert kinds["mixed_two_arms"] == ["tiago", "ur3"]


BAD = {
    "unknown key": (BASE + "bogus: 1\n", "bogus: unknown key"),
    "unknown nested key": (BASE + "simulation:\n  durration: 3\n", "simulation.durration"),
    "wrong type": (BASE + "simulation:\n  max_duration: soon\n",
                   "simulation.max_duration: expected a number"),
    "wrong list": (BASE + "objects:\n  - {label: fork, xy: 3}\n", "objects[0].xy: expected a list"),
    "unknown class": (BASE + "objects:\n  - {label: teapot, xy: [0, 0]}\n",
                      "objects[0].label: unknown object class 'teapot'"),
    "off table": (BASE + "objects:\n  - {label: knife, xy: [0.49, 0.0]}\n",
                  "objects[0].xy: knife at [0.49, 0.0] is off the table"),
    "overlap": (BASE + "objects:\n  - {label: fork, xy: [0, 0]}\n  - {label: knife, xy: [0.01, 0]}\n",
                "objects[1].xy: knife_0 overlaps objects[0] (fork_0)"),
    "unknown robot": ("robots:\n  - kind: panda\n", "robots[0].kind: unknown robot 'panda'"),
    "no robot": ("objects: []\n", "robots: at least one robot"),
    "bad yaml": (BASE + "objects: [\n", "not valid YAML"),
    "top level list": ("- 1\n", "top level must be a mapping"),
    "crowded table": (BASE + "random_objects: {count: 60}\n", "random_objects.count: could only place"),
    "negative margin": (BASE + "execution:\n  position_margin: -0.001\n",
                        "execution.position_margin: must be 0 or more"),
}


def test_the_loop_aims_inside_the_tolerance(write_scenario):
    """The planner moves an object seen farther than the tolerance less position_margin from
    its goal (2 mm by default: what perception sees is that far off what is), taking off at
    most half the tolerance; the run is still judged by the tolerance itself."""
    from rearrange_drake.scene import Tolerance
    scenario = load_scenario(write_scenario(BASE))
    assert scenario.execution.planning_tolerance() == Tolerance(0.003, 0.02)
    tight = load_scenario(write_scenario(BASE + "execution:\n  position_tolerance: 0.002\n"))
    assert tight.execution.planning_tolerance() == Tolerance(0.001, 0.02)
    none = load_scenario(write_scenario(BASE + "execution:\n  position_margin: 0\n"))
    assert none.execution.planning_tolerance() == Tolerance(0.005, 0.02)


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_input_names_file_and_key(case, write_scenario):
    text, expected = BAD[case]
    path = write_scenario(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert expected in message
    assert "\n" not in message


@pytest.mark.parametrize("case", ["unknown key", "unknown class", "off table", "overlap"])
def test_cli_exits_2_with_one_line(case, write_scenario, tmp_path):
    path = write_scenario(BAD[case][0])
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "rearrange_drake", "run", str(path),
                             "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert BAD[case][1] in result.stderr
    assert not out.exists()  # nothing half-written


def test_overrides(write_scenario):
    path = write_scenario(BASE + "objects:\n  - {label: fork, xy: [0, 0]}\n")
    scenario = load_scenario(path, ["simulation.max_duration=3.5", "objects[0].yaw_deg=45",
                                    "robots[0].name=left"])
    assert scenario.simulation.max_duration == 3.5
    assert scenario.objects[0].yaw_deg == 45
    assert scenario.robots[0].name == "left"
    with pytest.raises(ScenarioError, match=r"objects\[3\]"):
        load_scenario(path, ["objects[3].xy=[0,0]"])
    with pytest.raises(ScenarioError, match="expected key=value"):
        load_scenario(path, ["simulation.max_duration"])


def test_contact_model_is_checked(write_scenario):
    """simulation.contact_model goes to MultibodyPlantConfig; an unknown name is an error
    naming the key, never Drake's own exception at build time."""
    path = write_scenario(BASE + "objects:\n  - {label: fork, xy: [0, 0]}\n")
    assert load_scenario(path).simulation.contact_model == "hydroelastic_with_fallback"
    assert load_scenario(path, ["simulation.contact_model=point"]).simulation.contact_model \
        == "point"
    with pytest.raises(ScenarioError, match="simulation.contact_model: unknown contact model"):
        load_scenario(path, ["simulation.contact_model=rubber"])


def test_random_placement_is_seeded_non_overlapping_and_reachable(write_scenario):
    path = write_scenario(BASE + "seed: 7\nrandom_objects: {count: 6}\n")
    a, b = load_scenario(path), load_scenario(path)
    assert [(o.label, o.xy, o.yaw_deg) for o in a.objects] == \
        [(o.label, o.xy, o.yaw_deg) for o in b.objects]
    c = load_scenario(path, ["seed=8"])
    assert [o.xy for o in c.objects] != [o.xy for o in a.objects]
    assert len(a.objects) == 6
    for i, o in enumerate(a.objects):
        assert arms_reaching(a.robots, o.xy) == ["ur3"]
        for other in a.objects[:i]:
            assert not obbs_overlap(object_corners(o), object_corners(other), 0.019)
    assert len({o.name for o in a.objects}) == 6


def test_random_classes_are_respected(write_scenario):
    path = write_scenario(BASE + "random_objects: {count: 4, classes: [fork, knife]}\n")
    assert {o.label for o in load_scenario(path).objects} <= {"fork", "knife"}
    with pytest.raises(ScenarioError, match=r"random_objects.classes\[1\]"):
        load_scenario(path, ["random_objects.classes=[fork, teapot]"])


def test_touching_objects_are_placed_against_a_neighbour(write_scenario):
    """random_objects.touching: that share of the objects slid against one placed before it
    until the footprints are TOUCH_GAP apart: touching, never overlapping, on the table and
    within reach. touching: 0 (the default) leaves the placement as it has always been."""
    from rearrange_drake.models import TABLE_SIZE
    from rearrange_drake.geometry import inside_rectangle
    from rearrange_drake.scenario import TOUCH_GAP
    path = write_scenario(BASE + "seed: 7\nrandom_objects: {count: 6}\n")
    plain = load_scenario(path)
    # Seed 7's first objects, as placed before the key existed.
    assert [(o.label, o.xy, o.yaw_deg) for o in plain.objects][:2] == [
        ("book", [-0.18121016732623157, -0.13737612049752054], 91.75305155548486),
        ("cup", [0.013697714649660686, -0.020952264298320755], 330.1803983494268)]
    assert [o.xy for o in load_scenario(path, ["random_objects.touching=0"]).objects] == \
        [o.xy for o in plain.objects]
    for seed in range(5):
        scenario = load_scenario(path, ["random_objects.touching=0.5", f"seed={seed}"])
        objects = scenario.objects
        corners = [object_corners(o) for o in objects]
        touching = [k for k in range(len(objects)) if any(
            obbs_overlap(corners[k], corners[j], 2 * TOUCH_GAP) for j in range(k))]
        assert len(touching) >= 3, seed  # round(0.5 * 6) slid against an earlier one
        for k, o in enumerate(objects):
            assert arms_reaching(scenario.robots, o.xy) == ["ur3"]
            assert inside_rectangle(corners[k], (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2), 0.04)
            assert not any(obbs_overlap(corners[k], corners[j]) for j in range(k)), seed
    # An uncertain world's larger objects start apart too: the gap grows with size_scale.
    grown = load_scenario(path, ["random_objects.touching=1", "world.size_scale=0.05"])
    c = [object_corners(o) for o in grown.objects]
    assert not any(obbs_overlap(c[k], c[j], 0.002) for k in range(6) for j in range(k))
    with pytest.raises(ScenarioError, match="random_objects.touching: must lie in"):
        load_scenario(path, ["random_objects.touching=1.2"])
    with pytest.raises(ScenarioError, match=r"random_objects.count: could only place \d+ of 40 "
                                            r"objects \(39 against a neighbour\)"):
        load_scenario(path, ["random_objects.touching=1", "random_objects.count=40"])


def test_up_to_places_as_many_as_the_reach_holds(write_scenario):
    """random_objects.up_to: count is a bound; a crowded reach holds fewer and the table is
    placed without an error, the objects placed before the full reach as without the key."""
    path = write_scenario(BASE + "seed: 7\nrandom_objects: {count: 40, touching: 0.3}\n")
    with pytest.raises(ScenarioError, match="could only place"):
        load_scenario(path)
    full = load_scenario(path, ["random_objects.up_to=true"]).objects
    assert 6 <= len(full) < 40
    corners = [object_corners(o) for o in full]
    assert not any(obbs_overlap(corners[k], corners[j]) for k in range(len(full))
                   for j in range(k))
    few = load_scenario(path, ["random_objects.count=6", "random_objects.up_to=true"]).objects
    assert [o.xy for o in few] == [o.xy for o in load_scenario(
        path, ["random_objects.count=6"]).objects]
