"""Per-sample statuses (jaxmorph.cell.sample_status) and the cell figure (jaxmorph.show.draw).

* the status shares equal the problem's terms (coverage and the share lost to each cause), on
  random designs of a cell with limits and every kind of obstacle, and on the fast path;
* statuses equal a NumPy check (radii, the law of cosines, point-to-segment distances) on points
  placed by hand: outside the annulus, past a joint limit, a link through a post, free;
* draw() returns a figure, writes a PNG that reads back, and refuses what it cannot draw.
"""

from __future__ import annotations

import jax
import matplotlib.figure
import matplotlib.image
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import show
from jaxmorph.cell import ArmSpace, sample_status
from jaxmorph.scene import Disc, HalfPlane, Polygon, Scene

# an action's terms and its full design, in one program per problem structure (run in float64)
terms_and_design = jax.jit(lambda prob, a: (prob.terms(a), prob.design(a)))
CAUSES = ("lost_unreachable", "lost_joint_limit", "lost_collision")

SCENE = Scene((Disc((0.25, 0.05), 0.05), Polygon([(-0.45, 0.1), (-0.3, 0.1), (-0.3, 0.3), (-0.45, 0.3)]),
               HalfPlane((0.0, -0.06), (0.0, 1.0))), clearance=0.01)
CELL = ArmSpace(lengths=((0.1, 0.5), (0.05, 0.4)), base=((-0.05, 0.05), (-0.05, 0.05)),
                limits=[(-0.3, 3.4), (-2.6, 2.6)], radius=0.015, scene=SCENE, branch="best")
PROBLEM = jm.Problem(jm.Rectangle(0.5, 0.25, center=(0.0, 0.3)), CELL, kind="hybrid", n_points=200)


def shares_match_terms(prob, actions):
    """Checks every action's status shares against its terms; returns the statuses."""
    statuses = []
    for a in actions:
        with jax.enable_x64(True):
            t, design = terms_and_design(prob, a)  # (NumPy in: no program compiled to stage it)
            design = np.asarray(design)
        s = sample_status(prob, design)
        statuses.append(s["status"])
        n = len(s["points"])
        assert s["points"].shape == (n, 2) and s["joints"].shape == (n, 3, 2) and s["status"].shape == (n,)
        shares = np.bincount(s["status"], minlength=4) / n
        assert shares[0] == pytest.approx(float(t.coverage), abs=1e-12)
        for code, cause in enumerate(CAUSES, 1):
            assert shares[code] == pytest.approx(float(getattr(t, cause)), abs=1e-12), cause
        assert s["down"] == bool(t.branch_down)
        np.testing.assert_allclose(s["joints"][:, 0], np.broadcast_to(design[2:4], (n, 2)))
        reach = s["status"] != 1  # the tip lands on every reachable sample
        np.testing.assert_allclose(s["joints"][reach, 2], s["points"][reach], atol=1e-9)
    return statuses


def test_status_shares_equal_the_terms_on_random_cell_designs(rng):
    actions = rng.uniform(-1, 1, (6, CELL.dim))
    statuses = np.concatenate(shares_match_terms(PROBLEM, actions))
    # every cause occurs in some design (otherwise the test would not see the attribution order)
    assert set(np.unique(statuses)) == {0, 1, 2, 3}


def test_status_shares_equal_the_terms_on_the_fast_path(rng):
    space = ArmSpace(limits=[None, (-2.4, -0.3)])
    assert space.fast_path
    prob = jm.Problem(jm.Ellipse(0.4, 0.25), space, kind="hybrid", n_points=180)
    shares_match_terms(prob, rng.uniform(-1, 1, (4, 2)))


