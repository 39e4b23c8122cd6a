"""ATE and RPE (evo's definitions), alignment: hand-worked values, identities and evo's printed numbers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from movo.metrics import ErrorStatistics, align_trajectory, ate, rpe, rpe_pairs, umeyama_alignment
from movo.metrics._se3 import quaternion_to_matrix

from ._reference import estimate, gt, reference_values


def random_walk(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.zeros((n, 4, 4))
    poses[:, :3, :3] = quaternion_to_matrix(np.c_[0.05 * rng.normal(size=(n, 3)), np.ones(n)])
    poses[:, :3, 3] = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    poses[:, 3, 3] = 1
    return poses


def similarity(scale: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = quaternion_to_matrix(np.array([0.3, -0.2, 0.1, 0.9]))
    t[:3, 3] = [10.0, -4.0, 2.5]
    return t, scale


def apply_similarity(poses: np.ndarray, transform: np.ndarray, scale: float) -> np.ndarray:
    out = poses.copy()
    out[:, :3, 3] *= scale
    return transform @ out


def test_error_statistics_hand_values():
    s = ErrorStatistics.from_errors(np.array([3.0, 4.0, 0.0, 5.0]))
    assert s.n == 4 and s.sse == 50.0 and s.rmse == pytest.approx(np.sqrt(12.5)) and s.mean == 3.0
    assert s.median == 3.5 and s.min == 0.0 and s.max == 5.0
    assert s.std == pytest.approx(np.sqrt((0 + 1 + 9 + 4) / 4))


def test_convention_umeyama_recovers_a_known_similarity():
    x = np.random.default_rng(0).normal(size=(50, 3))
    transform, scale = similarity(2.5)
    y = scale * x @ transform[:3, :3].T + transform[:3, 3]
    r, t, s = umeyama_alignment(x, y, with_scale=True)
    np.testing.assert_allclose(r, transform[:3, :3], atol=1e-12)
    np.testing.assert_allclose(t, transform[:3, 3], atol=1e-12)
    assert s == pytest.approx(2.5, rel=1e-12)
    assert umeyama_alignment(x, y)[2] == 1.0


def test_convention_umeyama_reflection_fix_returns_a_rotation():
    x = np.random.default_rng(1).normal(size=(30, 3))
    y = x * np.array([1.0, 1.0, -1.0])  # a mirror image: the best orthogonal map is a reflection
    r, _, _ = umeyama_alignment(x, y)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_umeyama_rejects_degenerate_and_mismatched_points():
    with pytest.raises(ValueError, match="degenerate"):
        umeyama_alignment(np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="must both be"):
        umeyama_alignment(np.zeros((5, 3)), np.zeros((4, 3)))


@pytest.mark.parametrize(("align", "scale"), [("se3", 1.0), ("sim3", 0.37)])
def test_convention_ate_is_zero_after_the_matching_alignment(align, scale):
    g = random_walk(100)
    p = apply_similarity(g, *similarity(scale))
    result = ate(g, p, align=align)
    assert result.rmse < 1e-10
    assert result.rotation.max < 1e-6  # degrees
    assert result.scale == pytest.approx(1 / scale, rel=1e-12)
    assert ate(g, p, align="none").rmse > 1.0


def test_convention_origin_alignment_maps_first_pose_onto_ground_truth():
    g = random_walk(50)
    p = random_walk(50, seed=1)
    aligned, transform, scale = align_trajectory(g, p, "origin")
    np.testing.assert_allclose(aligned[0], g[0], atol=1e-12)
    assert scale == 1.0 and ate(g, p, "origin").translation_errors[0] < 1e-12


def test_convention_scale_alignment_only_scales_translations():
    g = random_walk(60)
    p = g.copy()
    p[:, :3, 3] *= 0.5
    aligned, transform, scale = align_trajectory(g, p, "scale")
    np.testing.assert_array_equal(transform, np.eye(4))
    assert scale == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_array_equal(aligned[:, :3, :3], p[:, :3, :3])
    assert ate(g, p, "scale").rmse < 1e-10


def test_ate_hand_value_without_alignment():
    g = np.eye(4)[None].repeat(3, 0)
    p = g.copy()
    p[:, 0, 3] = [0.0, 3.0, 4.0]
    result = ate(g, p)
    np.testing.assert_array_equal(result.translation_errors, [0, 3, 4])
    assert result.rmse == pytest.approx(np.sqrt(25 / 3))


def test_alignment_argument_errors():
    g = random_walk(10)
    with pytest.raises(ValueError, match="align must be one of"):
        ate(g, g, align="7dof")
    with pytest.raises(ValueError, match="matched pose by pose"):
        ate(g, g[:5])


def test_convention_rpe_pairs_by_frames():
    poses = random_walk(10)
    np.testing.assert_array_equal(rpe_pairs(poses, 3), [[0, 3], [3, 6], [6, 9]])
    np.testing.assert_array_equal(rpe_pairs(poses, 3, all_pairs=True)[:2], [[0, 3], [1, 4]])
    assert len(rpe_pairs(poses, 3, all_pairs=True)) == 7
    with pytest.raises(ValueError, match="positive integer"):
        rpe_pairs(poses, 1.5)


def test_convention_rpe_pairs_by_metres():
    poses = np.eye(4)[None].repeat(8, 0)
    poses[:, 2, 3] = [0, 1, 2.5, 3, 5, 5.5, 6, 9]
    # consecutive: a pair ends where the path since the last end reaches delta (>=): 0 -> 2 (2.5 m),
    # 2 -> 4 (2.5 m), 4 -> 7 (4 m)
    np.testing.assert_array_equal(rpe_pairs(poses, 2.5, "m"), [[0, 2], [2, 4], [4, 7]])
    # all pairs: for each i the frame whose path distance is nearest 2 m, kept within 10 % (0.2 m):
    # i=0 nearest is 2.5 m (off 0.5), i=1 -> 3 (2 m), i=2 nearest 2.5 or 3.5, i=3 -> 4 (2 m), i>=4 none
    np.testing.assert_array_equal(rpe_pairs(poses, 2.0, "m", all_pairs=True), [[1, 3], [3, 4]])
    # zero motion (equal distances): the first of the equal frames, as numpy's argmin
    poses[:, 2, 3] = [0, 1, 2, 2, 2, 3, 4, 5]
    np.testing.assert_array_equal(rpe_pairs(poses, 2.0, "m", all_pairs=True)[:2], [[0, 2], [1, 5]])


def test_convention_rpe_translation_and_rotation_hand_values():
    g = np.eye(4)[None].repeat(5, 0)
    g[:, 2, 3] = np.arange(5.0)
    p = g.copy()
    p[:, 2, 3] *= 1.1
    angle = np.deg2rad(0.5)
    for i in range(5):  # the estimate yaws 0.5 deg per frame
        a = i * angle
        p[i, :3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    result = rpe(g, p)
    np.testing.assert_allclose(result.rotation_errors, 0.5, rtol=1e-9)
    # E = inv(dG) dP with dG = (I, e_z) and dP = (R_y(a), R_y(-i a) 1.1 e_z): t_E = R_y(-i a) 1.1 e_z - e_z
    step = np.array([0.0, 0.0, 1.1])
    expected = [np.linalg.norm(np.array([[np.cos(i * angle), 0, -np.sin(i * angle)], [0, 1, 0],
                                         [np.sin(i * angle), 0, np.cos(i * angle)]]) @ step - [0, 0, 1])
                for i in range(4)]  # fmt: skip
    np.testing.assert_allclose(result.translation_errors, expected, rtol=1e-12)


def test_rpe_with_sim3_alignment_removes_scale():
    g = random_walk(40)
    p = apply_similarity(g, *similarity(3.0))
    assert rpe(g, p, align="sim3").translation.max < 1e-9
    assert rpe(g, p).translation.max > 0.1


# --- evo's printed numbers -------------------------------------------------------------------------

APE_CASES = {
    "ape_none": dict(align="none"),
    "ape_origin": dict(align="origin"),
    "ape_se3": dict(align="se3"),
    "ape_sim3": dict(align="sim3"),
    "ape_scaleonly": dict(align="scale"),
}
STATS = ("rmse", "mean", "median", "std", "max", "sse")


def assert_stats(stats: ErrorStatistics, ref: dict, rtol: float = 1e-9) -> None:
    assert stats.n == ref["n"]
    for name in STATS:
        assert getattr(stats, name) == pytest.approx(ref[name], rel=rtol), name
    # the minimum is 0 (first pose) or small: compare absolutely at the scale of the mean
    assert stats.min == pytest.approx(ref["min"], rel=1e-9, abs=1e-12 * ref["mean"])


@pytest.mark.parametrize("seq", ["09", "10"])
@pytest.mark.parametrize("case", sorted(APE_CASES))
def test_ate_matches_evo_ape(data_root, seq, case):
    ref = reference_values(data_root)["evo"][f"ex1_{seq}_{case}"]
    result = ate(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses, **APE_CASES[case])
    assert_stats(result.translation, ref)
    if "alignment_scale" in ref:
        assert result.scale == pytest.approx(ref["alignment_scale"], rel=1e-12)


@pytest.mark.parametrize("seq", ["09", "10"])
def test_ate_rotation_matches_evo_ape_angle_deg(data_root, seq):
    """evo's angle is SciPy's rotation-vector norm of the nearest rotation: reproduced to 1e-9."""
    ref = reference_values(data_root)["evo"][f"ex1_{seq}_ape_rot_deg_se3"]
    result = ate(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses, align="se3")
    assert_stats(result.rotation, ref)


RPE_CASES = {
    "rpe_t_1f": (dict(), "translation"),
    "rpe_r_1f": (dict(), "rotation"),
    "rpe_t_10m": (dict(delta=10, unit="m"), "translation"),
    "rpe_t_100m_all": (dict(delta=100, unit="m", all_pairs=True), "translation"),
    "rpe_r_100m_all": (dict(delta=100, unit="m", all_pairs=True), "rotation"),
    "rpe_t_1f_sim3": (dict(align="sim3"), "translation"),
}


@pytest.mark.parametrize("seq", ["09", "10"])
@pytest.mark.parametrize("case", sorted(RPE_CASES))
def test_rpe_matches_evo_rpe(data_root, seq, case):
    ref = reference_values(data_root)["evo"][f"ex1_{seq}_{case}"]
    kwargs, part = RPE_CASES[case]
    result = rpe(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses, **kwargs)
    # 1-frame translation errors reach 2e-3 m with 1e-15 rounding in 4x4 products: the minimum is
    # compared at 1e-12 of the mean (above); the other statistics to 1e-9 relative.
    assert_stats(getattr(result, part), ref)


def test_convention_rpe_rotation_is_not_the_arccos_of_raw_matrices(data_root):
    """evo's (and movo's) angle differs from the clamped arccos of the raw 7-digit matrices by ~2 %."""
    from movo.metrics._se3 import rigid_inverse, rotation_angle

    g, p = gt(data_root, "09").poses, estimate(data_root, "example_1", "09").poses
    result = rpe(g, p)
    delta_g = rigid_inverse(g[:-1]) @ g[1:]
    delta_p = rigid_inverse(p[:-1]) @ p[1:]
    e = rigid_inverse(delta_g) @ delta_p
    arccos = np.degrees(rotation_angle(e[:, :3, :3], "arccos"))
    relative = abs(np.mean(arccos) / result.rotation.mean - 1)
    assert 1e-3 < relative < 0.1


def evo_pairs_by_path(
    positions: np.ndarray, delta: float, tol: float, all_pairs: bool
) -> list[tuple[int, int]]:
    """A plain-loop transcription of evo's ``filter_pairs_by_path`` rule (the documented behaviour)."""
    steps = [float(np.linalg.norm(positions[k] - positions[k - 1])) for k in range(1, len(positions))]
    if all_pairs:
        distances = np.concatenate([[0.0], np.cumsum(steps)])
        pairs = []
        for i in range(len(distances) - 1):
            from_here = distances[i + 1 :] - distances[i]
            k = int(np.argmin(np.abs(from_here - delta)))
            if abs(from_here[k] - delta) <= tol:
                pairs.append((i, i + 1 + k))
        return pairs
    ids, travelled = [0], 0.0
    for k, step in enumerate(steps, start=1):
        travelled += step
        if travelled >= delta:
            ids.append(k)
            travelled = 0.0
    return list(zip(ids, ids[1:]))


