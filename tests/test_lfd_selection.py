"""Capacity chosen from the demonstrations: held-out cases, weights, and what they choose."""

import dataclasses as dc
import math

import numpy as np
import pytest

from rearrange_drake.lfd import selection, synthetic
from rearrange_drake.lfd.demos import Demonstration
from rearrange_drake.lfd.relevance import LfdConfig, capacities, generate_path
from rearrange_drake.lfd.tp_promp_data import splits_from_records
from rearrange_drake.lfd.tpgmm import TaskFrame

from test_lfd_data import TP_PROMP, needs_tp
from test_tpgmm import demo_set


def moved_copy(demo, shift, angle, name):
    """The same motion with its frames moved rigidly (an augmented copy)."""
    move = TaskFrame.planar(shift, angle)
    x = demo.x @ move.A[1:, 1:].T + move.b[1:]
    frames = [TaskFrame(move.A @ f.A, move.A @ f.b + move.b) for f in demo.frames]
    return Demonstration(demo.t.copy(), x, frames, name)


def loop_demos(n=6, seed=0, points=60):
    """Planar loops drawn in their start frame: a shape few states cannot follow."""
    rng = np.random.default_rng(seed)
    demos = []
    for k in range(n):
        start, angle = rng.uniform(-0.5, 0.5, 2), rng.uniform(0, 2 * math.pi)
        s = np.linspace(0, 1, points)
        r = 0.2 * (1 + 0.05 * rng.standard_normal())
        local = np.column_stack([r * np.sin(2 * math.pi * s) + 0.3 * s,
                                 r * (1 - np.cos(2 * math.pi * s))])
        local += rng.normal(0, 0.002, local.shape)
        first = TaskFrame.planar(start, angle)
        x = local @ first.A[1:, 1:].T + start
        last = TaskFrame.planar(x[-1], angle)
        demos.append(Demonstration(s.copy(), x, [first, last], f"loop{k}"))
    return demos


def test_copies_are_held_out_together():
    demos = demo_set(n=5)
    demos.append(moved_copy(demos[2], [0.3, -0.2], 0.7, "copy of 2"))
    assert selection.same_path_groups(demos) == [0, 1, 2, 3, 4, 2]
    cases = selection.holdout_cases(demos)
    assert len(cases) == 6  # five groups, one of them with two members
    for train, held in cases:
        assert all(d is not held for d in train)
        if held.name in ("demo2", "copy of 2"):  # neither trains while its twin is held out
            assert {d.name for d in train}.isdisjoint({"demo2", "copy of 2"})


def test_holdouts_are_capped_and_validation_copies_ignored():
    demos = demo_set(n=20)
    cases = selection.holdout_cases(demos, max_holdouts=6)
    held = [h.name for _, h in cases]
    assert len(held) == 6 and held[0] == "demo0" and held[-1] == "demo19"  # spread evenly
    assert all(len(train) == 19 for train, _ in cases)
    copy = moved_copy(demos[4], [0.1, 0.1], 1.0, "validation copy")
    fresh = demo_set(n=1, seed=7)[0]
    cases = selection.holdout_cases(demos[:6], [copy, fresh])
    assert [h.name for _, h in cases] == [f"demo{k}" for k in range(6)] + [fresh.name]
    assert len(cases[-1][0]) == 6  # a validation demonstration is predicted from all of them


def test_weights_follow_the_held_out_error():
    rng = np.random.default_rng(0)
    base = rng.uniform(10, 20, 6)
    errors = np.array([base, base, base + 0.1, base * 3])
    w = selection.capacity_weights(errors)
    assert w.sum() == pytest.approx(1.0)
    assert w[0] == pytest.approx(w[1]) and w[2] < w[0] and w[2] > 0.5 * w[0]
    assert w[3] < 1e-6  # clearly worse: next to nothing
    members = selection.heaviest(w, max_members=2)
    assert [k for k, _ in members] == [0, 1] and sum(v for _, v in members) == pytest.approx(1)


def test_pruning_must_be_clearly_better():
    base = np.array([10.0, 12.0, 9.0, 11.0, 10.0, 13.0])
    assert selection.clearly_better(base - 2.0 + 0.1 * np.arange(6) % 2, base)
    assert not selection.clearly_better(base + np.array([-1.0, 1, -1, 1, -1, 0.5]), base)
    assert not selection.clearly_better(base[:1] - 5, base[:1])  # one case proves nothing


def test_a_fixed_capacity_is_not_searched():
    demos = demo_set(n=6)
    members = capacities(demos, LfdConfig(n_states=3, reg_scale=0.0, threshold=0.6))
    assert len(members) == 1 and members[0][1] == 1.0
    assert (members[0][0].n_states, members[0][0].reg_scale, members[0][0].threshold) == \
        (3, 0.0, 0.6)
    # --states K fixes only the state count: the other choices are still made.
    members = capacities(demos, LfdConfig(n_states=3))
    assert {c.n_states for c, _ in members} == {3} and len(members) > 1


