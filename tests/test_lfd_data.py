"""Demonstration datasets: the shipped ones, the generator that wrote them, CSV input, and the
paper's and TP-ProMP data readers (benchmark data in ../shared/data)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rearrange_drake.lfd import datasets
from rearrange_drake.lfd.datasets import (DatasetError, add_demonstrations, choose_dataset,
                                          load_dataset, read_csv)
from rearrange_drake.lfd.demos import load_paper_demos, movement_direction
from rearrange_drake.lfd.relevance import generate_path

from conftest import SHARED

PAPER_DEMOS = SHARED / "data" / "paper_demos"
TP_PROMP = SHARED / "data" / "tp_promp"
needs_paper = pytest.mark.skipif(not PAPER_DEMOS.exists(), reason="../shared/data not present")
needs_tp = pytest.mark.skipif(not TP_PROMP.exists(), reason="../shared/data not present")


@pytest.mark.parametrize("name", datasets.dataset_names())
def test_shipped_datasets_are_oriented_and_sized(name):
    demos = load_dataset(name)
    direction, length = name.rsplit("_", 1)
    assert len(demos) == 25
    lo, hi = datasets.DISTANCES[length]
    for d in demos:
        assert len(d.t) == datasets.LENGTHS[length]
        assert movement_direction(d.x[0], d.x[-1]) == direction
        assert lo - 1e-6 <= np.linalg.norm(d.x[-1] - d.x[0]) <= hi + 1e-6
        assert np.abs(d.x).max() < 0.5  # metres on the table, not normalised units


def test_shipped_data_is_what_the_seeded_generator_writes(tmp_path):
    datasets.write_shipped_datasets(tmp_path)
    for name in datasets.dataset_names():
        for ours, shipped in zip(load_dataset(name, tmp_path), load_dataset(name)):
            np.testing.assert_allclose(ours.data, shipped.data, atol=1e-6)


def test_choose_dataset():
    assert choose_dataset([-0.2, 0.0], [0.2, 0.0]) == "left_to_right_long"
    assert choose_dataset([0.2, 0.0], [0.1, 0.05]) == "right_to_left_short"


def test_path_between_table_poses_from_shipped_data():
    from rearrange_drake.lfd.tpgmm import TaskFrame
    demos = load_dataset(choose_dataset([-0.25, -0.1], [0.2, 0.1]))
    frames = [TaskFrame.planar([-0.25, -0.1], 0.3), TaskFrame.planar([0.2, 0.1], 0.5)]
    path = generate_path(demos, frames, np.linspace(0, demos[0].t[-1], 200)).path
    assert np.linalg.norm(path[0] - [-0.25, -0.1]) < 0.01
    assert np.linalg.norm(path[-1] - [0.2, 0.1]) < 0.01


def _csv(tmp_path, name, rows, header="t,x,y"):
    path = tmp_path / name
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def test_csv_errors_name_the_file(tmp_path):
    good = [(0.01 * k, -0.2 + 0.004 * k, 0.0) for k in range(50)]
    cases = {
        "bad_header.csv": ("time,x,y", good, "header must be"),
        "short.csv": ("t,x,y", good[:5], "at least 10 points"),
        "nan.csv": ("t,x,y", good[:20] + [(0.5, float("nan"), 0.0)], "NaN"),
        "time.csv": ("t,x,y", good[::-1], "must increase"),
        "text.csv": ("t,x,y", good[:20] + [("a", "b", "c")], "numbers"),
    }
    for name, (header, rows, message) in cases.items():
        with pytest.raises(DatasetError, match=message) as info:
            read_csv(_csv(tmp_path, name, rows, header))
        assert name in str(info.value)


def test_add_demonstrations_is_all_or_nothing(tmp_path):
    root = tmp_path / "data"
    right = [(0.01 * k, -0.2 + 0.004 * k, 0.001 * k) for k in range(50)]
    wrong_way = [(t, -x, y) for t, x, y in right]
    ok = _csv(tmp_path, "mine.csv", right)
    bad = _csv(tmp_path, "backwards.csv", wrong_way)
    with pytest.raises(DatasetError, match="backwards.csv: moves right_to_left"):
        add_demonstrations([ok, bad], "left_to_right_short", root)
    assert not (root / "left_to_right_short").exists() or \
        not list((root / "left_to_right_short").iterdir())
    written = add_demonstrations([ok], "left_to_right_short", root)
    again = add_demonstrations([ok], "left_to_right_short", root)
    assert written[0].exists() and again[0] != written[0]  # never overwrites
    with pytest.raises(DatasetError, match="known datasets"):
        add_demonstrations([ok], "sideways", root)


def test_cli_demos_add_bad_file_exit_2(tmp_path):
    bad = _csv(tmp_path, "bad.csv", [(0, 0, 0)], header="a,b")
    result = subprocess.run([sys.executable, "-m", "rearrange_drake", "demos", "add", str(bad),
                             "--dataset", "left_to_right_short", "--into", str(tmp_path / "d")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "bad.csv" in result.stderr
    assert "Traceback" not in result.stderr


@needs_paper
def test_paper_demos_rebuild_proper_rotations():
    demos = load_paper_demos(PAPER_DEMOS / "datosIzq")
    assert len(demos) == 25 and demos[0].x.shape == (200, 2)
    for d in demos:
        for f in d.frames:
            np.testing.assert_allclose(f.A.T @ f.A, np.eye(3), atol=1e-9)
    assert np.allclose(demos[0].frames[0].b[1:], demos[0].x[0])


@needs_tp
def test_tp_promp_splits_recover_training_frames():
    from rearrange_drake.lfd.tp_promp_data import load_splits
    splits = load_splits(TP_PROMP / "sweeping.mat", 4)
    assert len(splits) == 100
    assert sum(s.has_copy_of_test for s in splits) == 29  # as shared/data/README.md says
    s = splits[0]
    assert len(s.train) == 6 and len(s.test_frames) == 4 and s.truth.shape == (23, 3)
    # Each recovered frame maps the demo's frame coordinates exactly onto its world path.
    import scipy.io
    raw = scipy.io.loadmat(str(TP_PROMP / "sweeping.mat"), squeeze_me=True,
                           struct_as_record=False)["Data"][0]
    for m, demo in enumerate(s.train):
        for j, frame in enumerate(demo.frames):
            local = frame.to_local(demo.data)[:, 1:]
            np.testing.assert_allclose(local, raw.train_traj_tp_pmp[m][:, 3 * j:3 * j + 3],
                                       atol=1e-6)


@needs_tp
def test_pair_frames_rebuild_the_files():
    import scipy.io
    from rearrange_drake.lfd.tp_promp_data import four_frames
    for name in ("shooting.mat", "sweeping.mat"):
        data = scipy.io.loadmat(str(TP_PROMP / name), squeeze_me=True,
                                struct_as_record=False)["Data"]
        for s in data:
            np.testing.assert_allclose(four_frames(s.HTs_test_tp_gmm), s.HTs_test_tp_pmp,
                                       atol=1e-9)


@needs_tp
def test_validation_copies_of_the_test_demonstration_are_withheld():
    from rearrange_drake.lfd.tp_promp_data import base_id, load_splits
    sweep = load_splits(TP_PROMP / "sweeping.mat", 4)
    withheld = [s for s in sweep if s.validation is None]
    assert len(withheld) == 8 and all(s.validation_is_test_copy for s in withheld)
    shoot = load_splits(TP_PROMP / "shooting.mat", 2)
    assert all(s.validation is not None for s in shoot)
    import scipy.io
    raw = scipy.io.loadmat(str(TP_PROMP / "sweeping.mat"), squeeze_me=True,
                           struct_as_record=False)["Data"]
    for s, r in zip(sweep, raw):
        assert s.validation_is_test_copy == (base_id(r.validation_ID) == base_id(r.test_ID))
        assert (s.validation is None) == s.validation_is_test_copy
        if s.validation is not None:
            assert base_id(s.validation.name) != base_id(r.test_ID)
            # Its frames map the stored validation path as the data's convention says.
            np.testing.assert_allclose(s.validation.frames[0].b[1:], r.HTs_validation[0][:3, 3])
            assert len(s.validation.frames) == 4


def test_synthetic_data_are_seeded_and_well_formed():
    from rearrange_drake.lfd import synthetic
    from rearrange_drake.lfd.tp_promp_data import splits_from_records
    records = synthetic.records()
    again = synthetic.records()
    assert len(records) == synthetic.SPLITS == 100
    np.testing.assert_array_equal(records[7].train_trajs_global, again[7].train_trajs_global)
    other = synthetic.records(seed=synthetic.SEED + 1)
    assert not np.allclose(other[0].test_traj_global, records[0].test_traj_global)
    ids = set()
    for r in records:
        split_ids = [*r.train_ID, r.validation_ID, r.test_ID]
        assert len(set(split_ids)) == 8  # train, validation and test all differ
        ids |= set(split_ids)
        assert r.train_trajs_global.shape == (6, 120, 3) and r.test_traj_global.shape == (120, 3)
    assert len(ids) == synthetic.DEMONSTRATIONS
    splits = splits_from_records(records[:3], 4)
    for s in splits:
        for d in s.train:
            rotations = [f.A[1:, 1:] for f in d.frames]
            assert all(np.allclose(R.T @ R, np.eye(3), atol=1e-9) for R in rotations)
            # The object frames are rotated, unlike Table 4's translation-only ones.
            assert not np.allclose(rotations[0], np.eye(3), atol=0.05)
        assert s.validation is not None and not s.has_copy_of_test


def test_synthetic_mat_file_reads_back_the_same_splits(tmp_path):
    from rearrange_drake.lfd import synthetic
    from rearrange_drake.lfd.tp_promp_data import load_splits, splits_from_records
    path = tmp_path / "synth.mat"
    result = subprocess.run([sys.executable, "-m", "rearrange_drake.lfd.synthetic", str(path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    read = load_splits(path, 4)
    built = splits_from_records(synthetic.records(), 4)
    assert len(read) == len(built) == 100
    for a, b in zip(read[::17], built[::17]):
        np.testing.assert_allclose(a.truth, b.truth)
        assert [d.name for d in a.train] == [d.name for d in b.train]
        for da, db in zip(a.train, b.train):
            np.testing.assert_allclose(da.x, db.x)
            for fa, fb in zip(da.frames, db.frames):
                np.testing.assert_allclose(fa.A, fb.A, atol=1e-9)
        for fa, fb in zip(a.test_frames, b.test_frames):
            np.testing.assert_allclose(fa.A, fb.A)


@needs_tp
def test_pooled_reference_never_trains_on_the_demonstration_or_its_copies():
    from rearrange_drake.bench.lfd_tp_promp import distinct_demonstrations, pooled_training_sets
    from rearrange_drake.lfd.tp_promp_data import base_id, load_splits
    demos = distinct_demonstrations(load_splits(TP_PROMP / "sweeping.mat", 4))
    assert len({d.name for d in demos}) == len(demos) == 36  # 12 motions, 2 copies each
    rng = np.random.default_rng(0)
    for held in demos:
        sets = pooled_training_sets(demos, held, 2, rng)
        assert [label for label, _ in sets] == ["all", "n6", "n6", "n12", "n12", "n24", "n24"]
        assert len(sets[0][1]) == 33
        for label, train in sets:
            assert all(base_id(d.name) != base_id(held.name) for d in train)
            assert label == "all" or len({d.name for d in train}) == int(label[1:])


def _bench(tmp_path, *args):
    path = tmp_path / "out.json"
    result = subprocess.run([sys.executable, "-m", "rearrange_drake", "bench", *args, "--json",
                             str(path)], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return json.loads(path.read_text())


@needs_tp
def test_bench_lfd_tp_promp_small(tmp_path):
    res = _bench(tmp_path, "lfd-tp-promp", "--splits", "3")
    m, targets = res["metrics"], res["targets"]
    for key in ("ours_shoot_start_mm", "tpgmm_sweep_mean_mm", "promp_shoot_dtw_mm",
                "ours_sweep_end_sd_mm", "tpgmm4_sweep_dtw_mm", "ours_synth_mean_mm",
                "tpgmm_synth_end_mm", "ours_fixed12_synth_mean_mm"):
        assert np.isfinite(m[key]) and m[key] > 0
    assert m["promp_shoot_mean_mm"] > m["ours_shoot_mean_mm"]
    assert targets["ours_shoot_mean_mm"]["value"] == 40
    # Issue 16: TP-ProMP's column, every baseline, the best fixed state count, both data sets.
    assert targets["ours_minus_tp_promp_sweep_end_mm"]["value"] == 0.0
    assert m["ours_minus_tp_promp_sweep_mean_mm"] == pytest.approx(m["ours_sweep_mean_mm"] - 106.4)
    for task in ("shoot", "sweep", "synth"):
        best = min(m[f"{b}_{task}_mean_mm"] for b in ("tpgmm", "tpgmm4", "promp"))
        assert m[f"ours_minus_best_baseline_{task}_mean_mm"] == pytest.approx(
            m[f"ours_{task}_mean_mm"] - best)
        k = m[f"best_fixed_states_{task}"]
        assert m[f"ours_over_best_fixed_states_{task}_mean"] == pytest.approx(
            m[f"ours_{task}_mean_mm"] / m[f"ours_fixed{k}_{task}_mean_mm"])
        assert targets[f"ours_over_best_fixed_states_{task}_mean"]["value"] == 1.05
    # The reference learning curve is reported beside the protocol, without targets.
    assert m["pooled_shoot_demonstrations"] >= 7 and np.isfinite(m["pooled_n6_shoot_mean_mm"])
    assert np.isfinite(m["pooled_all_sweep_dtw_mm"])
    assert not any(k.startswith("pooled") for k in res["targets"])


@needs_tp
def test_bench_lfd_tp_promp_bad_states_exit_2(tmp_path):
    result = subprocess.run([sys.executable, "-m", "rearrange_drake", "bench", "lfd-tp-promp",
                             "--states", "0"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--states" in result.stderr
    assert "Traceback" not in result.stderr


@needs_paper
def test_bench_lfd_random_small(tmp_path):
    res = _bench(tmp_path, "lfd-random", "--pairs", "3", "--timing-repeats", "2")
    m = res["metrics"]
    for key in ("ours_feasible_share", "tpgmm_feasible_share", "ours_mixed_feasible_share",
                "ours_min_feasible_share_by_distance"):
        assert 0.0 <= m[key] <= 1.0
    assert m["fit_reproduce_ms_median"] > 0 and m["tpgmm_fit_reproduce_ms_median"] > 0
