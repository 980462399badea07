"""batch/: the runs a batch is made of, results.jsonl, retries, lost workers, resume, and the
same figures from the local engine and from Ray (a local Ray, loopback only)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from rearrange_drake.batch.drill import fault_drill, kill_a_worker
from rearrange_drake.batch.engines import LocalEngine, RayEngine, make_engine
from rearrange_drake.batch.results import RESULTS, ResultsFile, read_records
from rearrange_drake.batch.runner import RUNNING, run_batch
from rearrange_drake.batch.runs import (BatchError, build_runs, object_count, parse_grid,
                                        parse_range, random_table, split_values)
from rearrange_drake.batch.summary import TARGETS, result
from rearrange_drake.batch.task import TIMING_FIELDS

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def tiny_tables(seeds, duration=3.0, setup="ur3"):
    """One-object UR3 tables cut at `duration` simulated s: a few wall seconds each."""
    return [(setup, random_table(setup, seed, duration, objects=(1, 1))) for seed in seeds]


def same_figures(a: dict, b: dict) -> dict:
    """The figures of two records of one run that differ, wall-clock ones left out."""
    skip = set(TIMING_FIELDS) | {"worker", "attempt"}
    return {k: (a.get(k), b.get(k)) for k in set(a) | set(b)
            if k not in skip and a.get(k) != b.get(k)}


# ---------------------------------------------------------------- what a batch runs

def test_ranges_values_and_grids_are_parsed_or_named():
    assert parse_range("3-6", "--objects") == (3, 6) and parse_range("4", "--seeds") == (4, 4)
    for bad in ("6-3", "a-b", "-1", "1-"):
        with pytest.raises(BatchError, match="--objects"):
            parse_range(bad, "--objects")
    assert split_values("0.003,0.005") == ["0.003", "0.005"]
    assert split_values("[0.5, 1.0],[0.8,1.2]") == ["[0.5, 1.0]", "[0.8,1.2]"]
    assert parse_grid(["a.b=1,2", "c=x"]) == [("a.b", ["1", "2"]), ("c", ["x"])]
    for bad, says in ((["a.b"], "expected KEY=V1"), (["a=1,,2"], "an empty value"),
                      (["a=1", "a=2"], "given twice")):
        with pytest.raises(BatchError, match=says):
            parse_grid(bad)


def test_default_random_tables_are_those_of_earlier_versions():
    # bench e2e's tables before --objects/--min-gap/--touching, key for key: the same
    # scenario data, so the same runs and figures.
    assert random_table("tiago", 5, 200.0) == {
        "name": "random_tiago_5", "seed": 5,
        "robots": [{"kind": "tiago", "base_xyz": [0.0, 0.62, 0.0], "base_yaw_deg": -90}],
        "random_objects": {"count": 3 + 5 % 4}, "simulation": {"max_duration": 200.0},
        "outputs": {"replay": False}}
    assert [object_count(s) for s in range(8)] == [3 + s % 4 for s in range(8)]
    assert [object_count(s, (2, 3)) for s in range(4)] == [2, 3, 2, 3]
    table = random_table("ur3", 1, 0.0, (5, 5), min_gap=0.01, touching=0.4)
    assert table["random_objects"] == {"count": 5, "min_gap": 0.01, "touching": 0.4,
                                       "up_to": True}


def test_runs_are_keyed_by_case_setup_seed_and_grid(tmp_path):
    runs = build_runs(files=[ROOT / "scenarios" / "cutlery_ur3.yaml"],
                      tables=tiny_tables([0, 1]),
                      grid=[("execution.position_tolerance", ["0.003", "0.005"])],
                      keep=str(tmp_path / "runs"))
    assert [r.key for r in runs] == [
        "cutlery_ur3|scenario|1|execution.position_tolerance=0.003",
        "cutlery_ur3|scenario|1|execution.position_tolerance=0.005",
        "random_ur3_0|ur3|0|execution.position_tolerance=0.003",
        "random_ur3_0|ur3|0|execution.position_tolerance=0.005",
        "random_ur3_1|ur3|1|execution.position_tolerance=0.003",
        "random_ur3_1|ur3|1|execution.position_tolerance=0.005"]
    # Each run carries its scenario as data (a file's read here, replay off), the grid
    # applied; keys and digests are stable, and a changed setting changes the digest.
    assert runs[1].raw["execution"]["position_tolerance"] == 0.005
    assert runs[0].raw["outputs"]["replay"] is False and runs[0].raw["name"] == "cutlery_ur3"
    again = build_runs(tables=tiny_tables([0]), grid=[("execution.position_tolerance",
                                                        ["0.003"])])
    assert again[0].key == runs[2].key and again[0].digest == runs[2].digest
    assert runs[2].digest != runs[3].digest
    assert runs[2].keep == str(tmp_path / "runs" / "random_ur3_0__execution.position_"
                                                   "tolerance=0.003")
    json.dumps(runs[0].to_dict())  # plain data for any engine
    with pytest.raises(BatchError, match="two runs share the key"):
        build_runs(tables=tiny_tables([0]) + tiny_tables([0]))


def test_a_bad_run_is_found_before_anything_runs():
    from rearrange_drake.scenario import ScenarioError
    with pytest.raises(ScenarioError, match="execution.max_rounds: must lie in 1..20"):
        build_runs(tables=tiny_tables([0]), grid=[("execution.max_rounds", ["2", "99"])])
    with pytest.raises(ScenarioError, match="random_objects.touching: must lie in"):
        build_runs(tables=tiny_tables([0]), overrides=["random_objects.touching=1.5"])


# ---------------------------------------------------------------- results.jsonl

def test_a_truncated_last_line_is_dropped_and_cut_off(tmp_path):
    """A batch killed while writing leaves at most its last line cut short: reading drops it,
    and opening for appending cuts it off, so the next record starts on a line of its own."""
    path = tmp_path / RESULTS
    whole = json.dumps({"key": "a|ur3|0", "status": "ok"}) + "\n"
    path.write_text(whole + '{"key": "b|ur3|1", "sta')
    records, good = read_records(path)
    assert [r["key"] for r in records] == ["a|ur3|0"] and good == len(whole)
    results = ResultsFile(tmp_path)
    assert [r["key"] for r in results.open()] == ["a|ur3|0"]
    results.append({"key": "b|ur3|1", "status": "ok"})
    # A second batch on the same folder stops at once instead of interleaving lines.
    with pytest.raises(BatchError, match="another batch is writing there"):
        ResultsFile(tmp_path).open()
    results.close()
    assert [r["key"] for r in read_records(path)[0]] == ["a|ur3|0", "b|ur3|1"]
    path.write_text('not json\n' + whole)
    with pytest.raises(BatchError, match="line 1 is not JSON"):
        read_records(path)


def test_summary_has_every_e2e_metric_and_issue_19s_targets():
    record = {"case": "t", "setup": "ur3", "grid": {"x": "1"}, "objects": 2,
              "within_tolerance": 2, "position_error_cm": [0.1, 0.2], "yaw_error_rad": [0.0, 0.01],
              "no_goal": 0, "unmovable": 0, "moves": 2, "buffer_moves": 0, "rounds": 1,
              "grasp_retries": 0, "bystander_disturbance_mm": 0.0, "collisions": 0,
              "collision_push_mm": 0.0, "wall_s": 20.0, "realtime_factor": 2.5,
              "robot_s_per_object": 5.0, "wall_s_per_object": 10.0}
    res = result("batch", [record, {**record, "realtime_factor": 1.5, "grid": {"x": "2"},
                                    "robot_s_per_object": 7.0}],
                 {"runs_lost": 0, "scaling_2_workers": 1.9}, {"engine": "local"})
    assert set(res) == {"benchmark", "metrics", "targets", "cases", "batch"}
    m, t = res["metrics"], res["targets"]
    assert m["realtime_factor_median"] == 2.0 and t["realtime_factor_median"] == {
        "op": ">=", "value": 2.0, "met": True}
    assert m["robot_s_per_object_median"] == 6.0 and t["robot_s_per_object_median"]["met"]
    assert t["scaling_2_workers"]["met"] and t["runs_lost"] == {"op": "<=", "value": 0,
                                                                 "met": True}
    assert {"realtime_factor_median", "robot_s_per_object_median", "scaling_2_workers",
            "runs_lost"} <= set(TARGETS)
    assert [g["grid"] for g in res["batch"]["grid"]] == [{"x": "1"}, {"x": "2"}]
    assert res["cases"][0]["position_error_cm_max"] == 0.2
    # Issue 17's clutter targets: contacts per 10 objects, pushes, untidied objects' reasons.
    assert m["collisions_per_10_objects"] == 0 and t["collision_push_mm_max"]["met"]
    messy = {**record, "collisions": 1, "collision_push_mm": 2.5, "untidied_without_reason": 1}
    t = result("batch", [record, messy], {}, {})["targets"]
    assert t["collisions_per_10_objects"] == {"op": "<=", "value": 1.0, "met": False}  # 2.5
    assert not t["collision_push_mm_max"]["met"] and not t["untidied_without_reason_total"]["met"]


# ---------------------------------------------------------------- runs on an engine

def test_a_run_that_raises_is_recorded_with_its_error_and_retried(tmp_path):
    """A yolo file that is no ONNX model: the scenario validates (the file exists) and the
    run raises in its worker, every time; each try is a line, then the batch gives up."""
    weights = tmp_path / "bad.onnx"
    weights.write_bytes(b"not a model")
    runs = build_runs(tables=tiny_tables([0]), overrides=[
        "perception.backend=yolo", f"perception.weights={weights}"])
    outcome = run_batch(runs, tmp_path / "b", LocalEngine(1), retries=1, run_timeout=120)
    lines = read_records(tmp_path / "b" / RESULTS)[0]
    assert [(r["status"], r["attempt"]) for r in lines] == [("error", 1), ("error", 2)]
    assert "not a loadable ONNX model" in lines[0]["error"]
    assert "Traceback" in lines[0]["traceback"]
    assert outcome.lost == 1 and not outcome.records and outcome.failed[0]["attempt"] == 2


def test_a_run_past_its_time_limit_is_stopped_and_recorded(tmp_path):
    runs = build_runs(tables=tiny_tables([0]))
    start = time.monotonic()
    outcome = run_batch(runs, tmp_path, LocalEngine(1), retries=0, run_timeout=1.0)
    assert time.monotonic() - start < 30
    (line,) = read_records(tmp_path / RESULTS)[0]
    assert line["status"] == "error" and "--run-timeout 1 s" in line["error"]
    assert outcome.lost == 1


def test_a_finished_batch_is_not_run_over_and_a_changed_one_not_resumed(tmp_path):
    (tmp_path / RESULTS).write_text(json.dumps({"key": "random_ur3_0|ur3|0", "status": "ok",
                                                "digest": "0" * 16}) + "\n")
    runs = build_runs(tables=tiny_tables([0]))
    with pytest.raises(BatchError, match="--resume to go on"):
        run_batch(runs, tmp_path, LocalEngine(1))
    with pytest.raises(BatchError, match="made with other settings"):
        run_batch(runs, tmp_path, LocalEngine(1), resume=True)
    assert (tmp_path / RESULTS).read_text().count("\n") == 1  # nothing written


def test_an_engine_starts_with_its_workers_ready():
    """A local engine's start returns with min(jobs, runs) workers that have imported what
    a run needs (task.warm_up), so that a batch's clock starts with them ready."""
    engine = LocalEngine(2)
    try:
        engine.start(1)
        assert len(engine._workers) == 1
        worker = engine._workers[0]
        assert worker.ready and worker.process.is_alive() and worker.task is None
        # One that dies while idle is not handed a run (it would come back lost for nothing).
        worker.process.kill()
        worker.process.join(10)
        engine._drop_dead_idle()
        assert not engine._workers
    finally:
        engine.shutdown()


