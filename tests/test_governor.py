"""The reference governor's projection: the closest holdable point, not a local optimum.

The holdable set's edge is curved in the base position, so a descent warm-started from the
current pose can stop on a part of the edge farther from the goal than the best one: the
free-pitch leg's goal 40 cm behind stopped 38 mm from the closest point of
``planar_leg.closest_point`` (the independent grid search on MuJoCo C quantities), the rail
leg's goal 40 cm forward-down 172 mm from it. The multi-start tracks find the better part.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mppi_jax.robots import planar_leg
from mppi_jax.robots.planar_leg.base import planar_base
from mppi_jax.robots.planar_leg.governor import GovernorParams, make_governor

#: (model, goal offset from the stance base [m]): goals where the warm-started descent alone
#: stops on a local optimum of the holdable set's edge.
FAR = [
    ("planar_leg_free", (-0.40, 0.0)),
    ("planar_leg", (0.40 * np.cos(np.radians(315)), 0.40 * np.sin(np.radians(315)))),
]
#: Within this of the closest holdable point [m]: the governor's set keeps the static CoM
#: ``com_margin`` inside the sole where the reference keeps the ZMP ``SUPPORT_MARGIN`` inside
#: it with the torque and friction limits; on every ring goal of the catalogue the two
#: optima are at most 4.3 mm apart.
NEAR = 5e-3
TICKS = 200


def _settle(robot, goal, multi: bool):
    """The governor's reference after TICKS ticks at the stance, and its states."""
    gov = make_governor(robot, planar_base(robot), 2)
    q = jnp.asarray(robot.q0)
    params = GovernorParams(com_margin=jnp.asarray(0.02), ref_speed=jnp.asarray(jnp.inf))
    s0 = gov.init(q)
    if not multi:
        # The warm-started track alone: every track at the stance's angles, and the goal
        # already theirs (no restart on the grid), so that all of them move as one.
        s0 = s0._replace(
            angles=jnp.broadcast_to(s0.angles[0], s0.angles.shape), goal=jnp.asarray(goal)
        )

    def tick(s, _):
        ref, s = gov.update(params, s, jnp.asarray(goal), q, 0.005, 0.05)
        return s, ref

    s, refs = jax.jit(lambda s: jax.lax.scan(tick, s, None, length=TICKS))(s0)
    return np.asarray(refs), s


@pytest.mark.parametrize("name,offset", FAR, ids=[f[0] for f in FAR])
def test_far_goal_projects_to_the_closest_holdable_point(robots, name, offset):
    robot = robots[name, "float32"]
    goal = np.asarray(planar_leg.stance(robot)) + np.asarray(offset)
    closest = planar_leg.closest_point(robot, goal)
    refs, state = _settle(robot, goal, multi=True)
    assert np.linalg.norm(refs[-1] - closest) < NEAR, (refs[-1], closest)
    # Settled, not alternating between two optima: the last quarter of the ticks is still.
    assert np.ptp(refs[-TICKS // 4 :], axis=0).max() < 1e-6
    np.testing.assert_allclose(np.asarray(state.goal), goal, atol=1e-6)
    # The warm-started descent alone stops on the local optimum (what the tracks fix).
    single, _ = _settle(robot, goal, multi=False)
    assert np.linalg.norm(single[-1] - closest) > 2e-2, (single[-1], closest)


def test_new_goal_restarts_the_tracks(robots):
    """After a far goal the tracks sit on its optima; a reachable goal is then followed."""
    robot = robots["planar_leg_free", "float32"]
    gov = make_governor(robot, planar_base(robot), 2)
    q = jnp.asarray(robot.q0)
    params = GovernorParams(com_margin=jnp.asarray(0.02), ref_speed=jnp.asarray(jnp.inf))
    upd = jax.jit(lambda s, g: gov.update(params, s, g, q, 0.005, 0.05))
    c = np.asarray(planar_leg.stance(robot))
    s = gov.init(q)
    assert np.all(np.isnan(np.asarray(s.goal)))  # the first goal restarts them
    for _ in range(60):
        ref, s = upd(s, jnp.asarray(c + [-0.4, 0.0]))
    near = c + [0.01, -0.02]
    for _ in range(60):
        ref, s = upd(s, jnp.asarray(near))
    np.testing.assert_allclose(np.asarray(ref), near, atol=1e-5)
    np.testing.assert_allclose(np.asarray(s.goal), near, atol=1e-6)
