"""run_scenario: build the station, simulate, and write the run's outputs into a folder."""

import contextlib
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from rearrange_drake.models import TABLE_HEIGHT
from rearrange_drake.rearrangement import Rearrangement, add_rearrangement
from rearrange_drake.report import RunReport, execution_record, object_pose_record
from rearrange_drake.scenario import Scenario
from rearrange_drake.station import Station, make_station
from rearrange_drake.systems.contact_log import make_contact_log

PROGRESS_STEP = 0.1  # simulated seconds between progress updates
LOG_EVERY = 10.0  # simulated seconds between progress lines when stderr is not a terminal


class Progress:
    """One status line on stderr: the stage, and simulated time against the duration."""

    def __init__(self, stream=None, enabled: bool = True):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self._tty = getattr(self.stream, "isatty", lambda: False)()
        self._last_line = ""
        self._last_status, self._last_time = None, -1e9

    def stage(self, text: str) -> None:
        self._emit(f"[{text}]", final=True)

    def sim(self, t: float, duration: float, status: str = "") -> None:
        extra = f"  ({status})" if status else ""
        final = t >= duration or status.startswith("done")
        if not self._tty and not final and status == self._last_status and \
                t - self._last_time < LOG_EVERY:
            return  # a log file gets a line per change of stage, or every LOG_EVERY s
        self._last_status, self._last_time = status, t
        self._emit(f"[simulate] t = {t:5.2f} / {duration:.2f} s{extra}", final=final)

    def _emit(self, line: str, final: bool) -> None:
        if not self.enabled:
            return
        if self._tty:  # rewrite one line in place
            self.stream.write("\r" + line.ljust(len(self._last_line)) + ("\n" if final else ""))
        else:
            self.stream.write(line + "\n")
        self._last_line = "" if final else line
        self.stream.flush()


def color_image_array(station: Station, station_context) -> np.ndarray:
    """The camera's colour image as an RGB uint8 array (renders now)."""
    image = station.diagram.GetOutputPort("camera.color_image").Eval(station_context)
    return np.array(image.data, copy=True)[:, :, :3]


def perceive(rearrangement: Rearrangement, root_context):
    """What the scenario's perception backend sees in the camera's current frame: the
    PerceptionSystem's own capture, outside its request loop (capture id 0)."""
    perception = rearrangement.perception
    return perception.capture(perception.GetMyContextFromRoot(root_context), 0)


def observation_record(obs, backend: str) -> dict:
    r = lambda v: round(float(v), 5)
    return {"backend": backend, "error": obs.error, "table_height": r(obs.table_height),
            "objects": [{"class": o.label, "xy": [r(o.xy[0]), r(o.xy[1])], "yaw": r(o.yaw),
                         "size": [r(o.size[0]), r(o.size[1])], "height": r(o.height),
                         "has_handle": o.has_handle, "direction": o.direction,
                         "grasp_xy": [r(o.grasp_xy[0]), r(o.grasp_xy[1])], "grasp_z": r(o.z),
                         "score": r(o.score)} for o in obs.objects]}


ARM_COLOURS = [(230, 60, 40), (40, 110, 230), (40, 170, 70), (200, 120, 20)]


def draw_paths(rgb: np.ndarray, camera, execution) -> np.ndarray:
    """The carried LfD paths over the initial image: one colour per arm, a dot at each pick,
    a ring at each place, buffer moves dashed."""
    out = np.ascontiguousarray(rgb.copy())
    arms = sorted({r.arm for r in execution.records})
    for record in execution.records:
        colour = ARM_COLOURS[arms.index(record.arm) % len(ARM_COLOURS)]
        xy = np.array(record.path_xy)
        if len(xy) < 2:
            continue
        pts = camera.project(np.column_stack([xy, np.full(len(xy), TABLE_HEIGHT)])) - 0.5
        pts = pts.round().astype(np.int32)
        for k in range(len(pts) - 1):
            if record.buffer and k % 2:
                continue
            cv2.line(out, tuple(pts[k]), tuple(pts[k + 1]), colour, 2, cv2.LINE_AA)
        cv2.circle(out, tuple(pts[0]), 4, colour, -1, cv2.LINE_AA)
        cv2.circle(out, tuple(pts[-1]), 6, colour, 2, cv2.LINE_AA)
    return out


