"""Scenarios: dataclasses loaded from YAML with Drake's `yaml_load_typed`, then validated.

Every mistake in a scenario file is a `ScenarioError` whose message names the file and the key
(`objects[2].label`), so the CLI can print one line and exit 2.

Note: no `from __future__ import annotations` here; `yaml_load_typed` reads real type objects.
"""

import copy
import dataclasses as dc
import math
import typing
from pathlib import Path

import numpy as np
import yaml

from rearrange_drake.geometry import inside_rectangle, obb_corners, obbs_overlap
from rearrange_drake.models import TABLE_SIZE, load_catalogue
from rearrange_drake.robots import ARM_KINDS, arms_reaching
from rearrange_drake.scene import DEFAULT_TOLERANCE, Tolerance
from rearrange_drake.sensor_noise import PRESETS, SensorNoise


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the file and the key."""


@dc.dataclass
class RobotSpec:
    kind: str = "ur3"  # one of robots.ARM_KINDS
    name: str = ""  # defaults to the kind
    base_xyz: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    base_yaw_deg: float = 0.0
    home: list[float] = dc.field(default_factory=list)  # joint positions; default: the kind's


@dc.dataclass
class ObjectSpec:
    label: str = ""  # a catalogue class (COCO name)
    xy: list[float] = dc.field(default_factory=list)  # on the table top, world frame (m)
    yaw_deg: float = 0.0
    name: str = ""  # defaults to "<class>_<k>"


@dc.dataclass
class RandomObjects:
    """Objects placed at random (seeded by the scenario's seed), never overlapping, each
    inside the table and within reach of some arm."""
    count: int = 0
    classes: list[str] = dc.field(default_factory=list)  # drawn from; empty: whole catalogue
    min_gap: float = 0.02  # clearance between footprints (m)
    edge_margin: float = 0.04  # clearance to the table edge (m)
    # The share of them placed against an already placed neighbour, footprints just
    # touching (TOUCH_GAP apart, never overlapping), as bench perception's tables do; 0: none.
    touching: float = 0.0
    # count is the most to place: placing stops, without an error, at the first object that
    # finds no room within reach (a setup whose reach is full holds fewer); false: an error.
    up_to: bool = False


@dc.dataclass
class CameraNoiseSpec:
    """The camera model between the renderer and perception (rearrange_drake/sensor_noise.py
    cites every default). A preset, and any parameter set apart overriding it. In YAML,
    `camera: {noise: kinect}` is short for `camera: {noise: {preset: kinect}}`."""
    preset: str = "kinect"  # none | kinect (structured light) | d435 (active stereo)
    axial_sigma: typing.Optional[float] = None  # m: axial sigma a at z0, sigma = a + b (z-z0)^2
    axial_growth: typing.Optional[float] = None  # 1/m: b
    axial_z0: typing.Optional[float] = None  # m: z0
    lateral_sigma_px: typing.Optional[float] = None
    inverse_depth_step: typing.Optional[float] = None  # 1/m: disparity quantisation, q z^2 steps
    depth_unit: typing.Optional[float] = None  # m: the driver's depth resolution
    baseline: typing.Optional[float] = None  # m to the projector / second camera (shadows)
    dead_pixel_share: typing.Optional[float] = None
    blur_sigma_px: typing.Optional[float] = None
    gain_range: typing.Optional[float] = None  # exposure gain 1 +- this, once per run
    white_balance_sigma: typing.Optional[float] = None
    shot_noise: typing.Optional[float] = None  # DN of variance per DN of signal
    read_noise: typing.Optional[float] = None  # DN
    extrinsic_position_sigma: typing.Optional[float] = None  # m: camera pose error per axis
    extrinsic_angle_sigma: typing.Optional[float] = None  # rad: and about a random axis


@dc.dataclass
class CameraSpec:
    width: int = 640
    height: int = 480
    fov_y_deg: float = 45.0
    height_above_table: float = 1.0  # the camera looks straight down at the table centre
    noise: CameraNoiseSpec = dc.field(default_factory=CameraNoiseSpec)

    def noise_free(self) -> "CameraSpec":
        """The same camera with the renderer's images as its own (preset none)."""
        return dc.replace(self, noise=CameraNoiseSpec(preset="none"))

    def sensor_noise(self) -> SensorNoise:
        """The camera model's parameters: the preset, overridden field by field."""
        chosen = {f.name: getattr(self.noise, f.name) for f in dc.fields(SensorNoise)
                  if getattr(self.noise, f.name) is not None}
        return dc.replace(PRESETS[self.noise.preset], **chosen)


@dc.dataclass
class WorldSpec:
    """How the simulated world differs from the robot's models, drawn per object (seeded by
    the scenario's seed); the robot's own models keep the catalogue's nominal values. Zero
    (empty) = the nominal world."""
    friction: list[float] = dc.field(default_factory=list)  # [lo, hi]: each object's mu
    mass_scale: float = 0.0  # each object's mass x (1 +- this), uniform
    com_offset: float = 0.0  # m: its centre of mass moved by up to this per axis (z: half)
    size_scale: float = 0.0  # its size x (1 +- this), uniform
    table_height: float = 0.0  # m: the table top +- this


@dc.dataclass
class PerceptionSpec:
    backend: str = "geometric"  # geometric | ground_truth | yolo
    # Frames fused per capture while the arms are parked (0: one for a noise-free camera,
    # systems.perception.FUSED_FRAMES otherwise).
    frames: int = 0
    weights: str = ""  # yolo: path of a YOLOv8-seg ONNX export (relative to the scenario file)
    confidence: float = 0.5  # yolo: minimum class score


@dc.dataclass
class ImaginationSpec:
    backend: str = "procedural"  # procedural | diffusion
    candidates: int = 10  # imagined scenes per imagination
    max_extra: int = 3  # approximate matches may hold at most this many extra objects
    prompts: str = ""  # prompt database YAML (default: the package's)
    backgrounds: str = ""  # folder of empty-table images for inpainting (default: the package's)
    # procedural: the share of scenes drawn with one extra object, or with one missing, as a
    # generative model sometimes draws them (exercises selection and inpainting; 0 = never).
    extra_object_rate: float = 0.0
    missing_object_rate: float = 0.0
    # diffusion: local folders of Stable Diffusion XL and the LCM-LoRA (no download).
    model: str = ""
    lora: str = ""
    steps: int = 4  # inference steps of the first image
    step_increment: int = 2  # and the growth per image of a batch (paper Fig. 8)
    guidance: float = 1.5  # the negative prompt only acts above 1
    image_size: int = 1024
    device: str = "cpu"


@dc.dataclass
class ExecutionSpec:
    max_rounds: int = 3  # observe -> match -> plan -> execute, at most this many times
    position_tolerance: float = DEFAULT_TOLERANCE.position  # m: this close to its goal is done
    yaw_tolerance: float = DEFAULT_TOLERANCE.yaw  # rad (modulo the class's symmetry)
    # m: the loop moves an object it sees farther than position_tolerance less this from its
    # goal: what it sees is a little off what is (bench perception's centroid error, p95
    # 1.5-2 mm with every camera preset), and an object seen 3.6 mm off stood 5.3 mm off (dense
    # random_both_2's orange, left as tidy); at most half the tolerance is taken off; 0: moved
    # only when seen out of tolerance
    position_margin: float = 0.002

    def planning_tolerance(self) -> Tolerance:
        """The tolerance the loop plans by: position_tolerance less position_margin (at most
        half of it), yaw_tolerance (test_scenario: test_the_loop_aims_inside_the_tolerance)."""
        margin = min(self.position_margin, self.position_tolerance / 2)
        return Tolerance(self.position_tolerance - margin, self.yaw_tolerance)


@dc.dataclass
class SimulationSpec:
    time_step: float = 0.004  # s: the plant's step (SAP; test_grasp pins grasps at it)
    # MultibodyPlantConfig.contact_model: hydroelastic_with_fallback (the gripper's pads are
    # compliant hydroelastic, everything else rigid: point contact there), point, hydroelastic
    contact_model: str = "hydroelastic_with_fallback"
    # A run lasts until the loop is done (every reachable object within tolerance, nothing more
    # to move, or max_rounds spent) and at most this many simulated seconds (ending
    # `time_limit`); 0: automatic, max_duration_for(count of objects).
    max_duration: float = 0.0
    publish_period: float = 0.02  # Meshcat recording period (s)


# The automatic cap: a move takes the robot 12-20 simulated seconds, parking and looking a few
# more, and a correction round may follow; the shipped scenarios end well inside it
# (test_end_to_end: test_cutlery_is_tidied_within_tolerance runs under it).
AUTO_DURATION_BASE = 30.0  # s: park, look, imagine and plan; park and look again at the end
AUTO_DURATION_PER_OBJECT = 30.0  # s per object on the table


def max_duration_for(simulation: SimulationSpec, n_objects: int) -> float:
    """The simulated seconds a run may take: simulation.max_duration, or when it is 0 the
    automatic cap AUTO_DURATION_BASE + AUTO_DURATION_PER_OBJECT per object."""
    if simulation.max_duration > 0:
        return simulation.max_duration
    return AUTO_DURATION_BASE + AUTO_DURATION_PER_OBJECT * n_objects


@dc.dataclass
class OutputSpec:
    replay: bool = True  # write replay.html (Meshcat's static page)


@dc.dataclass
class Scenario:
    name: str = ""
    seed: int = 0
    robots: list[RobotSpec] = dc.field(default_factory=list)
    objects: list[ObjectSpec] = dc.field(default_factory=list)
    random_objects: RandomObjects = dc.field(default_factory=RandomObjects)
    camera: CameraSpec = dc.field(default_factory=CameraSpec)
    world: WorldSpec = dc.field(default_factory=WorldSpec)
    perception: PerceptionSpec = dc.field(default_factory=PerceptionSpec)
    imagination: ImaginationSpec = dc.field(default_factory=ImaginationSpec)
    execution: ExecutionSpec = dc.field(default_factory=ExecutionSpec)
    simulation: SimulationSpec = dc.field(default_factory=SimulationSpec)
    outputs: OutputSpec = dc.field(default_factory=OutputSpec)
    source: str = dc.field(default="", metadata={"internal": True})  # the file it came from


# ---------------------------------------------------------------- loading

def read_yaml(path: Path):
    """A YAML file's data ({} for an empty file); ScenarioError naming the file (and the line)
    where it cannot be read or parsed."""
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark else ""
        raise ScenarioError(f"{path}: not valid YAML{where}") from None
    return raw if raw is not None else {}


def load_scenario(path, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Reads, overrides (`key.sub[0]=value`), type-checks and validates a scenario file.

    Random objects are resolved into explicit ones, so the returned scenario lists every
    object the world will hold.
    """
    path = Path(path)
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: the top level must be a mapping of keys")
    return scenario_from_dict(apply_overrides(raw, overrides, str(path)), source=str(path))


def apply_overrides(raw: dict, overrides: typing.Sequence[str],
                    source: str = "<scenario>") -> dict:
    """A copy of raw scenario data with `key.sub[0]=value` overrides applied (as --set)."""
    raw = copy.deepcopy(raw)
    _expand_shorthands(raw)
    for item in overrides:
        _apply_override(raw, item, source)
        _expand_shorthands(raw)
    return raw


def _expand_shorthands(raw: dict) -> None:
    """camera.noise: PRESET -> camera.noise: {preset: PRESET}."""
    camera = raw.get("camera")
    if isinstance(camera, dict) and isinstance(camera.get("noise"), str):
        camera["noise"] = {"preset": camera["noise"]}


def scenario_from_dict(raw: dict, source: str = "<scenario>") -> Scenario:
    from pydrake.common.yaml import yaml_load_typed

    _expand_shorthands(raw)
    _check_against_schema(raw, Scenario, "", source)
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(raw))
    except (RuntimeError, ValueError, TypeError) as e:  # the check above should catch these
        raise ScenarioError(f"{source}: {e}") from None
    scenario.source = source
    if not scenario.name:
        scenario.name = Path(source).stem
    validate(scenario)
    return scenario


def _apply_override(raw: dict, item: str, source) -> None:
    if "=" not in item:
        raise ScenarioError(f"{source}: --set {item!r}: expected key=value")
    key, text = item.split("=", 1)
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ScenarioError(f"{source}: --set {key}: value {text!r} is not valid YAML") from None
    tokens = _parse_key(key, source)
    node = raw
    for token, nxt in zip(tokens, tokens[1:] + [None]):
        last = nxt is None
        if isinstance(token, int):
            if not isinstance(node, list) or token >= len(node):
                raise ScenarioError(f"{source}: --set {key}: index [{token}] does not exist")
            if last:
                node[token] = value
            else:
                node = node[token]
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"{source}: --set {key}: {token} is not inside a mapping")
            if last:
                node[token] = value
            else:
                node = node.setdefault(token, [] if isinstance(nxt, int) else {})


def _parse_key(key: str, source) -> list:
    tokens: list = []
    for part in key.split("."):
        name, _, rest = part.partition("[")
        if name:
            tokens.append(name)
        while rest:
            index, _, rest = rest.partition("]")
            if not index.isdigit():
                raise ScenarioError(f"{source}: --set {key}: bad index [{index}]")
            tokens.append(int(index))
            rest = rest.lstrip("[")
    if not tokens:
        raise ScenarioError(f"{source}: --set: empty key")
    return tokens


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_against_schema(value, tp, path: str, source: str) -> None:
    """Walks raw YAML against the dataclass types, so errors name the offending key."""
    where = path or "<top level>"
    origin = typing.get_origin(tp)
    if origin is typing.Union and type(None) in typing.get_args(tp):  # Optional[T]
        if value is None:
            return
        (tp,) = [t for t in typing.get_args(tp) if t is not type(None)]
        origin = typing.get_origin(tp)
    if dc.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"{source}: {where}: expected a mapping, got {value!r}")
        fields = {f.name: f for f in dc.fields(tp) if not f.metadata.get("internal")}
        hints = typing.get_type_hints(tp)
        for key, item in value.items():
            child = f"{path}.{key}" if path else str(key)
            if key not in fields:
                known = ", ".join(fields)
                raise ScenarioError(f"{source}: {child}: unknown key (known: {known})")
            _check_against_schema(item, hints[key], child, source)
    elif origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{source}: {where}: expected a list, got {value!r}")
        (item_tp,) = typing.get_args(tp)
        for k, item in enumerate(value):
            _check_against_schema(item, item_tp, f"{path}[{k}]", source)
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{source}: {where}: expected a number, got {value!r}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{source}: {where}: expected an integer, got {value!r}")
    elif tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{source}: {where}: expected true or false, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{source}: {where}: expected a string, got {value!r}")
    else:  # pragma: no cover - a schema type this checker does not know
        raise ScenarioError(f"{source}: {where}: unsupported type {_type_name(tp)}")


# ---------------------------------------------------------------- validation

def object_corners(spec: ObjectSpec) -> np.ndarray:
    cls = load_catalogue()[spec.label]
    return obb_corners(spec.xy, cls.footprint(), math.radians(spec.yaw_deg))


def validate(scenario: Scenario) -> None:
    src = scenario.source
    if not scenario.robots:
        raise ScenarioError(f"{src}: robots: at least one robot is needed")
    names = set()
    for k, robot in enumerate(scenario.robots):
        key = f"robots[{k}]"
        if robot.kind not in ARM_KINDS:
            raise ScenarioError(f"{src}: {key}.kind: unknown robot {robot.kind!r} "
                                f"(known: {', '.join(ARM_KINDS)})")
        robot.name = robot.name or robot.kind
        if robot.name in names:
            raise ScenarioError(f"{src}: {key}.name: {robot.name!r} is used twice")
        names.add(robot.name)
        if len(robot.base_xyz) != 3:
            raise ScenarioError(f"{src}: {key}.base_xyz: expected [x, y, z]")
        n = len(ARM_KINDS[robot.kind].joints)
        if robot.home and len(robot.home) != n:
            raise ScenarioError(f"{src}: {key}.home: expected {n} joint positions")
    cap = scenario.simulation.max_duration
    if not cap >= 0:
        raise ScenarioError(f"{src}: simulation.max_duration: must be 0 (automatic, from the "
                            f"number of objects) or positive, got {cap}")
    for key, value in (("simulation.time_step", scenario.simulation.time_step),
                       ("simulation.publish_period", scenario.simulation.publish_period),
                       ("camera.fov_y_deg", scenario.camera.fov_y_deg),
                       ("camera.height_above_table", scenario.camera.height_above_table)):
        if not value > 0:
            raise ScenarioError(f"{src}: {key}: must be positive, got {value}")
    if scenario.camera.width < 16 or scenario.camera.height < 16:
        raise ScenarioError(f"{src}: camera: width and height must be at least 16 pixels")
    if scenario.simulation.contact_model not in CONTACT_MODELS:
        raise ScenarioError(f"{src}: simulation.contact_model: unknown contact model "
                            f"{scenario.simulation.contact_model!r} (known: "
                            f"{', '.join(CONTACT_MODELS)})")
    ex = scenario.execution
    if not ex.position_margin >= 0:
        raise ScenarioError(f"{src}: execution.position_margin: must be 0 or more, got "
                            f"{ex.position_margin}")
    _validate_camera_noise(scenario)
    _validate_world(scenario)
    _validate_perception(scenario)
    _validate_imagination(scenario)
    ex = scenario.execution
    if not 1 <= ex.max_rounds <= 20:
        raise ScenarioError(f"{src}: execution.max_rounds: must lie in 1..20")
    if not ex.position_tolerance > 0 or not ex.yaw_tolerance > 0:
        raise ScenarioError(f"{src}: execution: tolerances must be positive")

    catalogue = load_catalogue()
    half = (TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2)
    counts: dict[str, int] = {}
    for k, obj in enumerate(scenario.objects):
        key = f"objects[{k}]"
        if obj.label not in catalogue:
            raise ScenarioError(f"{src}: {key}.label: unknown object class {obj.label!r} "
                                f"(known: {', '.join(catalogue)})")
        if len(obj.xy) != 2:
            raise ScenarioError(f"{src}: {key}.xy: expected [x, y]")
        if not inside_rectangle(object_corners(obj), half):
            raise ScenarioError(f"{src}: {key}.xy: {obj.label} at {obj.xy} is off the table "
                                f"(top spans x in ±{half[0]}, y in ±{half[1]} m)")
        if not obj.name:
            obj.name = f"{catalogue[obj.label].model_name}_{counts.get(obj.label, 0)}"
        counts[obj.label] = counts.get(obj.label, 0) + 1
    _check_unique_names(scenario.objects, src)
    for i, a in enumerate(scenario.objects):
        for j in range(i):
            b = scenario.objects[j]
            if obbs_overlap(object_corners(a), object_corners(b)):
                raise ScenarioError(f"{src}: objects[{i}].xy: {a.name} overlaps objects[{j}] "
                                    f"({b.name})")
    _place_random_objects(scenario, counts)


def _validate_camera_noise(scenario: Scenario) -> None:
    noise, src = scenario.camera.noise, scenario.source
    if noise.preset not in PRESETS:
        raise ScenarioError(f"{src}: camera.noise.preset: unknown preset {noise.preset!r} "
                            f"(known: {', '.join(PRESETS)})")
    for f in dc.fields(CameraNoiseSpec):
        value = getattr(noise, f.name)
        if f.name != "preset" and value is not None and not (math.isfinite(value)
                                                               and value >= 0):
            raise ScenarioError(f"{src}: camera.noise.{f.name}: must be a finite number >= 0, "
                                f"got {value}")
    if not scenario.camera.sensor_noise().dead_pixel_share < 1:
        raise ScenarioError(f"{src}: camera.noise.dead_pixel_share: must be below 1")


CONTACT_MODELS = ("hydroelastic_with_fallback", "point", "hydroelastic")
WORLD_LIMITS = {"mass_scale": 0.5, "com_offset": 0.02, "size_scale": 0.2, "table_height": 0.05}


def _validate_world(scenario: Scenario) -> None:
    world, src = scenario.world, scenario.source
    if world.friction and not (len(world.friction) == 2 and all(
            math.isfinite(v) for v in world.friction) and 0 < world.friction[0]
            <= world.friction[1]):
        raise ScenarioError(f"{src}: world.friction: expected [lo, hi] with 0 < lo <= hi, got "
                            f"{world.friction}")
    for name, limit in WORLD_LIMITS.items():
        value = getattr(world, name)
        if not (math.isfinite(value) and 0 <= value <= limit):
            raise ScenarioError(f"{src}: world.{name}: must lie in [0, {limit}], got {value}")


PERCEPTION_BACKENDS = ("geometric", "ground_truth", "yolo")


def _validate_perception(scenario: Scenario) -> None:
    spec, src = scenario.perception, scenario.source
    if spec.backend not in PERCEPTION_BACKENDS:
        raise ScenarioError(f"{src}: perception.backend: unknown backend {spec.backend!r} "
                            f"(known: {', '.join(PERCEPTION_BACKENDS)})")
    if spec.backend == "yolo":
        if not spec.weights:
            raise ScenarioError(f"{src}: perception.weights: the yolo backend needs the path "
                                f"of a YOLOv8-seg ONNX file")
        path = Path(spec.weights)
        if not path.is_absolute():
            path = Path(src).parent / path
        if not path.is_file():
            raise ScenarioError(f"{src}: perception.weights: {path} does not exist")
        spec.weights = str(path)
    if not 0.0 <= spec.confidence <= 1.0:
        raise ScenarioError(f"{src}: perception.confidence: must lie in [0, 1]")
    if not 0 <= spec.frames <= 30:
        raise ScenarioError(f"{src}: perception.frames: must lie in 0..30 (0: automatic)")


IMAGINATION_BACKENDS = ("procedural", "diffusion")


def _resolve(src, value: str) -> Path:
    path = Path(value)
    return path if path.is_absolute() else Path(src).parent / path


def _validate_imagination(scenario: Scenario) -> None:
    spec, src = scenario.imagination, scenario.source
    key = "imagination"
    if spec.backend not in IMAGINATION_BACKENDS:
        raise ScenarioError(f"{src}: {key}.backend: unknown backend {spec.backend!r} "
                            f"(known: {', '.join(IMAGINATION_BACKENDS)})")
    if not 1 <= spec.candidates <= 100:
        raise ScenarioError(f"{src}: {key}.candidates: must lie in 1..100")
    if not 0 <= spec.max_extra <= 10:
        raise ScenarioError(f"{src}: {key}.max_extra: must lie in 0..10")
    for name in ("extra_object_rate", "missing_object_rate"):
        if not 0.0 <= getattr(spec, name) <= 1.0:
            raise ScenarioError(f"{src}: {key}.{name}: must lie in [0, 1]")
    if spec.prompts:
        path = _resolve(src, spec.prompts)
        if not path.is_file():
            raise ScenarioError(f"{src}: {key}.prompts: {path} does not exist")
        spec.prompts = str(path)
    if spec.backgrounds:
        path = _resolve(src, spec.backgrounds)
        if not path.is_dir():
            raise ScenarioError(f"{src}: {key}.backgrounds: {path} is not a folder")
        spec.backgrounds = str(path)
    if spec.backend == "diffusion":
        if not spec.model:
            raise ScenarioError(f"{src}: {key}.model: the diffusion backend needs the local "
                                f"folder of a Stable Diffusion XL pipeline")
        for name in ("model", "lora"):
            value = getattr(spec, name)
            if value:
                path = _resolve(src, value)
                if not path.exists():
                    raise ScenarioError(f"{src}: {key}.{name}: {path} does not exist")
                setattr(spec, name, str(path))
        if spec.steps < 1 or spec.step_increment < 0:
            raise ScenarioError(f"{src}: {key}.steps: must be >= 1 (step_increment >= 0)")


def _check_unique_names(objects, src) -> None:
    seen = {}
    for k, obj in enumerate(objects):
        if obj.name in seen:
            raise ScenarioError(f"{src}: objects[{k}].name: {obj.name!r} is used twice "
                                f"(also objects[{seen[obj.name]}])")
        seen[obj.name] = k


MAX_PLACEMENT_TRIES = 2000  # per object: a crowded table fails cleanly instead of hanging
# Footprints placed against a neighbour end this far apart: touching, yet never overlapping by
# the exact test validation uses (obbs_overlap), as bench perception's _push_against does.
TOUCH_GAP = 2e-4
TOUCH_TOLERANCE = 1e-6  # m: the bisection sliding an object towards its neighbour stops here
# Tries per object placed against a neighbour (each a new start and neighbour, and a slide of
# some 20 overlap tests): a table too crowded for it fails in well under a second.
MAX_TOUCH_TRIES = 300


def _touching_count(spec: RandomObjects, n_before: int) -> int:
    """How many of the random objects are placed against a neighbour: the share, rounded,
    of those that have one to touch (the first has none on an empty table)."""
    eligible = spec.count - (0 if n_before else 1)
    return min(eligible, int(round(spec.touching * spec.count)))


def _place_random_objects(scenario: Scenario, counts: dict[str, int]) -> None:
    spec = scenario.random_objects
    src = scenario.source
    if spec.count < 0:
        raise ScenarioError(f"{src}: random_objects.count: must be >= 0")
    if not (math.isfinite(spec.min_gap) and spec.min_gap >= 0):
        raise ScenarioError(f"{src}: random_objects.min_gap: must be a number >= 0, got "
                            f"{spec.min_gap}")
    if not 0.0 <= spec.touching <= 1.0:
        raise ScenarioError(f"{src}: random_objects.touching: must lie in [0, 1], got "
                            f"{spec.touching}")
    if spec.count == 0:
        return
    catalogue = load_catalogue()
    classes = spec.classes or list(catalogue)
    for k, label in enumerate(classes):
        if label not in catalogue:
            raise ScenarioError(f"{src}: random_objects.classes[{k}]: unknown object class "
                                f"{label!r}")
    rng = np.random.default_rng(scenario.seed)
    half = np.array([TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2])
    placed = list(scenario.objects)
    # Which objects touch a neighbour: drawn from a stream of their own, so that touching: 0
    # leaves the placement stream, and so every table of earlier versions, as it was
    # (test_scenario: test_touching_objects_are_placed_against_a_neighbour).
    n_touch = _touching_count(spec, len(placed))
    first = 0 if placed else 1
    touch = set(np.random.default_rng([scenario.seed, 1]).choice(
        np.arange(first, spec.count), size=n_touch, replace=False).tolist()) if n_touch else set()
    for n in range(spec.count):
        label = classes[rng.integers(len(classes))]
        for _ in range(MAX_TOUCH_TRIES if n in touch else MAX_PLACEMENT_TRIES):
            xy = rng.uniform(-half + spec.edge_margin, half - spec.edge_margin)
            candidate = ObjectSpec(label=label, xy=[float(xy[0]), float(xy[1])],
                                   yaw_deg=float(rng.uniform(0.0, 360.0)))
            anchor = None
            if n in touch:
                anchor = placed[rng.integers(len(placed))]
                if not _push_against(candidate, anchor, _touch_gap(scenario, candidate, anchor)):
                    continue
                xy = np.array(candidate.xy)
            corners = object_corners(candidate)
            if not inside_rectangle(corners, half, spec.edge_margin):
                continue
            if not arms_reaching(scenario.robots, xy):
                continue
            if any(obbs_overlap(corners, object_corners(o), 0.0 if o is anchor else spec.min_gap)
                   for o in placed):
                continue
            break
        else:
            if spec.up_to:
                break
            what = f" ({len(touch)} against a neighbour)" if touch else ""
            raise ScenarioError(f"{src}: random_objects.count: could only place {n} of "
                                f"{spec.count} objects{what} without overlap within reach")
        candidate.name = f"{catalogue[label].model_name}_{counts.get(label, 0)}"
        counts[label] = counts.get(label, 0) + 1
        placed.append(candidate)
    scenario.objects = placed
    _check_unique_names(scenario.objects, src)


def _touch_gap(scenario: Scenario, a: ObjectSpec, b: ObjectSpec) -> float:
    """How far apart two touching footprints are placed: TOUCH_GAP, plus what world.size_scale
    may grow each object by about its centre (half its footprint's diagonal times the scale),
    so that the simulated objects never start inside each other."""
    catalogue = load_catalogue()
    radius = lambda o: 0.5 * math.hypot(*catalogue[o.label].footprint())
    return TOUCH_GAP + scenario.world.size_scale * (radius(a) + radius(b))


def _push_against(spec: ObjectSpec, anchor: ObjectSpec, gap: float) -> bool:
    """Slides spec straight towards anchor until their footprints are `gap` apart (bisection
    to TOUCH_TOLERANCE); False where they overlap from the start."""
    start, goal = np.array(spec.xy, float), np.array(anchor.xy, float)
    anchor_corners, corners = object_corners(anchor), object_corners(spec)
    if obbs_overlap(corners, anchor_corners, gap):
        return False
    # The share of the way towards the anchor: lo is clear, hi is not. Until the centres are
    # the two bounding circles (plus the gap) apart the footprints cannot meet; at the centre
    # they do.
    span = float(np.linalg.norm(goal - start))
    reach = lambda c: float(np.max(np.linalg.norm(c - c.mean(axis=0), axis=1)))
    lo, hi = max(0.0, 1.0 - (reach(corners) + reach(anchor_corners) + gap) / span), 1.0
    while (hi - lo) * span > TOUCH_TOLERANCE:
        mid = (lo + hi) / 2
        if obbs_overlap(corners + mid * (goal - start), anchor_corners, gap):  # translated
            hi = mid
        else:
            lo = mid
    spec.xy = [float(v) for v in start + lo * (goal - start)]
    return True
