"""run_scenario: build the station, simulate until the loop ends (or the cap), and write the
run's outputs into a folder: report.json, report.html, the figures and the replay page."""

import contextlib
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from rearrange_drake import figures, report_page
from rearrange_drake.execution.parking import park_target
from rearrange_drake.execution.state import Phase
from rearrange_drake.models import TABLE_HEIGHT
from rearrange_drake.progress import Progress
from rearrange_drake.rearrangement import Rearrangement, add_rearrangement
from rearrange_drake.report import (REPORT_VERSION, UPRIGHT_TOLERANCE, RunReport, capture_record,
                                    ending_of, ending_record, execution_record, goal_record,
                                    object_pose_record, object_records, robot_records,
                                    totals_record, versions)
from rearrange_drake.scenario import Scenario, max_duration_for
from rearrange_drake.station import Station, make_station
from rearrange_drake.systems.contact_log import make_contact_log

PROGRESS_STEP = 0.1  # simulated seconds between progress updates (and looks for captures)
# What a run may write into its folder; a re-run removes those it does not write again
# (test_run: test_a_rerun_replaces_the_previous_outputs).
OUTPUT_NAMES = ("report.json", "report.html", "initial.png", "final.png", "imagined.png",
                "paths.png", "overlay.png", "replay.html")
# The replay page opens looking down at the table from about 45 degrees, from the near edge
# (test_cli: test_replay_page_opens_looking_down_at_the_table).
REPLAY_CAMERA = np.array([0.0, -0.8, TABLE_HEIGHT + 0.8])
REPLAY_TARGET = np.array([0.0, 0.0, TABLE_HEIGHT])
# For the progress estimate only: simulated seconds a move takes before one has run, and
# those a park and a look take.
EXPECTED_MOVE_S = 16.0
EXPECTED_LOOK_S = 6.0


class OutputError(ValueError):
    """An output folder a run cannot write; the message names the folder."""


def check_out_dir(out_dir) -> Path:
    """The output folder, checked before anything is simulated: a folder, or one that can be
    made (its nearest existing parent a writable folder)."""
    out = Path(out_dir)
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"{out}: exists and is not a folder")
        if not os.access(out, os.W_OK | os.X_OK):
            raise OutputError(f"{out}: the folder is not writable")
        return out
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: cannot make folders in {parent} (not writable)")
    return out


def color_image_array(station: Station, station_context) -> np.ndarray:
    """The camera's colour image as an RGB uint8 array (renders now)."""
    image = station.diagram.GetOutputPort("camera.color_image").Eval(station_context)
    return np.array(image.data, copy=True)[:, :, :3]


def build_simulation(scenario: Scenario, meshcat=None):
    """The station, the rearrangement wired around it and an arm contact log, in one diagram:
    (station, rearrangement, contact log, Simulator)."""
    station = make_station(scenario, meshcat=meshcat)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    rearrangement = add_rearrangement(builder, station)
    contacts = builder.AddSystem(make_contact_log(station))
    contacts.set_name("arm_contact_log")
    for port in ("contact_results", "query_object", "body_poses"):
        builder.Connect(station.diagram.GetOutputPort(port), contacts.GetInputPort(port))
    simulator = Simulator(builder.Build())
    return station, rearrangement, contacts, simulator


def run_scenario(scenario: Scenario, out_dir, progress: Progress | None = None) -> RunReport:
    """Simulates a validated scenario until its loop ends or simulation.max_duration (or the
    automatic cap) runs out, and writes report.json, report.html, the figures and
    replay.html into out_dir, replacing a previous run's outputs there.

    The folder is checked first (OutputError, before anything is simulated). Files are
    written to a temporary folder beside it and moved in at the end, so an interrupted run
    never leaves a half-written output behind. out_dir None: nothing is rendered or written,
    the report is all (a batch run that keeps no outputs: its figures are the report's;
    test_run: test_a_run_without_a_folder_reports_the_same_and_writes_nothing).
    """
    progress = progress or Progress(enabled=False)
    out_dir = None if out_dir is None else check_out_dir(out_dir)
    timings: dict[str, float] = {}
    wall_start = time.perf_counter()
    cap = max_duration_for(scenario.simulation, len(scenario.objects))

    progress.stage("build station")
    with _timed(timings, "build_s"):
        meshcat = Meshcat() if scenario.outputs.replay and out_dir is not None else None
        station, rearrangement, contacts, simulator = build_simulation(scenario, meshcat)
    context = simulator.get_mutable_context()
    station_context = station.diagram.GetMyContextFromRoot(context)
    plant_context = station.plant.GetMyContextFromRoot(context)

    progress.stage("render initial image")
    with _timed(timings, "render_s"):
        initial_rgb = None if out_dir is None else color_image_array(station, station_context)
        initial_poses = {name: object_pose_record(station, plant_context, name)
                         for name in station.objects}

    with _timed(timings, "simulate_s"):
        captures = _simulate(simulator, station, rearrangement, cap, len(scenario.objects),
                             progress)

    progress.stage("write outputs")
    with _timed(timings, "final_image_s"):
        final_rgb = None if out_dir is None else color_image_array(
            station, station.diagram.GetMyContextFromRoot(
                parked_context(station, rearrangement, context)))
    source_context = rearrangement.source.GetMyContextFromRoot(context)
    execution = rearrangement.source.execution(source_context)
    goal = _output(rearrangement.imagination, "goal", context)
    plan = _output(rearrangement.planner, "plan", context)
    last = _output(rearrangement.perception, "observation", context)
    last = last if last.capture_id > 0 else None
    data = _report_data(scenario, station, plant_context, initial_poses, captures, goal, plan,
                        execution, last, _contact_log(contacts, context), cap,
                        context.get_time(), timings, rearrangement.timer)
    report = RunReport(data)
    if out_dir is None:
        report.data["files"] = []
        report.data["wall_time_s"] = round(time.perf_counter() - wall_start, 3)
        return report
    camera = station.camera_model()
    with _timed(timings, "figures_s"):
        images = figures.run_figures(report.data, camera, initial_rgb, final_rgb, goal.image,
                                     execution.records)
    report.data["timings"]["figures_s"] = round(timings["figures_s"], 4)
    _write_outputs(out_dir, report, images, station, meshcat, wall_start)
    return report


