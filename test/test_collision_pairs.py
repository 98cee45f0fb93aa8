"""The automatic disabled-pair list, judged against the URDF's tree and PyBullet's distances.

For every bundled arm, every robot of ``test/descriptions`` and a robot made here to have every
kind of pair: adjacent links (skipping links without geometry) and links on one joint are
disabled; each pair disabled as 'always' is within the margin in nearly every fresh random
configuration, by PyBullet's account; each pair kept is farther apart than the margin
somewhere, by PyBullet's account too.
"""
from lxml import etree
import numpy as np
import pybullet as p
import pytest
from test_real_descriptions import ARMS
from test_real_descriptions import cache  # noqa: F401 (a fixture)
from test_real_descriptions import prefix  # noqa: F401 (a fixture)
from test_real_descriptions import simulation_of
from test_real_descriptions import urdf_of

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ParameterError
from trajectory_ik.core import RobotModel
from trajectory_ik.core.collision.model import CollisionModel
from trajectory_ik.core.collision.pairs import parse_link_pairs
from trajectory_ik.core.collision.pairs import random_configurations
from trajectory_ik.core.collision.pairs import SelfCollisionPairs
from trajectory_ik.sim import ArmSimulation

MARGIN = 0.02
# PyBullet's convex shapes carry a collision margin: its distances are shorter by up to this.
PYBULLET_MARGIN = 2.5e-3

# A robot with every kind of pair: 'sensor' is rigid with link_a, 'hub' has no geometry (so
# link_b is adjacent to link_a through it), and link_c's ball sits on link_a's top end whatever
# the joints do ('always').
KNOT = """<robot name="knot">
  <link name="base"><collision><origin xyz="0 0 0.05"/>
    <geometry><box size="0.3 0.3 0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link_a"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" velocity="1"/>
  </joint>
  <link name="link_a"><collision><origin xyz="0 0 0.15"/>
    <geometry><cylinder radius="0.05" length="0.3"/></geometry></collision></link>
  <joint name="mount" type="fixed"><parent link="link_a"/><child link="sensor"/>
    <origin xyz="0.08 0 0.12"/></joint>
  <link name="sensor"><collision><geometry><box size="0.04 0.04 0.04"/></geometry>
    </collision></link>
  <joint name="j2" type="revolute"><parent link="link_a"/><child link="hub"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-2.0" upper="2.0" velocity="1"/>
  </joint>
  <link name="hub"/>
  <joint name="j3" type="revolute"><parent link="hub"/><child link="link_b"/>
    <axis xyz="1 0 0"/><limit lower="-2.0" upper="2.0" velocity="1"/></joint>
  <link name="link_b"><collision><origin xyz="0 0 0.2"/>
    <geometry><cylinder radius="0.03" length="0.3"/></geometry></collision></link>
  <joint name="j4" type="revolute"><parent link="link_b"/><child link="link_c"/>
    <axis xyz="0 0 1"/><limit lower="-2.0" upper="2.0" velocity="1"/></joint>
  <link name="link_c"><collision><geometry><sphere radius="0.07"/></geometry></collision>
  </link>
</robot>
"""


def collision_parents(urdf_xml, with_geometry):
    """Each link with geometry and its nearest ancestor with geometry, from the URDF text."""
    root = etree.fromstring(urdf_xml.encode())
    parent = {j.find('child').get('link'): j.find('parent').get('link')
              for j in root.findall('joint')}
    out = set()
    for link in with_geometry:
        up = parent.get(link)
        while up is not None and up not in with_geometry:
            up = parent.get(up)
        if up is not None:
            out.add(frozenset((link, up)))
    return out


def pybullet_distance(sim, a, b):
    """The smallest PyBullet distance between links ``a`` and ``b`` of the arm."""
    index = {name: k - 1 for k, name in enumerate(sim.link_names)}
    points = p.getClosestPoints(sim.body, sim.body, 2.0, index[a], index[b],
                                physicsClientId=sim.client)
    return min(point[8] for point in points) if points else 2.0


