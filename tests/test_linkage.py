"""The type-only drawing of a linkage, checked against the topology data and the simulator."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

import engine
from engine.linkage import SLIDER_POINT, LinkageGeometry, linkage_geometry, linkage_points


def _bsi():
    return json.loads(resources.files("engine").joinpath("data/topologies_bsi.json").read_text())


def test_rrrr_is_crank_rocker_and_coupler_triangle():
    geo = linkage_geometry("RRRR")
    assert geo == LinkageGeometry(ground=(0, 2), links=((0, 1), (2, 3), (1, 3, 4)), coupler=4,
                                  sliders=())
    assert geo.ternary == ((1, 3, 4),) and geo.n_points == 5


@pytest.mark.parametrize("mech_type", engine.TYPES)
def test_geometry_matches_the_incidence_matrix(mech_type):
    """Read B and c straight from the JSON (not through engine.topologies)."""
    entry = _bsi()[mech_type]
    B = np.array(entry["B"])
    geo = linkage_geometry(mech_type)
    n_given = 5 if entry["S"] else B.shape[1]
    n_points = n_given + (1 if entry["S"] else 0)
    assert geo.n_points == n_points
    assert geo.ground == tuple(int(j) for j in np.flatnonzero(B[0]))
    assert geo.coupler == int(np.flatnonzero(entry["c"])[0])
    assert len(geo.links) == B.shape[0] - 1  # one link per moving row: bar count - 1
    for link, row in zip(geo.links, B[1:]):
        assert len(link) in (2, 3)
        assert set(link) <= set(int(j) for j in np.flatnonzero(row))
    drawn = {j for link in geo.links for j in link}
    assert drawn == set(range(n_points))  # every point belongs to a link
    if entry["S"]:
        slider, a, b = geo.sliders[0]
        assert (a, slider, b) == tuple(entry["S"][0]) and slider == SLIDER_POINT
    else:
        assert geo.sliders == () and geo.links == tuple(
            tuple(int(j) for j in np.flatnonzero(row)) for row in B[1:])


def test_unknown_type_raises_key_error():
    with pytest.raises(KeyError, match="unknown mechanism type"):
        linkage_geometry("RRRRR")


def _reference_mechanism(ref, mech_type):
    i = int(np.flatnonzero((ref["type"] == mech_type) & ref["closed"])[0])
    return ref["joints"][i, :5]


@pytest.mark.parametrize("mech_type", ["RRRP", "RRPR"])
def test_slider_point_stays_on_its_slot_and_rigid_with_the_coupler(ref, mech_type):
    joints = _reference_mechanism(ref, mech_type)
    motion = engine.simulate(mech_type, joints)
    points = linkage_points(mech_type, joints, motion.poses)
    assert points.shape == (motion.n_valid, 6, 2)
    np.testing.assert_array_equal(points[:, :5], motion.poses)
    np.testing.assert_allclose(linkage_points(mech_type, joints)[5], 0.5 * (joints[2] + joints[3]))
    slider, a, b = linkage_geometry(mech_type).sliders[0]
    line = points[:, b] - points[:, a]
    offset = points[:, slider] - points[:, a]
    cross = line[:, 0] * offset[:, 1] - line[:, 1] * offset[:, 0]
    size = engine.Mechanism(mech_type, joints).size()
    assert np.max(np.abs(cross) / np.hypot(*line.T)) < 1e-9 * size  # on the line a-b
    frac = np.einsum("ij,ij->i", offset, line) / np.einsum("ij,ij->i", line, line)
    assert np.all((frac > 0.0) & (frac < 1.0))  # within the slot drawn from a to b
    for j in (1, 4):  # rigid with the coupler
        dist = np.hypot(*(points[:, slider] - points[:, j]).T)
        np.testing.assert_allclose(dist, dist[0], rtol=1e-9)


def test_revolute_points_are_the_poses(ref):
    joints = _reference_mechanism(ref, "RRRR")
    motion = engine.simulate("RRRR", joints)
    np.testing.assert_array_equal(linkage_points("RRRR", joints, motion.poses), motion.poses)
