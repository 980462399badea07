"""TPGMM numerics: EM really runs, GMR agrees with the gmr package, reproduction and frames."""

import math

import numpy as np
import pytest

from rearrange_drake.lfd.demos import Demonstration, demonstration_from_path, start_goal_frames
from rearrange_drake.lfd.relevance import LfdConfig, generate_path, kl_gaussian, select_relevant
from rearrange_drake.lfd.relevance import fit_tpgmm
from rearrange_drake.lfd.tpgmm import (TPGMM, FrameError, GaussianMixture, TaskFrame,
                                       binned_paths, gmr, product_of_gaussians)


def bowed_path(start, goal, bow=0.15, n=100, noise=0.0, rng=None):
    """A human-like reach: minimum-jerk progress along the chord, bowed sideways."""
    s = np.linspace(0, 1, n)
    progress = 10 * s**3 - 15 * s**4 + 6 * s**5
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    chord = goal - start
    normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
    path = start + np.outer(progress, chord) + np.outer(bow * np.linalg.norm(chord) *
                                                         np.sin(np.pi * progress), normal)
    if noise:
        path += rng.normal(0, noise, path.shape)
    return path


def demo_set(n=8, seed=0, bow=0.15):
    rng = np.random.default_rng(seed)
    demos = []
    for k in range(n):
        start = rng.uniform([-0.9, -0.6], [-0.5, 0.6])
        goal = rng.uniform([0.4, -0.6], [0.9, 0.6])
        demos.append(demonstration_from_path(bowed_path(start, goal, bow, noise=0.003, rng=rng),
                                             name=f"demo{k}"))
    return demos


def test_frames_must_be_rotations():
    with pytest.raises(FrameError):
        TaskFrame(np.diag([1.0, 2.0, 1.0]), np.zeros(3))
    with pytest.raises(FrameError):
        TaskFrame(np.diag([1.0, 1.0, -1.0]), np.zeros(3))  # a reflection
    f = TaskFrame.planar([0.3, -0.2], math.radians(45))
    x = np.array([[0.5, 1.0, 2.0]])
    mean, _ = f.gaussian_to_world(f.to_local(x), np.eye(3))
    np.testing.assert_allclose(mean, x)


def test_em_increases_log_likelihood_monotonically_and_moves_the_means():
    demos = demo_set()
    model = TPGMM(n_states=6, max_iter=40, tol=0.0)
    z = model.project(demos)
    model._initialise(z, 6)
    initial_means = model.means.copy()
    result = model.fit(demos)
    ll = np.array(result.log_likelihood)
    assert len(ll) > 10
    assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[:-1])), np.diff(ll).min()
    assert ll[-1] > ll[0] + 0.1
    assert np.abs(model.means - initial_means).max() > 1e-3  # EM writes the means back
    assert np.abs(model.covs).max() > 0 and np.isclose(model.priors.sum(), 1.0)


def test_binned_paths_match_the_model():
    demos = demo_set()
    z = TPGMM.project(demos[:6])
    held = demos[7]
    scales = [0.0, 1e-3, 1e-2]
    states = (1, 3, 8, 40)
    for k, paths in zip(states, binned_paths(z, held.frames, held.t, states, 1e-8, 1e-4,
                                             scales)):
        for r, path in zip(scales, paths):
            model = TPGMM(k, reg=1e-8, reg_init=1e-4, max_iter=0, reg_scale=r)
            fit = model.fit_data(z)
            assert fit.iterations == 0 and fit.converged
            np.testing.assert_allclose(path, model.reproduce(held.frames, held.t)[0], atol=1e-9)


def test_frame_weights_scale_each_frame_in_the_product():
    means, covs = np.array([[0.0], [2.0]]), np.array([[[1.0]], [[1.0]]])
    m, c = product_of_gaussians(means, covs, weights=[1.0, 0.0])  # the second left out
    assert m[0] == pytest.approx(0.0) and c[0, 0] == pytest.approx(1.0)
    m, c = product_of_gaussians(means, covs, weights=[1.0, 3.0])  # precisions 1 and 3
    assert m[0] == pytest.approx(1.5) and c[0, 0] == pytest.approx(0.25)
    # The batched binned paths (what cross-validation scores) match a model with the weights.
    demos = demo_set()
    z = TPGMM.project(demos[:6])
    held = demos[7]
    grid = np.array([[1.0, 1.0], [1.0, 0.2], [0.0, 1.0]])
    for k, paths in zip((2, 6), binned_paths(z, held.frames, held.t, (2, 6), 1e-8, 1e-4,
                                             [0.0, 1e-2], grid)):
        assert paths.shape[:2] == (3, 2)
        for w, per_reg in zip(grid, paths):
            for r, path in zip([0.0, 1e-2], per_reg):
                model = TPGMM(k, reg=1e-8, reg_init=1e-4, max_iter=0, reg_scale=r,
                              frame_weights=w)
                model.fit_data(z)
                np.testing.assert_allclose(path, model.reproduce(held.frames, held.t)[0],
                                           atol=1e-9)