def test_an_interrupted_start_leaves_no_worker_behind(tmp_path):
    class InterruptedWhileStarting(LocalEngine):
        def start(self, tasks=None):
            super().start(tasks)
            raise KeyboardInterrupt  # Ctrl-C while the workers warm up

    engine = InterruptedWhileStarting(1)
    with pytest.raises(KeyboardInterrupt):
        run_batch(build_runs(tables=tiny_tables([0])), tmp_path, engine)
    assert not engine._workers and not (tmp_path / RESULTS).exists()


def test_a_ray_address_where_nothing_answers_is_one_clear_error():
    pytest.importorskip("ray")
    with pytest.raises(BatchError, match="no Ray cluster answers there"):
        make_engine("ray", 1, "127.0.0.1:1").start()
    with pytest.raises(BatchError, match="only with --engine ray"):
        make_engine("local", 1, "auto")


@pytest.fixture
def local_ray():
    """A local Ray of 2 CPUs, loopback only, for the test; shut down after it."""
    ray = pytest.importorskip("ray")
    engine = RayEngine(2)
    engine.start()  # starts it as the batch does: node IP 127.0.0.1, no dashboard
    assert ray.get_runtime_context().gcs_address.startswith("127.0.0.1:")
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_gives_back_a_finished_run_while_another_still_runs(local_ray):
    # A worker whose run is done gets its next run at once: the poll returns that result, not
    # after its timeout (it waited for every run in flight, up to POLL_S of idle per run).
    def nap(spec, running_dir):  # in place of a run (local: pickled by value for the worker)
        import time
        time.sleep(spec["s"])
        return {"status": "ok", "slept": spec["s"]}

    engine = RayEngine(2)
    engine.start()  # on the fixture's Ray
    engine._remote = local_ray.remote(num_cpus=1)(nap)
    engine.submit(0, {"s": 30.0}, None)
    engine.submit(1, {"s": 0.2}, None)
    local_ray.get(engine._remote.remote({"s": 0.0}, None))  # the workers are up
    start = time.monotonic()
    events = []
    while not events and time.monotonic() - start < 20:
        events = engine.poll(10.0)
    assert [e.task_id for e in events] == [1] and events[0].record["slept"] == 0.2
    assert time.monotonic() - start < 5.0
    engine.cancel(0)


