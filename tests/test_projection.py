"""The Fréchet projection of visited states onto the motion primitives (the paper's section 5.1)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_eil.envs.primitives import build_library
from sb3_eil.envs.projection import hold_distances, nearest_primitive, project_to_primitive

LIBRARY = build_library()


def paths_from(pose: tuple[float, float, float]) -> np.ndarray:
    """Every primitive's predicted positions from ``pose``, the start included: ``(64, 16, 2)``."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world = LIBRARY.states[..., :2] @ np.array([[c, s], [-s, c]]) + pose[:2]
    return np.concatenate([np.broadcast_to(pose[:2], (len(world), 1, 2)), world], axis=1)


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (3.0, -1.0, 2.0), (-2.5, 4.0, -2.8)])
def test_a_primitive_plus_noise_projects_to_that_primitive(pose):
    rng = np.random.default_rng(0)
    paths = paths_from(pose)
    # 2 cm of noise per position; the nearest two primitives are 24 cm apart (Fréchet)
    chosen = [project_to_primitive(paths[a] + rng.normal(0.0, 0.02, paths[a].shape), paths) for a in range(64)]
    assert chosen == list(range(64))


def test_a_short_segment_is_compared_over_its_own_steps():
    rng = np.random.default_rng(1)
    paths = paths_from((1.0, 2.0, 0.5))
    for a in rng.choice(64, size=8, replace=False):
        visited = paths[a, :4] + rng.normal(0.0, 0.005, (4, 2))
        chosen = project_to_primitive(visited, paths[:, :4])
        # within the first segment (switch_step = 5) primitives differ only by their first steering
        assert LIBRARY.controls[chosen, 0] == LIBRARY.controls[a, 0]


def test_a_tie_goes_to_the_tie_break_then_the_lowest_index():
    paths = paths_from((0.0, 0.0, 0.0))
    straight = int(np.flatnonzero(np.all(LIBRARY.controls == 0.0, axis=1))[0])
    visited = paths[straight, :3]  # two steps: the primitives steering 0 first are equally near
    tied = np.flatnonzero(LIBRARY.controls[:, 0] == 0.0)
    assert len(tied) > 1 and project_to_primitive(visited, paths[:, :3]) == tied[0] != straight
    assert project_to_primitive(visited, paths[:, :3], hold_distances(LIBRARY.controls, 0.0)) == straight
    with pytest.raises(ValueError, match=r"tie_break has shape \(3,\)"):
        project_to_primitive(visited, paths[:, :3], np.zeros(3))


def test_the_distance_is_frechets_not_the_endpoints():
    # the end point is nearest to primitive 1's, but the whole curve is nearest to primitive 0's
    primitives = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], [[0.0, 0.0], [1.0, 1.0], [2.0, 0.3]]])
    visited = np.array([[0.0, 0.0], [1.0, 0.1], [2.0, 0.25]])
    assert project_to_primitive(visited, primitives) == 0


def test_bad_shapes_and_values_are_refused_by_name():
    paths = paths_from((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"states has shape \(1, 2\)"):
        project_to_primitive(np.zeros((1, 2)), paths)
    with pytest.raises(ValueError, match=r"primitive_states has shape \(16, 2\)"):
        project_to_primitive(paths[0], paths[0])
    with pytest.raises(ValueError, match="finite"):
        project_to_primitive(np.full((3, 2), np.nan), paths)


def test_nearest_primitive_holds_the_steering():
    controls = LIBRARY.controls
    straight = int(np.flatnonzero(np.all(controls == 0.0, axis=1))[0])
    assert nearest_primitive(controls, 0.0) == straight
    assert nearest_primitive(controls, 0.34) == 63 and nearest_primitive(controls, -1.0) == 0
    assert np.all(controls[nearest_primitive(controls, 0.17)] == pytest.approx(0.17, abs=0.05))