def write_png(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")


def build_simulation(scenario: Scenario, meshcat=None):
    """The station, the rearrangement wired around it and an arm contact log, in one diagram:
    (station, rearrangement, contact log, Simulator), the arms' differential IK initialised."""
    station = make_station(scenario, meshcat=meshcat)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    rearrangement = add_rearrangement(builder, station)
    contacts = builder.AddSystem(make_contact_log(station))
    contacts.set_name("arm_contact_log")
    for port in ("contact_results", "query_object", "body_poses"):
        builder.Connect(station.diagram.GetOutputPort(port), contacts.GetInputPort(port))
    simulator = Simulator(builder.Build())
    rearrangement.initialize(simulator.get_mutable_context())
    return station, rearrangement, contacts, simulator


def run_scenario(scenario: Scenario, out_dir, progress: Progress | None = None) -> RunReport:
    """Simulates a validated scenario and writes report.json, the images and replay.html.

    Files are written to a temporary folder beside `out_dir` and moved in at the end, so an
    interrupted run never leaves a half-written output behind.
    """
    progress = progress or Progress(enabled=False)
    out_dir = Path(out_dir)
    timings: dict[str, float] = {}
    wall_start = time.perf_counter()

    progress.stage("build station")
    with _timed(timings, "build_s"):
        meshcat = Meshcat() if scenario.outputs.replay else None
        station, rearrangement, contacts, simulator = build_simulation(scenario, meshcat)
    context = simulator.get_mutable_context()
    station_context = station.diagram.GetMyContextFromRoot(context)
    plant_context = station.plant.GetMyContextFromRoot(context)

    progress.stage("render initial image")
    with _timed(timings, "render_s"):
        initial_rgb = color_image_array(station, station_context)
        initial_poses = {name: object_pose_record(station, plant_context, name)
                         for name in station.objects}

    progress.stage(f"perceive ({scenario.perception.backend})")
    with _timed(timings, "perceive_s"):
        observation = perceive(rearrangement, context)

    with _timed(timings, "simulate_s"):
        _simulate(simulator, station, rearrangement, scenario.simulation.duration, progress)
    final_rgb = color_image_array(station, station_context)

    progress.stage("write outputs")
    report = RunReport.from_run(scenario, station, plant_context, initial_poses,
                                sim_time=context.get_time(), timings=timings)
    report.observation = observation_record(observation, scenario.perception.backend)
    goal = _output(rearrangement.imagination, "goal", context)
    report.execution = execution_record(
        report, scenario, goal, _output(rearrangement.planner, "plan", context),
        rearrangement.source.execution(rearrangement.source.GetMyContextFromRoot(context)),
        _output(rearrangement.perception, "observation", context),
        *_contact_log(contacts, context))
    report.execution.update(_stage_seconds(rearrangement.timer, timings["simulate_s"]))
    images = {"initial.png": initial_rgb, "final.png": final_rgb}
    if goal.image is not None:
        images["imagined.png"] = goal.image
    images["paths.png"] = draw_paths(initial_rgb, station.camera_model(),
                                     rearrangement.source.execution(
                                         rearrangement.source.GetMyContextFromRoot(context)))
    _write_outputs(out_dir, report, images, station, meshcat, wall_start)
    return report


@contextlib.contextmanager
def _timed(timings: dict, key: str):
    """Adds the wall seconds of the block to timings[key]."""
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[key] = time.perf_counter() - start


def _simulate(simulator, station: Station, rearrangement: Rearrangement, duration: float,
              progress: Progress) -> None:
    """Advances until execution is done or `duration` simulated seconds have passed, in
    PROGRESS_STEP steps, recording the replay if the station has a visualizer."""
    context = simulator.get_mutable_context()
    simulator.Initialize()
    if station.visualizer is not None:
        station.visualizer.StartRecording(False)
    progress.sim(0.0, duration)
    source_context = rearrangement.source.GetMyContextFromRoot(context)
    steps = max(1, math.ceil(duration / PROGRESS_STEP - 1e-9))
    for k in range(1, steps + 1):
        simulator.AdvanceTo(min(duration, k * PROGRESS_STEP))
        ex = rearrangement.source.execution(source_context)
        progress.sim(context.get_time(), duration, f"{ex.phase.value}, round {ex.round}, "
                     f"{len(ex.records)} move(s)")
        if ex.done:
            break


def _output(system, port: str, root_context):
    return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(root_context))


def _contact_log(contacts, root_context) -> tuple:
    """(samples, edges) of the arm contact log."""
    context = contacts.GetMyContextFromRoot(root_context)
    return contacts.samples(context), contacts.edges(context)


def _stage_seconds(timer, simulate_s: float) -> dict:
    """Wall seconds and calls per stage inside the simulation; the rest of simulate_s is
    physics and control."""
    stages = timer.record()
    inside = sum(v["s"] for v in stages.values())
    stages["physics_and_control"] = {"s": round(max(0.0, simulate_s - inside), 4), "calls": 1}
    return {"stage_s": {k: v["s"] for k, v in stages.items()},
            "stage_calls": {k: v["calls"] for k, v in stages.items()}}


def _write_outputs(out_dir: Path, report: RunReport, images: dict, station: Station, meshcat,
                   wall_start: float) -> None:
    """The images, the replay page and report.json, staged beside out_dir and moved in."""
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".partial-", dir=out_dir.parent))
    try:
        files = ["report.json"]
        for name, rgb in images.items():
            write_png(staging / name, rgb)
            files.append(name)
        if station.visualizer is not None:
            station.visualizer.StopRecording()
            station.visualizer.PublishRecording()
            (staging / "replay.html").write_text(meshcat.StaticHtml())
            files.append("replay.html")
        report.files = files
        report.wall_time_s = time.perf_counter() - wall_start
        report.write(staging / "report.json")
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in files:
            (staging / name).replace(out_dir / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