def check(model, sim, urdf_xml, urdf_directory=None):
    """Judge the disabled-pair list of ``model`` against the tree and PyBullet (``sim``)."""
    collision = CollisionModel(model, urdf_directory=urdf_directory)
    pairs = SelfCollisionPairs(collision, samples=400)
    disabled = pairs.disabled(MARGIN)
    joint = {b.link: b.joint for b in collision.bodies}
    for pair in collision_parents(urdf_xml, set(pairs.links)):
        a, b = sorted(pair, key=pairs.links.index)
        assert disabled.get((a, b)) in ('adjacent', 'rigid'), (a, b)
    for (a, b), reason in disabled.items():
        assert (reason == 'rigid') == (joint[a] == joint[b]), (a, b, reason)
    fresh = random_configurations(model, 60, seed=99)
    always = [pair for pair, reason in disabled.items() if reason == 'always']
    if always:
        close = np.zeros(len(always))
        for q in fresh:
            sim.reset(q)
            close += [pybullet_distance(sim, a, b) <= MARGIN for a, b in always]
        assert np.all(close >= 0.85 * len(fresh)), dict(zip(always, close))
    kept = [s for pair, s in pairs.samples.items() if pair not in disabled]
    for sample in kept:
        sim.reset(sample.farthest)
        assert sample.farthest_distance > MARGIN
        assert pybullet_distance(sim, *sample.links) > MARGIN - PYBULLET_MARGIN, sample.links
    assert pairs.pairs(MARGIN) == {s.links for s in kept}
    return pairs, disabled


@pytest.mark.parametrize('arm', ['arm7', 'planar2', 'planar3'])
def test_bundled_arms(arm):
    model = RobotModel.from_file(bundled.urdf_path(arm))
    with ArmSimulation(model) as sim:
        pairs, disabled = check(model, sim, model.urdf_xml)
    assert 'adjacent' in disabled.values()
    if arm == 'arm7':   # the wrist can fold onto itself: checked
        assert ('link_5', 'link_7') in pairs.pairs(MARGIN)


@pytest.mark.parametrize('arm', sorted(ARMS))
def test_description_packages(prefix, cache, arm):  # noqa: F811 (fixtures)
    xml, directory = urdf_of(prefix, arm)
    model = RobotModel(xml)
    sim = simulation_of(prefix, cache, arm, model)
    try:
        check(model, sim, xml, directory)
    finally:
        sim.close()


def test_every_kind_of_pair():
    model = RobotModel(KNOT)
    with ArmSimulation(model) as sim:
        pairs, disabled = check(model, sim, KNOT)
    assert disabled[('link_a', 'sensor')] == 'rigid'
    assert disabled[('link_a', 'link_b')] == 'adjacent'   # through the geometry-less hub
    assert disabled[('link_a', 'link_c')] == 'always'
    assert ('base', 'link_b') in pairs.pairs(MARGIN)
    assert ('link_a', 'link_c') not in pairs.pairs(MARGIN)


def test_pairs_can_be_added_and_removed_by_link_name():
    model = RobotModel(KNOT)
    pairs = SelfCollisionPairs(CollisionModel(model), samples=100)
    default = pairs.pairs(MARGIN)
    fewer = pairs.pairs(MARGIN, disable=parse_link_pairs(['base link_b'], 'disabled'))
    assert fewer == default - {('base', 'link_b')}
    more = pairs.pairs(MARGIN, enable=[('link_c', 'link_a')])
    assert more == default | {('link_a', 'link_c')}
    with pytest.raises(ParameterError, match="'elbow' is not a link with collision geometry"):
        pairs.pairs(MARGIN, disable=[('base', 'elbow')])
    with pytest.raises(ParameterError, match='two link names'):
        parse_link_pairs(['base'], 'disabled_pairs')
    with pytest.raises(ParameterError, match='checked against itself'):
        pairs.pairs(MARGIN, enable=[('base', 'base')])


def test_a_larger_margin_disables_more_without_sampling_again():
    model = RobotModel.from_file(bundled.urdf_path('arm7'))
    pairs = SelfCollisionPairs(CollisionModel(model), samples=200)
    small, large = pairs.disabled(MARGIN), pairs.disabled(0.1)
    assert set(small) < set(large)
    for pair in set(large) - set(small):
        assert MARGIN < pairs.samples[pair].always_within <= 0.1