@pytest.mark.slow
def test_both_engines_give_the_same_figures(tmp_path, local_ray):
    """Two runs, one through the kinect model (seeded noise): one local worker runs both in
    turn, two Ray workers one each; every figure but the wall-clock ones is the same."""
    runs = build_runs(tables=tiny_tables([0], duration=4.0),
                      grid=[("camera.noise", ["none", "kinect"])])
    local = run_batch(runs, tmp_path / "local", LocalEngine(1), run_timeout=240)
    engine = RayEngine(2)
    ray = run_batch(runs, tmp_path / "ray", engine, run_timeout=240)
    # Ray's start readied two workers (task.warm_up), and those ran the runs.
    assert len(set(engine.warmed)) == 2 and {r["worker"] for r in ray.records} <= \
        set(engine.warmed)
    assert local.lost == ray.lost == 0 and len(local.records) == len(ray.records) == 2
    for a, b in zip(local.records, ray.records):
        assert a["key"] == b["key"] and same_figures(a, b) == {}, a["key"]
    assert local.records[0]["worker"].split(":")[1] == local.records[1]["worker"].split(":")[1]
    assert ray.records[0]["moves"] >= 0 and ray.records[0]["sim_s"] == pytest.approx(4.0)
    assert same_figures(local.records[0], local.records[1])  # the noise did change a figure


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["local", "ray"])
def test_a_killed_worker_loses_no_run(tmp_path, engine, request):
    if engine == "ray":
        request.getfixturevalue("local_ray")
    runs = build_runs(tables=tiny_tables([0, 1], duration=5.0))
    killed = []
    watcher = kill_a_worker(tmp_path, killed, after_s=2.0)  # mid-run: built, simulating
    outcome = run_batch(runs, tmp_path, make_engine(engine, 2), run_timeout=240)
    watcher.join(5)
    assert killed, "no worker was killed"
    assert outcome.lost == 0 and [r["key"] for r in outcome.records] == [r.key for r in runs]
    victim = next(r for r in outcome.records if r["key"].replace("|", "_") == killed[0][0])
    assert victim["worker"] != f"{os.uname().nodename}:{killed[0][1]}"  # another worker did it
    assert victim["end"] in ("done", "nothing_to_do", "time_limit") and victim["sim_s"] <= 5.0
    lines = read_records(tmp_path / RESULTS)[0]
    if engine == "local":  # the batch saw the worker die, recorded it and ran the run again
        lost = [r for r in lines if r["status"] == "lost"]
        assert len(lost) == 1 and "killed by signal 9" in lost[0]["error"]
        assert victim["attempt"] == 2
    else:  # Ray ran the task again itself (max_retries for a lost worker)
        assert [r["status"] for r in lines] == ["ok", "ok"]
    assert not (tmp_path / RUNNING).exists()  # no run left marked as running


