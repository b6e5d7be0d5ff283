"""Grid world (Fig 4), areas and distance, reward (Eq 18), action set."""

import math

import numpy as np
import pytest

from vsrl.control import ActionSet, Area, Grid, RewardConfig, distance, reward


def test_paper_grid_is_32_by_24_at_640x480():
    g = Grid(640, 480, 20)
    assert (g.ncols, g.nrows) == (32, 24)
    assert g.cell_of(0.0, 0.0) == (0, 0)
    assert g.cell_of(19.99, 20.0) == (0, 1)
    assert g.cell_of(639.4, 479.4) == (31, 23)


def test_cells_are_clipped_to_the_grid():
    g = Grid(640, 480, 20)
    assert g.cell_of(-50.0, 1000.0) == (0, 23)
    assert g.cell_of(700.0, -0.5) == (31, 0)
    with pytest.raises(ValueError):
        g.cell_of(math.nan, 3.0)


def test_low_resolution_grid_has_full_cells_only():
    g = Grid(177, 144, 8)  # Section 7: 22 x 18 cells, the 177th pixel column joins the last one
    assert g.shape == (22, 18)
    assert g.cell_of(167.9, 135.9) == (20, 16)
    assert g.cell_of(168.0, 136.0) == (21, 17)
    assert g.cell_of(176.0, 143.0) == (21, 17)  # past the last full cell: the border cell
    assert g.cell_of(176.99, 143.99) == (21, 17)
    assert g.scaled((21, 17)) == (1.0, 1.0)
    # an area on the border column reaches the image edge, as its cell does
    assert Area((21, 17), (3, 3)).pixel_rect(g) == (160.0, 128.0, 177.0, 144.0)
    assert Area((10, 8), (3, 3)).pixel_rect(g) == (72.0, 56.0, 96.0, 80.0)
    assert Area((31, 23), (3, 3)).pixel_rect(Grid(640, 480, 20)) == (600.0, 440.0, 640.0, 480.0)
    assert Grid(641, 481, 20).shape == (32, 24)
    with pytest.raises(ValueError, match="fewer than 2 cells"):
        Grid(39, 100, 20)  # 1.95 cells across: one full cell


def test_area_bounds_distance_and_pixels():
    a = Area((16, 12), (5, 3))
    assert a.bounds == (14, 11, 18, 13)
    assert distance((16, 12), a) == 0 and distance((14, 11), a) == 0 and distance((18, 13), a) == 0
    assert distance((13, 12), a) == 1
    assert distance((10, 12), a) == 4
    assert distance((20, 9), a) == 2 + 2  # L1 from the corner cell (18, 11)
    assert Area((16, 12), (4, 4)).bounds == (15, 11, 18, 14)  # even size: extra cell right/down
    assert a.pixel_rect(Grid(640, 480)) == (280.0, 220.0, 380.0, 280.0)
    assert Area((0, 0), (5, 5)).pixel_rect(Grid(640, 480)) == (0.0, 0.0, 60.0, 60.0)


def test_area_around_a_desired_pixel():
    assert Area.around(Grid(640, 480), (325.0, 241.0), (3, 3)).center == (16, 12)


@pytest.mark.parametrize("bad", [dict(size_cells=(0, 3)), dict(size_cells=(3,)), dict(center=(1.5, 2))])
def test_area_validation_names_the_field(bad):
    kwargs = dict(center=(3, 3), size_cells=(3, 3)) | bad
    with pytest.raises(ValueError):
        Area(**kwargs)


def test_reward_four_cases():
    a = Area((10, 10), (3, 3))  # cols/rows 9..11
    assert reward((5, 10), (8, 10), a) == 30.0           # closer: 4 -> 1
    assert reward((8, 10), (9, 10), a) == 100.0          # into the area
    assert reward((10, 10), (10, 11), a) == 100.0        # staying inside still pays +100
    assert reward((8, 10), (7, 10), a) == -30.0          # farther: 1 -> 2
    assert reward((8, 9), (8, 10), a) == 0.0             # same distance (moved along the area)
    assert reward((8, 9), (8, 9), a) == 0.0              # no move


def test_reward_values_are_configurable():
    cfg = RewardConfig(inside=1.0, closer=0.5, farther=-0.5, same=-0.1)
    a = Area((10, 10), (1, 1))
    assert reward((7, 10), (10, 10), a, cfg) == 1.0
    assert reward((7, 10), (8, 10), a, cfg) == 0.5
    assert reward((7, 10), (6, 10), a, cfg) == -0.5
    assert reward((7, 9), (7, 11), a, cfg) == -0.1  # distance 4 before and after
    with pytest.raises(ValueError, match="closer"):
        RewardConfig(closer=math.inf)


def test_action_twists_and_scaling():
    acts = ActionSet("angular", math.radians(1.0))
    w = math.radians(1.0)
    expected = [[0, 0, 0, w, 0, 0], [0, 0, 0, -w, 0, 0], [0, 0, 0, 0, w, 0], [0, 0, 0, 0, -w, 0]]
    np.testing.assert_allclose([acts.twist(i) for i in range(4)], expected)
    assert [acts.scaled(i) for i in range(4)] == [0.0, 1 / 3, 2 / 3, 1.0]
    lin = ActionSet("linear", (0.015, 0.01))
    np.testing.assert_allclose(lin.twist(1), [-0.015, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(lin.twist(2), [0, 0.01, 0, 0, 0, 0])
    assert lin.label(3) == "-vy"
    with pytest.raises(ValueError, match="magnitude"):
        ActionSet("linear", -0.01)
    with pytest.raises(ValueError, match="kind"):
        ActionSet("spin", 0.01)
    with pytest.raises(ValueError):
        acts.twist(4)