def test_reg_scale_follows_the_data_units():
    demos = demo_set(n=4)
    z = TPGMM.project(demos)
    # No absolute floors (reg, reg_init), so that only reg_scale regularises.
    a, b = (TPGMM(4, reg=0.0, reg_init=0.0, reg_scale=1e-2, max_iter=3) for _ in range(2))
    a.fit_data(z)
    scaled = z.copy()
    scaled[:, :, 1:] *= 1000.0  # metres to millimetres
    b.fit_data(scaled)
    np.testing.assert_allclose(b.means[:, :, 1:], 1000 * a.means[:, :, 1:], rtol=1e-6)
    np.testing.assert_allclose(b.covs[:, :, 1:, 1:], 1e6 * a.covs[:, :, 1:, 1:], rtol=1e-5)
    # The ridge itself: 1 % of each frame's mean spatial variance on space, at initialisation.
    ridged, plain = (TPGMM(4, reg=0.0, reg_init=0.0, reg_scale=r, max_iter=0) for r in (1e-2, 0))
    ridged.fit_data(z)
    plain.fit_data(z)
    for p in range(z.shape[0]):
        spatial = 1e-2 * z[p, :, 1:].var(axis=0).mean()
        np.testing.assert_allclose(ridged.covs[p, :, 1:, 1:] - plain.covs[p, :, 1:, 1:],
                                   np.broadcast_to(spatial * np.eye(2), (4, 2, 2)), rtol=1e-9)


def test_covariances_map_as_a_sigma_a_transpose():
    rot = TaskFrame.planar([1.0, 2.0], math.radians(30))
    cov = np.diag([0.1, 4.0, 1.0])
    _, world = rot.gaussian_to_world(np.zeros(3), cov)
    np.testing.assert_allclose(world, rot.A @ cov @ rot.A.T)
    np.testing.assert_allclose(np.linalg.eigvalsh(world), np.linalg.eigvalsh(cov))


def test_gmr_matches_the_gmr_package():
    gmr_package = pytest.importorskip("gmr")
    rng = np.random.default_rng(3)
    k, d = 4, 3
    priors = rng.dirichlet(np.ones(k))
    means = rng.normal(size=(k, d))
    covs = []
    for _ in range(k):
        a = rng.normal(size=(d, d))
        covs.append(a @ a.T + 0.1 * np.eye(d))
    covs = np.array(covs)
    x = np.linspace(-2, 2, 25).reshape(-1, 1)
    ours, _ = gmr(GaussianMixture(priors, means, covs), x, [0], [1, 2])
    reference = gmr_package.GMM(k, priors=priors, means=means, covariances=covs).predict([0], x)
    np.testing.assert_allclose(ours, reference, atol=1e-10)


def test_product_of_gaussians_matches_closed_form():
    m, c = product_of_gaussians(np.array([[0.0], [2.0]]), np.array([[[1.0]], [[1.0]]]))
    assert m[0] == pytest.approx(1.0) and c[0, 0] == pytest.approx(0.5)


def test_reproduces_a_training_demonstration_from_its_own_frames():
    demos = demo_set()
    model = TPGMM(n_states=8)
    model.fit(demos)
    for demo in demos[:3]:
        path, _ = model.reproduce(demo.frames, demo.t)
        err = np.linalg.norm(path - demo.x, axis=1)
        assert err.mean() < 0.03 and err[0] < 0.01 and err[-1] < 0.01


@pytest.mark.parametrize("angle_deg", [45, 135, 225, 315])
def test_frames_at_diagonal_angles_give_finite_paths(angle_deg):
    demos = demo_set()
    a = math.radians(angle_deg)
    frames = [TaskFrame.planar([-0.5, 0.0], a), TaskFrame.planar([0.5, 0.2], a)]
    result = generate_path(demos, frames, np.linspace(0, 1, 100))
    # The authors' singular "orientation" matrices turned these angles into NaN paths.
    assert np.all(np.isfinite(result.path)) and np.all(np.isfinite(result.covs))


def test_start_orientation_changes_the_path():
    demos = demo_set()
    model = fit_tpgmm(demos, LfdConfig())
    t = np.linspace(0, 1, 100)
    a, _ = model.reproduce([TaskFrame.planar([-0.5, 0], 0.0), TaskFrame.planar([0.5, 0], 0.0)], t)
    b, _ = model.reproduce([TaskFrame.planar([-0.5, 0], 1.2), TaskFrame.planar([0.5, 0], 0.0)], t)
    assert np.linalg.norm(a[10] - b[10]) > 0.01