@pytest.mark.slow
def test_an_interrupted_batch_resumes_and_skips_the_finished_runs(tmp_path):
    """The batch command killed, its whole process group, after its first result; --resume
    runs only what is missing and the summary has every run once."""
    out = tmp_path / "b"
    args = [sys.executable, "-m", "rearrange_drake", "batch", "--random-tables", "ur3",
            "--seeds", "0-2", "--objects", "1-1", "--set", "simulation.max_duration=3",
            "--noise", "none", "--jobs", "1", "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not (
                (out / RESULTS).exists() and (out / RESULTS).read_text().count("\n") >= 1):
            assert proc.poll() is None, "the batch ended before it was killed"
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    first = read_records(out / RESULTS)[0]
    assert len(first) == 1 and first[0]["status"] == "ok"
    # Without --resume the folder is not run over.
    again = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "--resume to go on" in again.stderr
    resumed = subprocess.run([*args, "--resume"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "3 runs: 3 with figures, 0 failed on every try, 1 from an earlier batch" in \
        resumed.stdout
    lines = read_records(out / RESULTS)[0]
    assert lines[0] == first[0]  # the finished run was kept, not run again
    assert sorted(r["key"] for r in lines) == ["random_ur3_0|ur3|0", "random_ur3_1|ur3|1",
                                               "random_ur3_2|ur3|2"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["metrics"]["runs"] == 3 and summary["metrics"]["runs_lost"] == 0
    assert summary["batch"]["runs_skipped_on_resume"] == 1


@pytest.mark.slow
def test_scaling_is_batches_of_identical_runs_with_2_1_1_and_2_workers(monkeypatch):
    from rearrange_drake.bench import e2e
    from rearrange_drake.batch import runner
    monkeypatch.setattr(e2e, "SCALING_DURATION", 2.0)
    batches = []
    run_batch = runner.run_batch
    monkeypatch.setattr(runner, "run_batch", lambda runs, *a, **k: (batches.append(runs),
                                                                   run_batch(runs, *a, **k))[1])
    calibration = e2e.scaling("local", None, 2)
    measured = calibration["batches"]
    # 2, 1, 1, 2: a steady drift of the machine's speed weighs on both alike
    assert [b["workers"] for b in measured] == [2, 1, 1, 2] and calibration["lost"] == 0
    assert all(sorted(r["case"] for r in b["runs"]) == ["scaling_0", "scaling_1"]
               for b in measured)
    # copies of one table, so each worker gets the same work (seeds end at different times)
    scenarios = [{**r.raw, "name": ""} for runs in batches for r in runs]
    assert len(scenarios) == 8 and all(s == scenarios[0] for s in scenarios)
    assert all(len({r["worker"] for r in b["runs"]}) == b["workers"] for b in measured)
    # each batch's own engine: no worker of one batch runs in another
    assert len({r["worker"] for b in measured for r in b["runs"]}) == 6
    # throughput over both batches of a kind: runs over their wall seconds together
    walls = {w: sum(b["wall_s"] for b in measured if b["workers"] == w) for w in (1, 2)}
    assert calibration["scaling_2_workers"] == pytest.approx(walls[1] / walls[2])
    assert calibration["runs_per_hour"]["2"] == pytest.approx(3600 * 4 / walls[2], abs=0.01)
    assert 0.5 < calibration["scaling_2_workers"] < 2.5
    assert all(0 < batch["reference_s_before"] < 5 for batch in measured)


@pytest.mark.slow
def test_bench_e2e_reports_its_engine_and_issue_19s_metrics(tmp_path):
    folder = tmp_path / "scenarios"
    folder.mkdir()
    (folder / "one_fork.yaml").write_text(
        "name: one_fork\nrobots: [{kind: ur3, base_xyz: [0.0, -0.42, 0.75], base_yaw_deg: 90}]\n"
        "objects: [{label: fork, xy: [-0.15, -0.15], yaw_deg: 30}]\n")
    out = tmp_path / "b"
    result = subprocess.run(
        [sys.executable, "-m", "rearrange_drake", "bench", "e2e", "--scenarios", str(folder),
         "--tables", "0", "--duration", "3", "--scaling-runs", "0", "--no-drill",
         "--out", str(out), "--json", str(tmp_path / "e2e.json")], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "[bench e2e] 1/1 runs done" in result.stderr
    res = json.loads((tmp_path / "e2e.json").read_text())
    assert res["batch"]["engine"] == "local" and res["batch"]["jobs"] == 1
    m = res["metrics"]
    assert m["runs_lost"] == 0 and res["targets"]["runs_lost"]["met"]
    assert m["realtime_factor_median"] > 0 and "realtime_factor_median" in res["targets"]
    assert "scaling_2_workers" not in m  # --scaling-runs 0: not measured, no target
    machine = res["batch"]["machine"]  # the machine's speed before and after, no target
    assert 0 < machine["reference_s_before"] < 5 and 0 < machine["reference_s_after"] < 5
    assert "machine reference" in result.stdout
    (case,) = res["cases"]
    assert case["key"] == "one_fork|scenario|0" and case["sim_s"] == pytest.approx(3.0)
    assert read_records(out / RESULTS)[0][0]["key"] == case["key"]  # --out keeps the lines


@pytest.mark.slow
def test_the_fault_drill_kills_a_batch_and_a_worker_and_loses_nothing():
    """bench e2e's drill on the local engine: the batch command killed after its first
    result, resumed here with a worker killed mid-run; every run has its figures."""
    drill = fault_drill("local")
    assert drill["runs"] == 3 and drill["lost"] == 0
    assert 1 <= drill["finished_before_the_kill"] < 3
    assert drill["skipped_on_resume"] == drill["finished_before_the_kill"]
    assert drill["workers_killed"] == 1
