"""Line of sight on the cylinder, from hand-placed robots."""

import math

import pytest
import torch

from sacrifice_env import geometry

R, H_SENSOR = 0.15, 0.03  # cylinder radius, sensor height (m)
# the widest angle between two robots at the same height that still see each other
HALF_ANGLE = math.acos(R / (R + H_SENSOR))


def sight(theta, z, sensing_range=1.0, body_radius=0.01):
    pos = geometry.sensor_positions(
        torch.tensor([theta], dtype=torch.float64), torch.tensor([z], dtype=torch.float64),
        R, H_SENSOR,
    )
    return geometry.line_of_sight(pos, R, sensing_range, body_radius)[0]


def test_same_side_visible_opposite_side_hidden():
    vis = sight([0.0, 0.3, math.pi], [0.1, 0.2, 0.1])
    assert vis[0, 1] and vis[1, 0]
    assert not vis[0, 2] and not vis[1, 2]


def test_the_cylinder_hides_exactly_beyond_the_tangent_angle():
    # at the same height the segment's closest approach to the axis is (R + h) cos(dtheta / 2)
    just_in = 2 * HALF_ANGLE * 0.999
    just_out = 2 * HALF_ANGLE * 1.001
    assert sight([0.0, just_in], [0.2, 0.2])[0, 1]
    assert not sight([0.0, just_out], [0.2, 0.2])[0, 1]


def test_a_robot_between_two_others_hides_them_from_each_other():
    # the paper's formation: three robots 5 mm apart along the axis
    vis = sight([0.0, 0.0, 0.0], [0.100, 0.105, 0.110])
    assert not vis[0, 2] and not vis[2, 0]  # the middle robot blocks the edges
    assert vis[0, 1] and vis[1, 2]  # it sees both; a robot behind another hides nothing


def test_an_occluder_off_the_segment_does_not_block():
    # robot 1 sits 2 cm to the side of the segment between 0 and 2 (body radius 1 cm)
    dtheta = 0.02 / (R + H_SENSOR)
    vis = sight([0.0, dtheta, 0.0], [0.1, 0.2, 0.3])
    assert vis[0, 2]
    assert not sight([0.0, 0.0, 0.0], [0.1, 0.2, 0.3])[0, 2]


def test_no_bodies_means_no_occlusion():
    vis = sight([0.0, 0.0, 0.0], [0.100, 0.105, 0.110], body_radius=0.0)
    assert vis[0, 2]


def test_range_cut_off():
    assert sight([0.0, 0.0], [0.0, 0.30], sensing_range=0.301)[0, 1]
    assert not sight([0.0, 0.0], [0.0, 0.30], sensing_range=0.299)[0, 1]


@pytest.mark.parametrize("seed", range(3))
def test_symmetric_and_blind_to_itself(seed):
    g = torch.Generator().manual_seed(seed)
    theta = torch.rand((4, 12), generator=g, dtype=torch.float64) * 2 * math.pi
    z = torch.rand((4, 12), generator=g, dtype=torch.float64) * 0.6
    pos = geometry.sensor_positions(theta, z, R, H_SENSOR)
    vis = geometry.line_of_sight(pos, R, 0.4, 0.01)
    assert torch.equal(vis, vis.transpose(1, 2))
    assert not vis.diagonal(dim1=1, dim2=2).any()
    # a common rotation about the axis and shift along it changes nothing
    moved = geometry.sensor_positions(theta + 1.234, z + 0.05, R, H_SENSOR)
    assert torch.equal(geometry.line_of_sight(moved, R, 0.4, 0.01), vis)