def _report_data(scenario, station, plant_context, initial_poses, captures, goal, plan,
                 execution, last, contact_log, cap, sim_time, timings, timer) -> dict:
    """The report's JSON document (report.schema.json), less files and wall time."""
    plant_objects = [{"name": name, "class": label, "initial": initial_poses[name],
                      "final": object_pose_record(station, plant_context, name)}
                     for name, label in station.object_labels.items()]
    ex_spec = scenario.execution
    ending = ending_of(execution, goal, plan, last)
    rows = object_records(plant_objects, goal, execution, plan, last, ex_spec, ending)
    ex_section = execution_record(execution, plan, plant_objects, *contact_log,
                                  last_observation=last)
    simulate_s = timings["simulate_s"]
    return {
        "version": REPORT_VERSION,
        "scenario": {"name": scenario.name, "source": scenario.source, "seed": scenario.seed},
        "versions": versions(),
        "ending": ending_record(ending, execution, goal, cap, rows),
        "tolerances": {"position_m": ex_spec.position_tolerance,
                       "yaw_rad": ex_spec.yaw_tolerance, "tilt_rad": UPRIGHT_TOLERANCE},
        "simulation": {"time_step_s": scenario.simulation.time_step,
                       "max_duration_s": cap,
                       "max_duration_automatic": scenario.simulation.max_duration <= 0,
                       "max_rounds": ex_spec.max_rounds,
                       "simulated_s": round(float(sim_time), 4),
                       "realtime_factor": round(sim_time / simulate_s, 4) if simulate_s > 0
                       else None},
        "wall_time_s": 0.0,
        "timings": {**{k: round(v, 4) for k, v in timings.items()},
                    **_stage_seconds(timer, simulate_s)},
        "robots": robot_records(station, plant_context),
        "objects": rows,
        "totals": totals_record(rows, ex_section),
        "perception": {"backend": scenario.perception.backend, "captures": captures},
        "goal": goal_record(goal),
        "execution": ex_section,
        "files": [],
    }


@contextlib.contextmanager
def _timed(timings: dict, key: str):
    """Adds the wall seconds of the block to timings[key]."""
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[key] = time.perf_counter() - start


def expected_end(ex, t: float, n_objects: int, n_arms: int, cap: float) -> float:
    """When the run is expected to end (simulated s), for progress only: the work running
    and queued, at the mean length of the moves made so far, and a last look."""
    if ex.done:
        return t
    durations = [r.t_end - r.t_start for r in ex.records]
    per_move = float(np.mean(durations)) if durations else EXPECTED_MOVE_S
    if ex.phase is Phase.MOVE:
        busy_end = max([b.t_end for b in ex.busy] + [t])
        end = busy_end + len(ex.queue) * per_move / max(1, n_arms) + EXPECTED_LOOK_S
    elif ex.round == 0:  # before the first plan: every object may move
        end = max(t, ex.t_end) + EXPECTED_LOOK_S + n_objects * per_move / max(1, n_arms) \
            + EXPECTED_LOOK_S
    else:  # parked to look again: the next plan is most likely empty
        end = max(t, ex.t_end) + EXPECTED_LOOK_S
    return min(cap, end)