def test_loops_get_many_states_and_the_path_follows_them():
    demos = loop_demos()
    train, held = demos[:-1], demos[-1]
    members = capacities(train, LfdConfig(), select=False)
    assert sum(c.n_states * w for c, w in members) >= 6
    assert all(c.n_states > 2 for c, _ in members)  # one or two states: no share at all
    chosen = generate_path(train, held.frames, held.t, select=False).path
    two = generate_path(train, held.frames, held.t, LfdConfig(n_states=2), select=False).path
    err = lambda p: np.linalg.norm(p - held.x, axis=1).mean()  # noqa: E731
    assert err(chosen) < 0.3 * err(two)


def test_the_choice_does_not_depend_on_units():
    demos = loop_demos(n=5)
    mm = [Demonstration(d.t, 1000 * d.x, [TaskFrame(f.A, np.r_[0.0, 1000 * f.b[1:]])
                                          for f in d.frames], d.name) for d in demos]
    # Without the absolute covariance floors (reg, reg_init), which are in data units (and
    # states of several time steps each, which need none).
    config = LfdConfig(reg=0.0, reg_init=0.0, state_grid=(1, 2, 3, 4, 6))
    in_m = [(c.n_states, c.reg_scale, round(w, 6))
            for c, w in capacities(demos, config, select=False)]
    in_mm = [(c.n_states, c.reg_scale, round(w, 6))
             for c, w in capacities(mm, config, select=False)]
    assert in_m == in_mm and len(in_m) > 1


def test_synthetic_data_get_more_states_than_table_4_shooting():
    weighted = lambda splits: np.mean([sum(c.n_states * w for c, w in  # noqa: E731
                                           capacities(s.train, LfdConfig(), select=False))
                                       for s in splits])
    assert weighted(splits_from_records(synthetic.records()[:5])) > 8


@needs_tp
def test_table_4_shooting_gets_few_states():
    from rearrange_drake.lfd.tp_promp_data import load_splits
    splits = load_splits(TP_PROMP / "shooting.mat")[:5]
    weighted = np.mean([sum(c.n_states * w for c, w in
                            capacities(s.train, LfdConfig(), select=False)) for s in splits])
    assert weighted < 4


def test_result_reports_its_capacities():
    demos = demo_set(n=6)
    result = generate_path(demos[:5], demos[5].frames, demos[5].t)
    weights = [w for *_, w in result.capacities]
    assert sum(weights) == pytest.approx(1.0) and weights == sorted(weights, reverse=True)
    assert len(weights) <= LfdConfig().max_members
    assert all(k in LfdConfig().state_grid for k, *_ in result.capacities)
    single = generate_path(demos[:5], demos[5].frames, demos[5].t,
                           dc.replace(LfdConfig(), n_states=4, reg_scale=0.0, threshold=0.6))
    assert single.capacities == [(4, 0.0, 0.6, 1.0)]


def test_members_fit_a_point_budget():
    from rearrange_drake.lfd.relevance import member_count
    config = LfdConfig()
    assert member_count(demo_set(n=6), config) == 3  # 6 x 34 thinned points: 1200 // 204 x 1
    assert member_count([dc.replace(d, t=d.t[:23], x=d.x[:23]) for d in demo_set(n=6)],
                        config) == config.max_members  # Table 4's size: 6 x 23 points
    assert member_count(demo_set(n=25), config) == 1  # the robot's datasets: one path


def test_an_unusable_capacity_gives_way_to_the_next(monkeypatch):
    from rearrange_drake.lfd import relevance
    from test_tpgmm import bowed_path
    from rearrange_drake.lfd.demos import start_goal_frames
    demos = demo_set(n=6, seed=3, bow=1.0)  # every one bows far out: none transfers inside
    frames = start_goal_frames(bowed_path([-0.6, 0.6], [0.6, 0.6]))
    times = np.linspace(0, 1, 100)
    config = LfdConfig(workspace=((-1.2, -1.2), (1.2, 1.2)), end_tolerance=0.05,
                       member_points=1)
    leaves = dc.replace(config, n_states=8, reg_scale=0.0, threshold=math.inf)
    stays = dc.replace(config, n_states=12, reg_scale=0.0, threshold=math.inf)
    assert np.abs(generate_path(demos, frames, times, leaves).path).max() > 1.2
    assert relevance.usable(generate_path(demos, frames, times, stays).path, frames, config)
    monkeypatch.setattr(relevance, "capacities", lambda *a, **k: (
        [(leaves, 0.7), (stays, 0.3)], np.array([[0.7] * 21, [0.3] * 21])))
    result = generate_path(demos, frames, times, config)
    assert result.capacities == [(12, 0.0, math.inf, 1.0)]
    assert relevance.usable(result.path, frames, config)


