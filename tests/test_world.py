import math

import pytest
import torch

from torchslam.world import check_travel_range, sample_landmarks, sample_poses, sample_waypoints


def test_landmarks_and_poses_in_bounds_and_seeded():
    g = torch.Generator().manual_seed(3)
    lm = sample_landmarks(50, 7, 35.0, generator=g)
    assert lm.shape == (50, 7, 2) and lm.dtype == torch.float64
    assert (lm >= 0).all() and (lm <= 35.0).all()
    again = sample_landmarks(50, 7, 35.0, generator=torch.Generator().manual_seed(3))
    assert torch.equal(lm, again)
    poses = sample_poses(1000, 35.0, margin=5.0, generator=g)
    assert (poses[:, :2] >= 5).all() and (poses[:, :2] <= 30).all()
    assert (poses[:, 2] >= -math.pi).all() and (poses[:, 2] < math.pi).all()
    # headings cover the circle
    assert poses[:, 2].std() > 1.5


def test_waypoints_distance_range_world_and_area_uniformity():
    g = torch.Generator().manual_seed(0)
    start = torch.full((4000, 2), 17.5, dtype=torch.float64)
    wps = sample_waypoints(start, 3, 7.0, 12.0, 35.0, generator=g)
    assert wps.shape == (4000, 3, 2)
    prev = torch.cat((start[:, None], wps[:, :-1]), 1)
    dist = (wps - prev).norm(dim=-1)
    assert (dist >= 7.0 - 1e-9).all() and (dist <= 12.0 + 1e-9).all()
    assert (wps >= 0).all() and (wps <= 35.0).all()
    # uniform by area: half of the annulus area lies inside r_half (first leg is never clipped by walls)
    r_half = math.sqrt((7.0**2 + 12.0**2) / 2)
    frac = (dist[:, 0] < r_half).double().mean().item()
    assert abs(frac - 0.5) < 4 * math.sqrt(0.25 / 4000)


def test_waypoints_near_corner_stay_inside():
    g = torch.Generator().manual_seed(1)
    start = torch.zeros(500, 2, dtype=torch.float64)
    wps = sample_waypoints(start, 5, 7.0, 20.0, 35.0, generator=g)
    assert (wps >= 0).all() and (wps <= 35.0).all()


@pytest.mark.parametrize(
    "args, field",
    [
        ((30.0, 40.0, 35.0), "min_dist"),
        ((7.0, 5.0, 35.0), "max_dist"),
        ((float("nan"), 5.0, 35.0), "min_dist"),
    ],
)
def test_travel_range_that_cannot_fit_is_refused(args, field):
    with pytest.raises(ValueError, match=field):
        check_travel_range(*args)