def np_status(design, points, limits, radius, disc):
    """Elbow-up statuses by hand: radii, the law of cosines, point-to-segment distances."""
    l1, l2 = design[:2]
    r = np.hypot(points[:, 0], points[:, 1])
    reach = (r >= abs(l1 - l2) - 1e-12) & (r <= l1 + l2 + 1e-12)
    c = np.clip((r**2 - l1**2 - l2**2) / (2 * l1 * l2), -1, 1)
    t2 = -np.arccos(c)
    t1 = np.arctan2(points[:, 1], points[:, 0]) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    within = (t2 >= limits[0]) & (t2 <= limits[1])
    elbow = l1 * np.stack([np.cos(t1), np.sin(t1)], -1)
    centre, rad = np.asarray(disc[0]), disc[1]

    def dist(a, b):
        t = np.clip(np.sum((centre - a) * (b - a), -1) / np.sum((b - a) ** 2, -1), 0, 1)
        return np.hypot(*(a + t[:, None] * (b - a) - centre).T)

    free = (dist(np.zeros_like(elbow), elbow) >= rad + radius) & (dist(elbow, points) >= rad + radius)
    return np.where(~reach, 1, np.where(~within, 2, np.where(~free, 3, 0))), elbow


def test_statuses_equal_a_numpy_check_on_points_placed_by_hand():
    design = np.array([0.3, 0.2, 0, 0, 0, 0, 0])
    limits, radius = (-2.0, 0.0), 0.01
    # the elbow-up posture at (0.35, 0.2): a post of 2 cm on the middle of its upper arm
    _, elbow = np_status(design, np.array([[0.35, 0.2]]), limits, radius, ((9.0, 9.0), 0.01))
    disc = (tuple(0.5 * elbow[0]), 0.02)
    points = np.array([
        [0.6, 0.0],    # beyond r_max = 0.5: unreachable
        [0.05, 0.02],  # inside r_min = 0.1: unreachable
        [0.12, 0.0],   # reachable, but the elbow folds to -2.87 rad, past -2.0: joint limit
        [0.35, 0.2],   # reachable within the limit, the upper arm through the post: collision
        [0.0, -0.4],   # elbow-up posture well clear of the post: feasible
        [-0.3, 0.25], [0.2, -0.35], [0.4, 0.1],
    ])
    space = ArmSpace(lengths=(0.3, (0.1, 0.3)), limits=[None, limits], radius=radius,
                     scene=Scene((Disc(*disc),)), branch="up")
    prob = jm.Problem(jm.Points(points), space, kind="hybrid")
    s = sample_status(prob, design)
    expected, _ = np_status(design, points, limits, radius, disc)
    assert list(expected[:5]) == [1, 1, 2, 3, 0]
    np.testing.assert_array_equal(s["status"], expected)
    assert s["down"] is False
    np.testing.assert_allclose(s["joints"][3, 1], elbow[0], atol=1e-12)


def test_sample_status_refuses_what_it_cannot_read():
    with pytest.raises(ValueError, match="design"):
        sample_status(PROBLEM, np.zeros(3))
    with pytest.raises(ValueError, match="design"):
        sample_status(PROBLEM, np.array([0.3, 0.2, 0, 0, 0.5, 0, 0]))  # base_angle is fixed at 0
    with pytest.raises(TypeError, match="ArmSpace"):
        sample_status(jm.problems.paper("ellipse"), np.zeros(7))


def test_draw_returns_a_figure_and_writes_a_png(tmp_path):
    with jax.enable_x64(True):  # (the program of the first test above)
        design = np.asarray(terms_and_design(PROBLEM, np.array([0.2, -0.1, 0.3, 0.0]))[1])
    path = tmp_path / "cell.png"
    fig = show.draw(PROBLEM, design, path=path, n_poses=5)
    assert isinstance(fig, matplotlib.figure.Figure)
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and 300 <= img.shape[0] <= 2000 and 400 <= img.shape[1] <= 2000
    assert img[..., :3].std() > 0.05  # something is drawn
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    shares = np.bincount(sample_status(PROBLEM, design)["status"], minlength=4) / PROBLEM.n_points
    assert f"feasible: {shares[0]:.1%}" in labels and f"collision: {shares[3]:.1%}" in labels
    assert list(tmp_path.iterdir()) == [path]  # written atomically: no temporary file left


def test_draw_refuses_other_spaces_and_a_missing_design_it_cannot_find():
    with pytest.raises(TypeError, match="problem"):
        show.draw(jm.problems.paper("ellipse"))
    with pytest.raises(ValueError, match="design"):
        show.draw(PROBLEM)  # four design variables: no ground truth