def test_relevance_costs_are_eq_11_per_demonstration():
    from rearrange_drake.lfd.relevance import fit_tpgmm, kl_gaussian, select_relevant
    demos = demo_set(n=7)
    config = LfdConfig(n_states=5, reg_scale=0.0)
    model = fit_tpgmm(demos, config)
    frames = demo_set(n=1, seed=11)[0].frames
    costs = select_relevant(model, demos, frames, config).costs
    trial = model.mixture_in(frames)
    for m, demo in enumerate(demos):  # the sum over states and frames, one demonstration
        gamma = np.exp(model._e_step(model.project([demo]))[0])  # its responsibilities
        total = 0.0
        for f_new, f_own in zip(frames, demo.frames):
            local = f_own.to_local(demo.data)[:, 1:]
            w = gamma.sum(axis=0)
            mean = gamma.T @ local / w[:, None]
            for k in range(5):
                diff = local - mean[k]
                cov = (gamma[:, k, None] * diff).T @ diff / w[k] + config.reg_init * np.eye(2)
                t_mean = f_new.to_local(trial.means)[k, 1:]
                t_cov = (f_new.A.T @ trial.covs[k] @ f_new.A)[1:, 1:]
                total += float(kl_gaussian(t_mean, t_cov, mean[k], cov))
        assert costs[m] == pytest.approx(total, rel=1e-6)


def _with_a_random_third_frame():
    """Training demonstrations and a held-out one, each with a third frame placed at random
    (it carries nothing about the path)."""
    rng = np.random.default_rng(4)
    demos = [dc.replace(d, frames=[*d.frames, TaskFrame.planar(rng.uniform(-1, 1, 2),
                                                               rng.uniform(0, 2 * math.pi))])
             for d in demo_set(n=7, seed=2)]
    return demos[:-1], demos[-1]


def test_frame_sets_drop_a_frame_that_carries_nothing():
    train, held = _with_a_random_third_frame()
    config = LfdConfig(frame_sets=((0, 1, 2), (0, 1)))
    members = capacities(train, config, select=False)
    weight = {f: sum(w for c, w in members if c.frames == f) for f in config.frame_sets}
    assert weight[(0, 1)] > weight[(0, 1, 2)]  # (the product already gives it little weight)
    result = generate_path(train, held.frames, held.t, config, select=False)
    assert (0, 1) in result.frames
    err = lambda p: np.linalg.norm(p - held.x, axis=1).mean()  # noqa: E731
    two = generate_path(train, held.frames, held.t, dc.replace(config, frame_sets=None,
                                                               frames=(0, 1)), select=False)
    three = generate_path(train, held.frames, held.t, select=False)
    assert set(two.frames) == {(0, 1)} and set(three.frames) == {None}
    assert err(two.path) < err(three.path) and err(result.path) < err(three.path)


def test_capacities_are_weighted_phase_by_phase():
    """Held-out errors weigh the capacities near each phase of the path (time_local), not
    once for the whole path: on the synthetic data (a loop, then an approach) that takes the
    start and the end from the capacities best there, and the path's mean error no worse."""
    splits = splits_from_records(synthetic.records()[:10])
    err = {True: [], False: []}
    for s in splits:
        for local in (True, False):
            path = generate_path(s.train, s.test_frames, s.test_t,
                                 LfdConfig(time_local=local), select=False).path
            d = np.linalg.norm(path - s.truth, axis=1)
            err[local].append((d[0], d[-1], d.mean()))
    local, whole = np.mean(err[True], axis=0), np.mean(err[False], axis=0)
    assert local[0] < 0.9 * whole[0] and local[1] < 0.9 * whole[1]
    assert local[2] <= whole[2] * 1.01
    # The phase weights of the fitted members make the path: they sum to 1 at every step.
    ranked, curves = capacities(splits[0].train, LfdConfig(), select=False, with_curves=True)
    assert curves.shape == (len(ranked), LfdConfig().local_points)
    assert np.all(curves >= 0) and np.all(curves.sum(axis=0) <= 1 + 1e-9)
    assert [w for _, w in ranked] == pytest.approx(list(curves.mean(axis=1) /
                                                        curves.mean(axis=1).sum()), rel=1e-6)


def test_frame_weights_must_earn_their_place():
    train, held = _with_a_random_third_frame()
    grid = ((1.0, 1.0, 1.0), (1.0, 1.0, 0.1))
    result = generate_path(train, held.frames, held.t, LfdConfig(frame_weight_grid=grid),
                           select=False)
    assert set(result.frame_weights) == {grid[1]}  # it carries nothing: down-weighted
    err = lambda p: np.linalg.norm(p - held.x, axis=1).mean()  # noqa: E731
    plain = generate_path(train, held.frames, held.t, select=False)
    assert set(plain.frame_weights) == {None} and err(result.path) < err(plain.path)
    # Where no alternative is clearly better, the first (the default) stays.
    two = demo_set(n=7, seed=2)
    same = ((1.0, 1.0), (1.0, 0.02))  # the goal frame all but left out: worse
    result = generate_path(two[:-1], two[-1].frames, two[-1].t,
                           LfdConfig(frame_weight_grid=same), select=False)
    assert set(result.frame_weights) == {same[0]}