def test_relevance_selection_drops_an_injected_outlier():
    demos = demo_set(n=8)
    rng = np.random.default_rng(9)
    # A wild demonstration: a huge detour in the opposite bow direction.
    outlier = demonstration_from_path(bowed_path([-0.7, 0.0], [0.7, 0.1], bow=-1.2, noise=0.003,
                                                 rng=rng), name="outlier")
    demos.insert(3, outlier)
    config = LfdConfig(n_states=8)
    model = fit_tpgmm(demos, config)
    new_frames = start_goal_frames(bowed_path([-0.6, 0.1], [0.6, -0.1]))
    selection = select_relevant(model, demos, new_frames, config)
    assert 3 in selection.irrelevant
    assert selection.normalised[3] == pytest.approx(1.0)
    assert len(selection.kept) >= config.min_keep


def test_duplicate_demonstration_is_redundant():
    demos = demo_set(n=6)
    demos.append(Demonstration(demos[2].t.copy(), demos[2].x.copy(), demos[2].frames, "copy"))
    config = LfdConfig(n_states=6)
    selection = select_relevant(fit_tpgmm(demos, config), demos, demos[0].frames, config)
    assert 6 in selection.redundant and 6 not in selection.kept


def test_kl_divergence_closed_form():
    assert kl_gaussian(np.zeros(2), np.eye(2), np.zeros(2), np.eye(2)) == pytest.approx(0.0)
    # KL(N(0,1) || N(1,2)) in 1-D: 0.5 * (log 2 + 1/2 - 1 + 1/2)
    assert kl_gaussian([0.0], [[1.0]], [1.0], [[2.0]]) == pytest.approx(0.5 * math.log(2))
    with pytest.raises(np.linalg.LinAlgError):
        kl_gaussian(np.zeros(2), np.eye(2), np.zeros(2), np.zeros((2, 2)))


def test_demonstrations_that_would_leave_the_workspace_are_dropped():
    # Half the demonstrations bow far to one side: carried to a bowed move near the top of
    # a 1.3-wide workspace, they leave it, and so does the path of all eight. (No KL pruning:
    # threshold above 1, so only the workspace decides; the capacity fixed, so one path.)
    demos = demo_set(n=4, seed=1, bow=0.1) + demo_set(n=4, seed=2, bow=1.5)
    frames = start_goal_frames(bowed_path([-0.6, 0.5], [0.6, 0.5], bow=0.5))
    times = np.linspace(0, 1, 100)
    box = ((-1.3, -1.3), (1.3, 1.3))
    fixed = dict(n_states=8, reg_scale=0.0, threshold=1.5)
    plain = generate_path(demos, frames, times, LfdConfig(**fixed)).path
    assert np.abs(plain).max() > 1.3
    result = generate_path(demos, frames, times, LfdConfig(**fixed, workspace=box,
                                                           end_tolerance=0.05))
    assert np.abs(result.path).max() <= 1.3
    assert result.selection.outside == [4, 5, 6, 7] and result.selection.kept == [0, 1, 2, 3]
    assert np.linalg.norm(result.path[0] - [-0.6, 0.5]) < 0.05


def test_a_second_dataset_is_used_when_the_first_path_leaves_the_workspace():
    from rearrange_drake.lfd.relevance import generate_path_from
    wide, tight = demo_set(n=6, seed=3, bow=1.0), demo_set(n=6, seed=4, bow=0.1)
    frames = start_goal_frames(bowed_path([-0.6, 0.8], [0.6, 0.8]))
    config = LfdConfig(n_states=8, workspace=((-1.2, -1.2), (1.2, 1.2)), end_tolerance=0.05)
    result, used = generate_path_from([wide, tight], frames, config)
    assert used == 1 and np.abs(result.path).max() <= 1.2
    _, used = generate_path_from([tight, wide], frames, config)
    assert used == 0


def test_table_paths_choose_each_datasets_capacities_once(monkeypatch):
    """lfd_path keeps each shipped dataset's ranking of capacities (table_paths.
    dataset_ranking): the same paths, to the bit, as choosing them afresh for every move,
    and each dataset's cross-validation run once."""
    from rearrange_drake.lfd import table_paths
    moves = [((-0.2, -0.1), (0.15, 0.05)), ((0.1, 0.2), (-0.2, -0.15)),
             ((-0.25, 0.1), (0.05, 0.12)), ((0.2, -0.2), (-0.1, 0.15))]
    table_paths.dataset_ranking.cache_clear()
    kept = [table_paths.lfd_path(a, b) for a, b in moves]
    info = table_paths.dataset_ranking.cache_info()
    used = {table_paths.choose_dataset(np.array(a), np.array(b)) for a, b in moves}
    assert info.misses == len(used) < len(moves) and info.hits == len(moves) - len(used)
    monkeypatch.setattr(table_paths, "dataset_ranking", table_paths.dataset_ranking.__wrapped__)
    for (a, b), path in zip(moves, kept):
        np.testing.assert_array_equal(table_paths.lfd_path(a, b), path)