@pytest.mark.parametrize("all_pairs", [False, True])
@pytest.mark.parametrize("delta", [0.7, 3.0, 25.0])
def test_rpe_pairs_by_metres_equal_a_loop_transcription_of_evo(all_pairs, delta):
    rng = np.random.default_rng(4)
    n = 400
    steps = rng.uniform(0, 0.5, n)
    steps[rng.uniform(size=n) < 0.2] = 0.0  # standstills: equal path distances
    poses = np.eye(4)[None].repeat(n, 0)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    poses[:, :3, 3] = np.cumsum(direction * steps[:, None], axis=0)
    got = rpe_pairs(poses, delta, "m", all_pairs=all_pairs)
    expected = evo_pairs_by_path(poses[:, :3, 3], delta, 0.1 * delta, all_pairs)
    assert [tuple(p) for p in got.tolist()] == expected


def test_torch_inputs_give_the_numpy_results():
    torch = pytest.importorskip("torch")
    g = random_walk(50)
    p = random_walk(50, seed=3)
    assert ate(torch.from_numpy(g), torch.from_numpy(p), "sim3").rmse == ate(g, p, "sim3").rmse
    assert rpe(torch.from_numpy(g), torch.from_numpy(p)).rotation.rmse == rpe(g, p).rotation.rmse


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    quaternion=st.tuples(*[st.floats(-1, 1)] * 3, st.floats(0.1, 1)),
    shift=st.tuples(*[st.floats(-100, 100)] * 3),
)
def test_property_aligned_errors_ignore_a_rigid_motion_of_either_trajectory(seed, quaternion, shift):
    g = random_walk(60, seed)
    p = random_walk(60, seed + 1)
    motion = np.eye(4)
    motion[:3, :3] = quaternion_to_matrix(np.array(quaternion))
    motion[:3, 3] = shift
    for align in ("se3", "sim3"):
        reference = ate(g, p, align).rmse
        assert ate(g, motion @ p, align).rmse == pytest.approx(reference, rel=1e-8, abs=1e-9)
    # RPE ignores any left motion of either trajectory, and ATE with origin alignment one of the estimate
    assert rpe(motion @ g, p).translation.rmse == pytest.approx(rpe(g, p).translation.rmse, rel=1e-8)
    assert ate(g, motion @ p, "origin").rmse == pytest.approx(ate(g, p, "origin").rmse, rel=1e-8, abs=1e-9)
