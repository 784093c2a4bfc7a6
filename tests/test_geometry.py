"""The L-insertion geometry: tight fit, a straight line jams, the scripted x-z-theta path seats."""

import numpy as np
import pytest
from hybrid_assembly.envs.l_insertion import scene

from hybrid_assembly import envs
from hybrid_assembly.sim import scripted


def test_clearance_as_built_is_at_most_1mm(env):
    m = env.mj_model
    # Measure the gaps off the compiled model, not the config: box faces from geom pos/size.
    def face(name, axis, side):
        g = m.geom(name)
        return g.pos[axis] + side * g.size[axis]

    leg, foot = m.geom("part_leg"), m.geom("part_foot")
    # Part geoms live in the part body; in the seated pose the part frame is the task frame,
    # and the part body's frame is the part frame, so local coordinates compare directly.
    gaps_x = (leg.pos[0] - leg.size[0]) - face("fix_ridge", 0, +1), face("fix_end", 0, -1) - (foot.pos[0] + foot.size[0])
    gap_z = face("fix_lip", 2, -1) - (foot.pos[2] + foot.size[2])
    gaps_y = face("fix_side_pos", 1, -1) - (foot.pos[1] + foot.size[1]), (foot.pos[1] - foot.size[1]) - face("fix_side_neg", 1, +1)
    for total in (sum(gaps_x), gap_z, sum(gaps_y)):
        assert 0.0 < total <= 0.001 + 1e-9
    assert sum(scene.seated_clearances(env.config.scene).values()) == pytest.approx(sum(gaps_x) + gap_z + sum(gaps_y))


def test_clearance_is_a_parameter():
    e = envs.load("l_insertion", config_overrides={"clearance": 0.0006})
    gaps = scene.seated_clearances(e.config.scene)
    assert gaps["z_foot_to_lip"] == pytest.approx(0.0006)
    assert gaps["x_ridge_to_leg"] + gaps["x_foot_to_end_wall"] == pytest.approx(0.0006)
    with pytest.raises(ValueError, match="clearance"):
        scene.SceneConfig(clearance=-0.001)


def test_straight_line_goes_through_the_fixture_but_the_path_does_not(env):
    start = np.asarray(env.config.start_pose)
    assert scripted.kinematic_min_distance(env, scripted.waypoints(start, "straight")) < -0.002
    assert scripted.kinematic_min_distance(env, scripted.waypoints(start, "insertion")) >= -1e-6  # touching the floor at the end


def test_upright_descent_hits_the_lip(env):
    """The path must couple theta: lowering L upright from above the seat collides."""
    above = np.array([0.0, 0.0, 0.03, 0.0, 0.0, 0.0])
    assert scripted.kinematic_min_distance(env, np.stack([above, np.zeros(6)])) < -0.002


def test_scripted_path_seats_and_straight_line_fails(scripted_runs):
    ins, straight = scripted_runs["insertion"], scripted_runs["straight"]
    assert ins.succeeded and not ins.force_violation.any()
    end = ins.episode_end
    assert np.linalg.norm(ins.pose[end, :3]) < 0.001
    assert ins.peak_force[: end + 1].max() < 30.0
    # The straight line scrapes over the lip and ends short of the seat, pressing on the
    # fixture (about 13 N: the 1 mm lead cap keeps it below the fail-safe's 30 N).
    end = straight.episode_end
    assert not straight.succeeded and not straight.force_violation.any()
    assert np.linalg.norm(straight.pose[end, :3]) > 0.001 or np.linalg.norm(straight.pose[end, 3:]) > 0.02
    assert straight.peak_force[: end + 1].max() > 5.0
