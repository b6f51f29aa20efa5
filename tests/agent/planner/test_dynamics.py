import numpy as np
import pytest

from agent.planner import Limits, clip_speed, rollout


def test_speed_is_clipped_to_the_limits():
    lim = Limits(dt_s=0.1, speed_min_mps=0.2, speed_max_mps=1.0)
    a = np.array([[3.0, 4.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.0], [0.3, 0.4, 0.0]])
    out = clip_speed(a, lim)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), [1.0, 0.2, 0.0, 0.5])
    np.testing.assert_allclose(out[0], [0.6, 0.8, 0.0])  # direction kept


def test_single_integrator_rollout():
    lim = Limits(dt_s=0.5, speed_max_mps=2.0)
    p = rollout(np.array([1.0, 0.0, 0.0]), np.array([[1.0, 0, 0], [0, 4.0, 0]]), lim)
    np.testing.assert_allclose(p, [[1.5, 0, 0], [1.5, 1.0, 0]])


@pytest.mark.parametrize(
    "kw", [{"dt_s": 0}, {"speed_min_mps": -1}, {"speed_min_mps": 2, "speed_max_mps": 1}]
)
def test_bad_limits_are_refused(kw):
    with pytest.raises(ValueError, match="Limits"):
        Limits(**kw)