def _simulate(simulator, station: Station, rearrangement: Rearrangement, cap: float,
              n_objects: int, progress: Progress) -> list[dict]:
    """Advances until execution is done or `cap` simulated seconds have passed, in
    PROGRESS_STEP steps, recording the replay if the station has a visualizer; the record of
    every capture perception made, in order."""
    context = simulator.get_mutable_context()
    simulator.Initialize()
    if station.visualizer is not None:
        station.visualizer.StartRecording(False)
    source_context = rearrangement.source.GetMyContextFromRoot(context)
    n_arms = len(rearrangement.arms)
    captures: list[dict] = []
    steps = max(1, math.ceil(cap / PROGRESS_STEP - 1e-9))
    for k in range(0, steps + 1):
        if k:
            simulator.AdvanceTo(min(cap, k * PROGRESS_STEP))
        obs = _output(rearrangement.perception, "observation", context)
        if obs.capture_id > (captures[-1]["capture_id"] if captures else 0):
            captures.append(capture_record(obs))
        ex = rearrangement.source.execution(source_context)
        t = context.get_time()
        progress.sim(t, cap, f"{ex.phase.value}, round {ex.round}",
                     f"{len(ex.records)} move(s)",
                     expected_end(ex, t, n_objects, n_arms, cap), final=ex.done or k == steps)
        if ex.done:
            break
    return captures


def parked_context(station: Station, rearrangement: Rearrangement, root_context):
    """The root context to take the final image in, the arms parked: the context itself when
    the loop ended (it parks to look), else (the time limit came first) a copy with each arm
    moved to its park pose, the objects where they are
    (test_run: test_after_a_time_limit_the_final_image_has_the_arms_parked)."""
    source = rearrangement.source
    ex = source.execution(source.GetMyContextFromRoot(root_context))
    if ex.done:
        return root_context
    scratch = root_context.Clone()
    readings = source.readings(source.GetMyContextFromRoot(root_context))
    plant_context = station.plant.GetMyMutableContextFromRoot(scratch)
    executor = source.executor
    for name, model in rearrangement.arms.items():
        _, q = park_target(model, executor.park_poses[name], readings.arms[name].q,
                           executor.hides_table)
        station.plant.SetPositions(plant_context, station.arms[name].model, q)
    return scratch


def _output(system, port: str, root_context):
    return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(root_context))


def _contact_log(contacts, root_context) -> tuple:
    """(samples, edges, arm pairs) of the arm contact log."""
    context = contacts.GetMyContextFromRoot(root_context)
    return contacts.samples(context), contacts.edges(context), contacts.arm_pairs(context)


def _stage_seconds(timer, simulate_s: float) -> dict:
    """Wall seconds and calls per stage inside the simulation; the rest of simulate_s is
    physics and control."""
    stages = timer.record()
    inside = sum(v["s"] for v in stages.values())
    stages["physics_and_control"] = {"s": round(max(0.0, simulate_s - inside), 4), "calls": 1}
    return {"stage_s": {k: v["s"] for k, v in stages.items()},
            "stage_calls": {k: v["calls"] for k, v in stages.items()}}


def _previous_outputs(out_dir: Path) -> set[str]:
    """The files a previous run wrote into out_dir: every name a run may write, and those
    its report.json lists (plain names only, nothing outside the folder)."""
    names = set(OUTPUT_NAMES)
    try:
        listed = json.loads((out_dir / "report.json").read_text()).get("files", [])
    except (OSError, ValueError, AttributeError):
        listed = []
    names |= {n for n in listed if isinstance(n, str) and n == Path(n).name}
    return {n for n in names if (out_dir / n).is_file()}


def _write_outputs(out_dir: Path, report: RunReport, images: dict, station: Station, meshcat,
                   wall_start: float) -> None:
    """The figures, the replay page, report.html and report.json, staged beside out_dir and
    moved in; what a previous run left there and this one does not write is removed."""
    out_dir.absolute().parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".partial-", dir=out_dir.absolute().parent))
    try:
        start = time.perf_counter()
        files = ["report.json", "report.html"]
        for name, png in images.items():
            (staging / name).write_bytes(png)
            files.append(name)
        if station.visualizer is not None:
            station.visualizer.StopRecording()
            station.visualizer.PublishRecording()
            meshcat.SetCameraPose(REPLAY_CAMERA, REPLAY_TARGET)
            (staging / "replay.html").write_text(meshcat.StaticHtml())
            files.append("replay.html")
        report.data["files"] = files
        report.data["timings"]["write_s"] = round(time.perf_counter() - start, 4)
        report.data["wall_time_s"] = round(time.perf_counter() - wall_start, 3)
        (staging / "report.html").write_text(report_page.render(report.data, images))
        report.write(staging / "report.json")
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in _previous_outputs(out_dir) - set(files):
            (out_dir / name).unlink()
        for name in files:
            (staging / name).replace(out_dir / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
