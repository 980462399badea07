"""run_scenario on short runs: an empty table ends at its first look, a re-run replaces the
previous outputs, a bad output folder is refused before anything is simulated, and after a
time limit the final image has the arms parked."""

import json

import jsonschema
import numpy as np
import pytest

from conftest import SCENARIOS
from rearrange_drake.progress import Progress
from rearrange_drake.report import SCHEMA_PATH
from rearrange_drake.run import (OUTPUT_NAMES, OutputError, _simulate, build_simulation,
                                 check_out_dir, parked_context, run_scenario)
from rearrange_drake.scenario import load_scenario, scenario_from_dict

SCHEMA = json.loads(SCHEMA_PATH.read_text())
EMPTY = {"name": "empty", "robots": [{"kind": "ur3", "base_xyz": [0.0, -0.42, 0.75],
                                      "base_yaw_deg": 90}], "outputs": {"replay": False}}


def test_an_empty_table_ends_at_its_first_look(tmp_path):
    report = run_scenario(scenario_from_dict(EMPTY, "<empty>"), tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    jsonschema.validate(saved, SCHEMA)
    assert saved["ending"]["name"] == "nothing_to_do" and report.exit_status == 0
    assert saved["ending"]["reason"] == "the first look found nothing on the table to tidy"
    # Parked and looked once (about 2 s), not the whole automatic cap (30 s).
    assert saved["simulation"]["max_duration_automatic"]
    assert saved["simulation"]["simulated_s"] < 5.0 < saved["simulation"]["max_duration_s"]
    assert [c["capture_id"] for c in saved["perception"]["captures"]] == [1]
    assert saved["objects"] == [] and saved["totals"]["position_error_m_mean"] is None


def test_a_run_without_a_folder_reports_the_same_and_writes_nothing(tmp_path, monkeypatch):
    # What a batch run that keeps no outputs does (batch.task.run_one): no image rendered, no
    # figure drawn, no file written anywhere, the same report otherwise.
    monkeypatch.chdir(tmp_path)
    import subprocess
    import sys
    # (in a fresh interpreter: this one has drawn figures already)
    imported = subprocess.run([sys.executable, "-c", "import sys, rearrange_drake.batch.task, "
                               "rearrange_drake.run; print('matplotlib' in sys.modules)"],
                              capture_output=True, text=True, check=True).stdout.strip()
    assert imported == "False"
    scenario = scenario_from_dict(EMPTY, "<empty>")
    kept = run_scenario(scenario, tmp_path / "out").data
    monkeypatch.setattr("rearrange_drake.run.color_image_array", None)  # never called
    monkeypatch.setattr("tempfile.mkdtemp", None)
    bare = run_scenario(scenario, None).data
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert bare["files"] == [] and kept["files"]
    for data in (bare, kept):  # wall-clock figures differ from run to run
        del data["timings"], data["wall_time_s"], data["files"]
        del data["simulation"]["realtime_factor"]
    assert bare == kept


@pytest.mark.slow
def test_a_rerun_replaces_the_previous_outputs(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("replay.html", "imagined.png", "overlay.png"):  # a previous run's outputs
        (out / name).write_text("stale")
    (out / "notes.txt").write_text("mine")  # not an output: kept
    report = run_scenario(scenario_from_dict(EMPTY, "<empty>"), out)
    names = {p.name for p in out.iterdir()}
    assert names == set(report.files) | {"notes.txt"}
    assert not {"replay.html", "imagined.png", "overlay.png"} & names
    assert set(report.files) <= set(OUTPUT_NAMES)


def test_a_bad_output_folder_is_refused_before_anything_is_simulated(tmp_path):
    afile = tmp_path / "a_file"
    afile.write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_out_dir(afile / "sub" / "deeper")
    with pytest.raises(OutputError, match="exists and is not a folder"):
        check_out_dir(afile)
    assert check_out_dir(tmp_path / "new" / "folder") == tmp_path / "new" / "folder"
    scenario = scenario_from_dict(EMPTY, "<empty>")
    with pytest.raises(OutputError):  # library callers get it before the simulation too
        run_scenario(scenario, afile / "sub", Progress(enabled=False))
    assert [p.name for p in tmp_path.iterdir()] == ["a_file"]


# The UR3's links at its mount: they stand at the table's edge wherever the arm parks.
MOUNT = {"base_link", "base_link_inertia", "shoulder_link"}


def _arm_pixels(station, root_context) -> int:
    """Pixels of the camera's label image that show an arm or gripper link off its mount."""
    labels = np.asarray(station.diagram.GetOutputPort("camera.label_image").Eval(
        station.diagram.GetMyContextFromRoot(root_context)).data)[:, :, 0]
    plant = station.plant
    bodies = [int(b) for arm in station.arms.values()
              for b in plant.GetBodyIndices(arm.model) + plant.GetBodyIndices(arm.gripper)
              if plant.get_body(b).name() not in MOUNT]
    return int(np.isin(labels, bodies).sum())


@pytest.mark.slow
def test_after_a_time_limit_the_final_image_has_the_arms_parked():
    scenario = load_scenario(SCENARIOS[0], ["outputs.replay=false"])
    station, rearrangement, _, simulator = build_simulation(scenario)
    # Cut 0.15 s in: the arm, on its way to park (transits at 0.9 of its rated speeds), still
    # stands over the table.
    _simulate(simulator, station, rearrangement, 0.15, len(scenario.objects),
              Progress(enabled=False))
    context = simulator.get_context()
    assert not rearrangement.source.execution(
        rearrangement.source.GetMyContextFromRoot(context)).done  # cut short, on its way
    before = _arm_pixels(station, context)
    parked = parked_context(station, rearrangement, context)
    assert parked is not context and before > 2000  # the arm hides part of the table
    assert _arm_pixels(station, parked) == 0
    # The objects stay where they are; the simulation's own context is untouched.
    plant = station.plant
    for name in station.objects:
        body = station.object_body(name)
        assert plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(parked), body).IsExactlyEqualTo(
            plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), body))
    assert _arm_pixels(station, context) == before
