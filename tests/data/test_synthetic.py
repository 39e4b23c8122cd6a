"""Tests of the synthetic scene generator: geometry, consistency of images/flow/depth/poses, options, I/O."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from movo.data.synthetic.dataset import KITTI_PAPER_INTRINSICS, SyntheticDataset
from movo.data.synthetic.exact_flow import pair_flow
from movo.data.synthetic.kitti_writer import write_kitti
from movo.data.synthetic.render import TextureBank, ray_grid, render_frame
from movo.data.synthetic.scene import Scene
from movo.geometry import pose_to_vector, warp_by_flow

SIZE = (48, 160)


@pytest.fixture(scope="module", params=["indoor", "handheld", "outdoor"])
def dataset(request) -> SyntheticDataset:
    return SyntheticDataset(request.param, num_sequences=2, sequence_length=40, image_size=SIZE, seed=3)


def _moving_pairs(ds: SyntheticDataset, count: int = 4, min_flow: float = 1.0) -> list[dict]:
    """Samples whose median flow on valid pixels exceeds ``min_flow`` pixels (a robot may stand still)."""
    samples = []
    for index in range(0, len(ds), 3):
        sample = ds[index]
        valid = sample["valid"][0]
        if valid.float().mean() > 0.3 and sample["flow"].norm(dim=0)[valid].median() > min_flow:
            samples.append(sample)
        if len(samples) == count:
            break
    assert samples, "no pair with motion"
    return samples


def _photometric_error(sample: dict, flow: torch.Tensor) -> float:
    warped = warp_by_flow(sample["image_next"][None], flow[None])[0]
    return float((warped - sample["image"]).abs().mean(0)[sample["valid"][0]].mean())


# -- consistency of flow, images, depth and poses ---------------------------------------------------------
def test_convention_flow_warps_next_frame_onto_frame(dataset):
    # warping frame t+1 by the flow reproduces frame t on valid pixels; zero or negated flow does not
    for sample in _moving_pairs(dataset):
        exact = _photometric_error(sample, sample["flow"])
        zero = _photometric_error(sample, torch.zeros_like(sample["flow"]))
        negated = _photometric_error(sample, -sample["flow"])
        assert exact < 0.025, exact
        assert zero > 2.5 * exact, (exact, zero)
        assert negated > 2.5 * exact, (exact, negated)


def test_convention_flow_is_unproject_transform_project(dataset):
    # an independent float64 transcription of docs/conventions.md: P_t = d K^-1 p, P_t+1 = R^T (P_t - t), p' =
    # K P_t+1
    for sample in _moving_pairs(dataset, count=2):
        K = sample["camera_matrix"].double()
        T = sample["T_rel"].double()
        d = sample["depth"][0].double()
        height, width = d.shape
        v, u = torch.meshgrid(torch.arange(height).double(), torch.arange(width).double(), indexing="ij")
        rays = torch.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], torch.ones_like(u)])
        moved = torch.einsum("ji,jhw->ihw", T[:3, :3], rays * d - T[:3, 3].view(3, 1, 1))
        target_u = K[0, 0] * moved[0] / moved[2] + K[0, 2]
        target_v = K[1, 1] * moved[1] / moved[2] + K[1, 2]
        valid = sample["valid"][0]
        flow = sample["flow"].double()
        assert torch.allclose((u + flow[0])[valid], target_u[valid], atol=2e-3)
        assert torch.allclose((v + flow[1])[valid], target_v[valid], atol=2e-3)


def _world(K, T_w_c, u, v, depth):
    points = torch.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth])
    return torch.einsum("ij,jn->in", T_w_c[:3, :3], points) + T_w_c[:3, 3:]


def test_convention_depth_and_trajectory_agree(dataset):
    # the world point of a valid pixel seen from frame t equals the one seen from frame t+1 at p + flow,
    # unprojected with the next depth and the next pose of the trajectory
    sequence = dataset.sequences[0]
    poses = torch.from_numpy(dataset.trajectory(sequence))
    for sample in _moving_pairs(dataset, count=2):
        frame = sample["frame"]
        K = sample["camera_matrix"].double()
        valid = sample["valid"][0]
        height, width = valid.shape
        v, u = torch.meshgrid(torch.arange(height).double(), torch.arange(width).double(), indexing="ij")

        first = _world(K, poses[frame], u[valid], v[valid], sample["depth"][0].double()[valid])
        tu, tv = u[valid] + sample["flow"][0].double()[valid], v[valid] + sample["flow"][1].double()[valid]
        # the next depth at the target, interpolated as inverse depth (exact on a plane)
        grid = torch.stack([tu / (width - 1) * 2 - 1, tv / (height - 1) * 2 - 1], -1).float()
        inverse = torch.where(sample["depth_next"] > 0, 1 / sample["depth_next"].clamp(min=1e-6), 0.0)
        sampled = torch.nn.functional.grid_sample(inverse[None], grid.view(1, 1, -1, 2), align_corners=True)
        second = _world(K, poses[frame + 1], tu, tv, 1 / sampled.view(-1).double())
        error = (first - second).norm(dim=0)
        scale = sample["depth"][0].double()[valid]
        assert float((error / scale).median()) < 2e-3
        assert float((error / scale).quantile(0.99)) < 2e-2


def test_convention_occluded_pixels_are_invalid():
    # a pixel whose point is hidden behind something nearer in frame t+1 (or leaves the image) is invalid
    ds = SyntheticDataset("outdoor", num_sequences=1, sequence_length=30, image_size=SIZE, seed=5)
    found_occlusion = False
    for index in range(0, len(ds), 4):
        sample = ds[index]
        has_depth = sample["depth"][0] > 0
        flow_u = sample["flow"][0] + torch.arange(SIZE[1])
        leaves = (flow_u < 0) | (flow_u > SIZE[1] - 1)
        assert not bool((sample["valid"][0] & leaves).any())
        assert not bool((sample["valid"][0] & ~has_depth).any())
        hidden = has_depth & ~leaves & ~sample["valid"][0]
        found_occlusion |= bool(hidden.any())
    assert found_occlusion


def test_convention_pose_is_relative_pose_of_trajectory(dataset):
    sequence = dataset.sequences[1]
    poses = dataset.trajectory(sequence)
    assert poses.dtype == np.float64 and poses.shape == (dataset.sequence_length, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(
        poses[:, :3, :3] @ poses[:, :3, :3].transpose(0, 2, 1),
        np.broadcast_to(np.eye(3), (40, 3, 3)),
        atol=1e-9,
    )
    index = dataset.pairs.index((sequence, 7, 8))
    sample = dataset[index]
    T_rel = np.linalg.inv(poses[7]) @ poses[8]
    np.testing.assert_allclose(sample["T_rel"].double().numpy(), T_rel, atol=1e-6)
    torch.testing.assert_close(sample["pose"], pose_to_vector(torch.from_numpy(T_rel)).float())
    other = dataset.make_sample(sequence, 7, 10)  # not a pair of the dataset's stride
    T_rel = np.linalg.inv(poses[7]) @ poses[10]
    np.testing.assert_allclose(other["T_rel"].double().numpy(), T_rel, atol=1e-6)
    torch.testing.assert_close(other["pose"], pose_to_vector(torch.from_numpy(T_rel)).float())


# -- the renderer against values worked out by hand -------------------------------------------------------
def _box_scene(centers, halves, inside, ground, yaws=None, max_depth=1e4) -> Scene:
    n = len(centers)
    bank = TextureBank(num_textures=2, size=16, seed=0)
    return Scene(
        centers=np.array(centers, dtype=np.float64),
        yaws=np.zeros(n) if yaws is None else np.array(yaws, dtype=np.float64),
        halves=np.array(halves, dtype=np.float64),
        inside=np.array(inside, dtype=bool),
        ground=ground,
        max_depth=max_depth,
        textures=bank,
        face_texture=np.zeros((n, 6), dtype=np.int64),
        ground_texture=1,
        texel_size=np.full(n, 0.01),
        ground_texel_size=0.02,
        texture_offset=np.zeros((n, 2)),
        moving=np.zeros(n, dtype=bool),
        motion=np.zeros((n, 4)),
    )


def test_convention_room_depth_by_hand():
    # camera at the centre of a 6 x 3 x 8 m room, 1.5 m above the floor, looking along +z: the far wall is
    # 4 m away; a pixel ray (x, y, 1) meets the floor (1.5 m below) at depth 1.5 / y where that is < 4
    scene = _box_scene([[0.0, -1.5, 0.0]], [[3.0, 1.5, 4.0]], [True], ground=False)
    K = torch.tensor([[20.0, 0.0, 15.5], [0.0, 20.0, 11.5], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[1, 3] = -1.5
    frame = render_frame(scene, T, K, (24, 32))
    depth = frame.depth[0].double()
    x = (torch.arange(32).double() - 15.5) / 20
    y = (torch.arange(24).double() - 11.5) / 20
    # for every pixel the exit distance of the ray (x, y, 1) from the box, worked out per axis
    expected = torch.minimum(torch.minimum(3.0 / x.abs()[None, :], 1.5 / y.abs()[:, None]), torch.tensor(4.0))
    torch.testing.assert_close(depth, expected.expand(24, 32), rtol=1e-5, atol=1e-5)
    assert bool((frame.surface == 2).all())


def test_convention_ground_depth_and_sky_by_hand():
    # a level camera 1.65 m above an infinite ground: row v below the principal point sees the ground at
    # depth 1.65 fy / (v - cy); rows above it see the sky (depth 0, surface 0)
    scene = _box_scene(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), ground=True, max_depth=1e4)
    K = torch.tensor([[50.0, 0.0, 19.5], [0.0, 40.0, 9.5], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[1, 3] = -1.65
    frame = render_frame(scene, T, K, (20, 40))
    rows = torch.arange(20).double()
    expected = torch.where(rows > 9.5, 1.65 * 40.0 / (rows - 9.5), torch.zeros(()))
    torch.testing.assert_close(
        frame.depth[0].double(), expected[:, None].expand(20, 40), rtol=1e-5, atol=1e-5
    )
    assert bool((frame.surface[:10] == 0).all()) and bool((frame.surface[10:] == 1).all())


def test_convention_box_depth_and_nearest_hit_by_hand():
    # a 2 m cube centred 10 m ahead: its front face is at depth 9; a second box behind it is hidden; a box
    # turned by 45 degrees shows its vertical edge nearest (depth 10 - sqrt(2)) on the ray through it
    K = torch.tensor([[30.0, 0.0, 15.5], [0.0, 30.0, 15.5], [0.0, 0.0, 1.0]])
    scene = _box_scene(
        [[0.0, 0.0, 10.0], [0.0, 0.0, 20.0]], [[1.0, 1.0, 1.0], [3.0, 3.0, 1.0]], [False, False], False
    )
    frame = render_frame(scene, np.eye(4), K, (32, 32))
    centre = frame.depth[0, 15:17, 15:17]
    torch.testing.assert_close(centre, torch.full((2, 2), 9.0))
    assert bool((frame.surface[15:17, 15:17] == 2).all())
    # the back box is wider: visible beside the cube (column 12: x = -0.117, 1.05 m off axis at 9 m,
    # 2.2 m at 19 m) at depth 19; nothing beyond both (column 2: x = -0.45)
    assert float(frame.depth[0, 15, 12]) == pytest.approx(19.0, rel=1e-5)
    assert int(frame.surface[15, 12]) == 3
    assert float(frame.depth[0, 15, 2]) == 0.0 and int(frame.surface[15, 2]) == 0
    turned = _box_scene([[0.0, 0.0, 10.0]], [[1.0, 1.0, 1.0]], [False], False, yaws=[math.pi / 4])
    K_odd = torch.tensor([[30.0, 0.0, 16.0], [0.0, 30.0, 16.0], [0.0, 0.0, 1.0]])  # pixel 16 on the axis
    edge = render_frame(turned, np.eye(4), K_odd, (33, 33)).depth[0, 16, 16]
    assert float(edge) == pytest.approx(10.0 - math.sqrt(2.0), rel=1e-5)


def test_convention_texture_is_periodic_and_attached_to_surfaces():
    bank = TextureBank(num_textures=3, size=32, seed=1)
    texture = torch.tensor([0, 1, 2, 2])
    u = torch.tensor([3.3, 10.7, 0.2, 31.9])
    v = torch.tensor([7.1, 0.4, 5.5, 31.6])
    level = torch.tensor([0.0, 0.5, 1.7, 0.0])
    base = bank.sample(texture, u, v, level)
    torch.testing.assert_close(bank.sample(texture, u + 32 * 3, v - 64, level), base, atol=1e-5, rtol=0)
    assert float((bank.sample(texture, u + 0.5, v, level) - base).abs().max()) > 1e-4


def test_convention_camera_matrices():
    outdoor = SyntheticDataset("outdoor", image_size=(96, 320), sequence_length=2)
    K = outdoor.camera_matrix
    assert float(K[0, 0]) == pytest.approx(KITTI_PAPER_INTRINSICS[0] * 320)
    assert float(K[1, 1]) == pytest.approx(KITTI_PAPER_INTRINSICS[1] * 96)
    small = SyntheticDataset("outdoor", image_size=(90, 160), sequence_length=2).camera_matrix
    assert float(small[0, 0] / 160) == pytest.approx(0.5792) and float(small[1, 1] / 90) == pytest.approx(
        1.9119
    )
    custom = torch.tensor([[100.0, 0.0, 40.0], [0.0, 90.0, 30.0], [0.0, 0.0, 1.0]])
    ds = SyntheticDataset("indoor", image_size=(60, 80), sequence_length=3, camera_matrix=custom)
    torch.testing.assert_close(ds[0]["camera_matrix"], custom)


# -- trajectories -----------------------------------------------------------------------------------------
def test_convention_indoor_trajectory_is_a_home_robot():
    ds = SyntheticDataset("indoor", num_sequences=3, sequence_length=300, image_size=(8, 8), seed=0)
    for sequence in ds.sequences:
        scene_poses = ds._sequence(sequence).T_scene_c
        position = scene_poses[:, :3, 3]
        speed = np.linalg.norm(np.diff(position[:, [0, 2]], axis=0), axis=1) * 30.0
        assert speed.max() <= 1.0 + 1e-6 and speed.max() > 0.2
        np.testing.assert_allclose(position[:, 1], -0.8, atol=0.01)  # 0.8 m above the floor (y down)
        optical_axis = scene_poses[:, :3, 2]
        assert np.abs(optical_axis[:, 1]).max() < math.sin(math.radians(2.0))  # small pitch
        x0, x1, z0, z1 = ds.scene(sequence).free_area
        assert (position[:, 0] >= x0 - 1e-9).all() and (position[:, 0] <= x1 + 1e-9).all()
        assert (position[:, 2] >= z0 - 1e-9).all() and (position[:, 2] <= z1 + 1e-9).all()
        yaw = np.unwrap(np.arctan2(optical_axis[:, 0], optical_axis[:, 2]))
        assert np.ptp(yaw) > math.radians(30)  # it turns


def test_convention_handheld_trajectory_is_a_person_looking_around():
    ds = SyntheticDataset("handheld", num_sequences=3, sequence_length=300, image_size=(8, 8), seed=0)
    assert ds.fps == 30.0
    for sequence in ds.sequences:
        scene_poses = ds._sequence(sequence).T_scene_c
        position = scene_poses[:, :3, 3]
        speed = np.linalg.norm(np.diff(position, axis=0), axis=1) * 30.0
        assert speed.max() <= 1.0 + 1e-6 and speed.max() > 0.2
        assert (-position[:, 1] > 0.8).all() and (-position[:, 1] < 2.0).all()  # at hand height (y down)
        x0, x1, z0, z1 = ds.scene(sequence).free_area
        assert (position[:, 0] >= x0 - 1e-9).all() and (position[:, 0] <= x1 + 1e-9).all()
        assert (position[:, 2] >= z0 - 1e-9).all() and (position[:, 2] <= z1 + 1e-9).all()
        R_rel = np.linalg.inv(scene_poses[:-1, :3, :3]) @ scene_poses[1:, :3, :3]
        cos = np.clip((np.trace(R_rel, axis1=1, axis2=2) - 1) / 2, -1, 1)
        angular_speed = np.degrees(np.arccos(cos)) * 30.0
        # the limit holds on the Euler angles' rates; the rotation's own rate stays within a few % of it
        assert angular_speed.max() < 110.0 and angular_speed.mean() > 10.0
        # all three axes turn: yaw (about y), pitch (optical axis up and down), roll (the x axis tilts)
        optical_axis, x_axis = scene_poses[:, :3, 2], scene_poses[:, :3, 0]
        yaw = np.unwrap(np.arctan2(optical_axis[:, 0], optical_axis[:, 2]))
        pitch = np.degrees(np.arcsin(-optical_axis[:, 1]))
        roll = np.degrees(np.arcsin(x_axis[:, 1]))
        assert np.ptp(yaw) > math.radians(30) and np.ptp(pitch) > 10 and np.ptp(roll) > 5
        assert -25 < pitch.mean() < 10  # a slightly downward, level view on average


def test_convention_handheld_intrinsics_are_a_kinect():
    ds = SyntheticDataset("handheld", image_size=(240, 320), sequence_length=3)
    K = ds[0]["camera_matrix"]
    assert ds[0]["image"].shape[-2:] == (240, 320)
    # a Kinect's 525 px focal length at 640 px wide, at 320 px; the centre of the image
    torch.testing.assert_close(K, torch.tensor([[262.5, 0.0, 159.5], [0.0, 262.5, 119.5], [0.0, 0.0, 1.0]]))


def test_convention_outdoor_trajectory_is_a_car():
    ds = SyntheticDataset("outdoor", num_sequences=2, sequence_length=200, image_size=(8, 8), seed=0)
    for sequence in ds.sequences:
        poses = ds.trajectory(sequence)
        T_rel = np.linalg.inv(poses[:-1]) @ poses[1:]
        forward = T_rel[:, 2, 3]
        assert (forward > 0).all() and forward.max() <= 1.5 + 1e-6  # <= 15 m/s at 10 Hz, always forward
        assert (np.abs(T_rel[:, 0, 3]) < 0.1 * forward + 0.02).all()  # mostly along the optical axis
        scene_poses = ds._sequence(sequence).T_scene_c
        np.testing.assert_allclose(scene_poses[:, 1, 3], -1.65, atol=0.02)
    headings = [ds._sequence(s).scene.centerline.heading for s in ds.sequences]
    assert max(np.ptp(h) for h in headings) > math.radians(10)  # the road curves


@pytest.mark.parametrize("scene", ["indoor", "handheld", "outdoor"])
def test_camera_never_inside_an_obstacle(scene):
    # with 0.2 m of clearance around every static or moving box, over whole sequences
    ds = SyntheticDataset(
        scene, num_sequences=4, sequence_length=300, image_size=(8, 8), seed=21, moving_objects=3
    )
    for sequence in ds.sequences:
        built = ds._sequence(sequence)
        for frame in range(0, 300, 3):
            centers, yaws, halves = built.scene.box_states(frame / ds.fps)
            offset = built.T_scene_c[frame, :3, 3] - centers
            c, s = np.cos(yaws), np.sin(yaws)
            local = np.stack(
                [c * offset[:, 0] - s * offset[:, 2], offset[:, 1], s * offset[:, 0] + c * offset[:, 2]], 1
            )
            inside = (np.abs(local) < halves + 0.2).all(axis=1) & ~built.scene.inside
            assert not inside.any(), (sequence, frame, np.flatnonzero(inside))
            if built.scene.inside.any():  # and inside its room, away from the walls
                room = np.flatnonzero(built.scene.inside)[0]
                assert (np.abs(local[room]) < halves[room] - 0.2).all()


# -- determinism ------------------------------------------------------------------------------------------
def test_determinism_per_seed():
    kwargs = dict(num_sequences=2, sequence_length=12, image_size=(24, 64), depth_noise=0.01, depth_holes=0.1)
    a = SyntheticDataset("outdoor", seed=7, **kwargs)
    b = SyntheticDataset("outdoor", seed=7, **kwargs)
    other = SyntheticDataset("outdoor", seed=8, **kwargs)
    order = [13, 2, 5]
    first = {i: a[i] for i in order}
    second = {i: b[i] for i in reversed(order)}  # access order and caching do not matter
    for i in order:
        for key, value in first[i].items():
            if isinstance(value, torch.Tensor):
                assert torch.equal(value, second[i][key]), key
            else:
                assert value == second[i][key]
        assert not torch.equal(first[i]["image"], other[i]["image"])
    np.testing.assert_array_equal(a.trajectory("01"), b.trajectory("01"))
    assert not np.allclose(a.trajectory("01"), other.trajectory("01"))
    assert not np.allclose(a.trajectory("00"), a.trajectory("01"))


def test_dataloader_workers_render_their_own_samples():
    ds = SyntheticDataset("indoor", num_sequences=1, sequence_length=6, image_size=(16, 24), seed=2)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=2, shuffle=False)
    batches = list(loader)
    assert sum(len(b["frame"]) for b in batches) == len(ds)
    torch.testing.assert_close(batches[1]["flow"][0], ds[2]["flow"], rtol=0, atol=0)
    assert batches[0]["image"].shape == (2, 3, 16, 24)


# -- schema and pairs -------------------------------------------------------------------------------------
def test_schema_dtypes_and_shapes(dataset):
    from movo.sample import validate_sample

    sample = dataset[3]
    validate_sample(sample)
    height, width = SIZE
    shapes = {"image": (3, height, width), "image_next": (3, height, width), "depth": (1, height, width),
              "depth_next": (1, height, width), "flow": (2, height, width), "valid": (1, height, width),
              "camera_matrix": (3, 3), "T_rel": (4, 4), "pose": (6,)}  # fmt: skip
    for key, shape in shapes.items():
        assert sample[key].shape == shape, key
        assert sample[key].dtype == (torch.bool if key == "valid" else torch.float32), key
    assert set(sample) == set(shapes) | {"sequence", "frame"}
    assert sample["sequence"] == dataset.pairs[3][0] and sample["frame"] == dataset.pairs[3][1]
    assert 0.0 <= float(sample["image"].min()) and float(sample["image"].max()) <= 1.0
    assert bool(torch.isfinite(sample["flow"]).all()) and bool((sample["depth"] >= 0).all())


def test_pairs_stride_and_step():
    ds = SyntheticDataset("indoor", num_sequences=2, sequence_length=7, image_size=(8, 8), stride=2, step=2)
    assert ds.pairs == [("00", 0, 2), ("00", 2, 4), ("00", 4, 6), ("01", 0, 2), ("01", 2, 4), ("01", 4, 6)]
    assert len(ds) == 6 and ds.sequences == ["00", "01"]
    sample = ds[4]
    poses = ds.trajectory("01")
    np.testing.assert_allclose(sample["T_rel"].double(), np.linalg.inv(poses[2]) @ poses[4], atol=1e-6)
    np.testing.assert_allclose(ds.timestamps("00"), np.arange(7) / 30.0)


# -- realism options --------------------------------------------------------------------------------------
def test_depth_noise_grows_with_distance_and_holes_are_invalid():
    exact = SyntheticDataset("outdoor", num_sequences=1, sequence_length=4, image_size=SIZE, seed=1)
    noisy = SyntheticDataset("outdoor", num_sequences=1, sequence_length=4, image_size=SIZE, seed=1,
                             depth_noise=0.005, depth_holes=0.2)  # fmt: skip
    a, b = exact[1], noisy[1]
    torch.testing.assert_close(a["flow"], b["flow"])  # flow comes from the exact depth
    holes = (a["depth"] > 0) & (b["depth"] == 0)
    fraction = float(holes.float().sum() / (a["depth"] > 0).float().sum())
    assert 0.1 < fraction < 0.3
    assert not bool((b["valid"] & (b["depth"] == 0)).any())
    kept = (a["depth"] > 0) & (b["depth"] > 0)
    z, error = a["depth"][kept], (b["depth"] - a["depth"])[kept]
    near, far = z < z.median(), z >= z.median()
    assert float(error[far].std()) > 3 * float(error[near].std())
    relative = error / (0.005 * z.square())  # unit normal if the standard deviation is 0.005 z^2
    assert 0.85 < float(relative.std()) < 1.15


def test_brightness_changes_scale_the_image():
    plain = SyntheticDataset("indoor", num_sequences=1, sequence_length=5, image_size=SIZE, seed=4)
    bright = SyntheticDataset(
        "indoor", num_sequences=1, sequence_length=5, image_size=SIZE, seed=4, brightness=0.2
    )
    a, b = plain[2], bright[2]
    assert not torch.allclose(a["image"], b["image"])
    # per frame an affine map of the intensities (where nothing is clipped)
    inside = (b["image"] > 0.01) & (b["image"] < 0.99)
    design = torch.stack([a["image"][inside], torch.ones(int(inside.sum()))], -1).double()
    solution = torch.linalg.lstsq(design, b["image"][inside].double()[:, None]).solution
    residual = design @ solution - b["image"][inside].double()[:, None]
    assert float(residual.abs().max()) < 1e-4
    torch.testing.assert_close(bright[3]["image"], bright[2]["image_next"])  # a frame always looks the same


def test_depth_range_and_projector_shadows_remove_depth():
    kwargs = {"sequence_length": 3, "image_size": (60, 80), "seed": 6}
    exact = SyntheticDataset("indoor", **kwargs)[0]
    ranged = SyntheticDataset("indoor", depth_range=(0.5, 3.0), **kwargs)[0]
    far = exact["depth"] > 3.0
    assert far.any() and (ranged["depth"][far] == 0).all() and not ranged["valid"][far].any()
    torch.testing.assert_close(ranged["depth"][~far], exact["depth"][~far])
    # a wide baseline (0.5 m) for visible shadows; each shadowed pixel lies right of a nearer one that
    # hides it from the projector: some pixel to its left, within the shadow's reach, is nearer
    shadowed = SyntheticDataset("indoor", projector_baseline=0.5, **kwargs)[0]
    lost = (exact["depth"] > 0) & (shadowed["depth"] == 0)
    assert lost.any() and not shadowed["valid"][lost].any()
    depth, fb = exact["depth"][0], float(exact["camera_matrix"][0, 0]) * 0.5
    for row, col in lost[0].nonzero().tolist()[:200]:
        left = depth[row, :col]
        reach = col - torch.arange(col) < fb / left.clamp_min(1e-6) - fb / depth[row, col]
        assert bool(((left < depth[row, col]) & (left > 0) & reach).any()), (row, col)
    kept = shadowed["depth"] > 0
    torch.testing.assert_close(shadowed["depth"][kept], exact["depth"][kept])


def test_white_balance_changes_the_channels_relative_gains():
    plain = SyntheticDataset("indoor", sequence_length=5, image_size=SIZE, seed=4)
    tinted = SyntheticDataset("indoor", sequence_length=5, image_size=SIZE, seed=4, white_balance=0.1)
    gains = []
    for index in (1, 2):
        a, b = plain[index]["image"], tinted[index]["image"]
        inside = (b > 0.01) & (b < 0.99) & (a > 0.01)
        ratio = [(b[c][inside[c]] / a[c][inside[c]]) for c in range(3)]
        for r in ratio:  # one gain per channel and frame
            assert float(r.max() - r.min()) < 1e-4
        gains.append(torch.stack([r.mean() for r in ratio]))
        # the channels' geometric mean is kept: no brightness change
        torch.testing.assert_close(gains[-1].log().sum(), torch.tensor(0.0), atol=1e-5, rtol=0)
    assert float((gains[0] - gains[1]).abs().max()) > 1e-3  # drawn per frame
    assert float((gains[0] - 1).abs().max()) > 1e-3
    torch.testing.assert_close(tinted[2]["image"], tinted[1]["image_next"])  # a frame always looks the same


def test_motion_blur_smears_along_the_motion_and_keeps_the_labels():
    plain = SyntheticDataset("indoor", sequence_length=40, image_size=(90, 160), seed=2)
    blurred = SyntheticDataset("indoor", sequence_length=40, image_size=(90, 160), seed=2, motion_blur=1.0)
    # a pair whose motion field is mostly horizontal (the robot turns) and large
    for index in range(len(plain)):
        flow = plain[index]["flow"]
        u, v = flow[0].abs().median(), flow[1].abs().median()
        if u > 3.0 and u > 4 * v:
            break
    else:
        pytest.fail("no turning pair")
    a, b = plain[index], blurred[index]
    for key in ("flow", "valid", "depth", "depth_next", "T_rel"):
        torch.testing.assert_close(a[key], b[key])
    sharp, smeared = a["image"], b["image"]

    def energy(image, axis):
        return float(image.diff(dim=axis).abs().mean())

    # a 3 px smear: the horizontal detail is smoothed much more than the vertical one (which a horizontal
    # mean of a random texture smooths too; measured 0.46 and 0.73 of the sharp image's)
    horizontal = energy(smeared, 2) / energy(sharp, 2)
    vertical = energy(smeared, 1) / energy(sharp, 1)
    assert horizontal < 0.6 and horizontal < vertical - 0.15
    assert abs(float(smeared.mean() - sharp.mean())) < 0.01  # a blur keeps the brightness
    torch.testing.assert_close(blurred[index + 1]["image"], b["image_next"])  # blurred per frame
    # and the last frame of the sequence, with the motion that led to it
    last = blurred[len(blurred) - 1]["image_next"]
    assert bool(torch.isfinite(last).all()) and not torch.equal(last, plain[len(plain) - 1]["image_next"])


def test_moving_objects_have_their_own_exact_flow():
    ds = SyntheticDataset(
        "outdoor", num_sequences=1, sequence_length=60, image_size=SIZE, seed=2, moving_objects=6
    )
    static = SyntheticDataset("outdoor", num_sequences=1, sequence_length=60, image_size=SIZE, seed=2)
    seen = contrasted = 0
    for index in range(0, len(ds), 2):
        sample = ds[index]
        moving = sample["moving"][0] & sample["valid"][0]
        if moving.sum() < 20:
            continue
        seen += 1
        from movo.geometry import rigid_flow

        rigid, _ = rigid_flow(sample["depth"][None], sample["T_rel"][None], sample["camera_matrix"][None])
        difference = (rigid[0] - sample["flow"]).norm(dim=0)
        assert float(difference[moving].median()) > 0.05  # not the rigid flow (far cars differ little)
        warped = warp_by_flow(sample["image_next"][None], sample["flow"][None])[0]
        error = (warped - sample["image"]).abs().mean(0)[moving].mean()
        assert error < 0.03
        apart = moving & (difference > 2.0)
        if apart.sum() >= 20:  # where the two flows differ by more than the texture's blur
            wrong_warp = warp_by_flow(sample["image_next"][None], rigid)[0]
            wrong = (wrong_warp - sample["image"]).abs().mean(0)[apart].mean()
            right = (warped - sample["image"]).abs().mean(0)[apart].mean()
            assert wrong > 1.5 * right
            contrasted += 1
    assert seen >= 2 and contrasted >= 1
    assert "moving" not in static[0]


def test_flow_estimator_replaces_flow():
    calls = []

    def shift_estimator(image, image_next):
        calls.append((image.shape, image_next.shape))
        return torch.full((2, *image.shape[-2:]), 0.5)

    ds = SyntheticDataset(
        "indoor", num_sequences=1, sequence_length=3, image_size=SIZE, flow_estimator=shift_estimator
    )
    exact = SyntheticDataset("indoor", num_sequences=1, sequence_length=3, image_size=SIZE)
    sample = ds[1]
    assert calls == [((3, *SIZE), (3, *SIZE))]
    assert bool((sample["flow"] == 0.5).all())
    torch.testing.assert_close(sample["flow_exact"], exact[1]["flow"])


@pytest.mark.parametrize(("scene", "size"), [("indoor", (90, 160)), ("outdoor", (96, 320))])
def test_textures_are_detailed_enough_for_a_classical_flow_estimator(scene, size):
    # OpenCV's DIS (medium preset) on the rendered images recovers the exact flow to a fraction of a pixel
    pytest.importorskip("cv2", reason="OpenCV (the opencv extra) is not installed")
    from movo.data import build_flow_estimator

    ds = SyntheticDataset(scene, num_sequences=1, sequence_length=30, image_size=size, seed=3,
                          flow_estimator=build_flow_estimator("dis"))  # fmt: skip
    for index in (9, 17, 25):
        sample = ds[index]
        valid = sample["valid"][0]
        error = (sample["flow"] - sample["flow_exact"]).norm(dim=0)[valid].median()
        motion = sample["flow_exact"].norm(dim=0)[valid].median()
        assert motion > 1.0 and error < 0.15 * motion and error < 1.0, (float(error), float(motion))


def test_rendering_restores_the_thread_setting():
    threads = torch.get_num_threads()
    seen = []
    try:
        torch.set_num_threads(2)

        def estimator(image, image_next):
            seen.append(torch.get_num_threads())  # the estimator runs with the caller's threads
            return torch.zeros(2, *image.shape[-2:])

        SyntheticDataset("indoor", sequence_length=2, image_size=(8, 8), flow_estimator=estimator)[0]
        assert torch.get_num_threads() == 2 and seen == [2]
    finally:
        torch.set_num_threads(threads)


def test_pair_flow_identity_motion_is_zero_and_valid():
    depth = torch.full((1, 6, 8), 3.0)
    K = torch.tensor([[10.0, 0.0, 3.5], [0.0, 10.0, 2.5], [0.0, 0.0, 1.0]])
    flow, valid = pair_flow(depth, depth, torch.eye(4)[None], K)
    assert bool((flow == 0).all()) and bool(valid.all())
    nearer = torch.full((1, 6, 8), 2.0)  # something nearer in front of every pixel in frame t+1
    _, hidden = pair_flow(depth, nearer, torch.eye(4)[None], K)
    assert not bool(hidden.any())


# -- KITTI layout -----------------------------------------------------------------------------------------
def test_write_kitti_reads_back_with_kitti_odometry(tmp_path):
    kitti = pytest.importorskip("movo.data.kitti", reason="movo.data.kitti (KittiOdometry) is not available")
    ds = SyntheticDataset(
        "outdoor", num_sequences=2, sequence_length=4, image_size=(24, 80), seed=9, depth_holes=0.05
    )
    folders = write_kitti(tmp_path, ds)
    assert [f.name for f in folders] == ["00", "01"]
    assert sorted(p.name for p in (tmp_path / "sequences" / "01" / "flow_2").iterdir()) == [
        "000000.npy", "000001.npy", "000002.npy"]  # fmt: skip
    reader = kitti.KittiOdometry(tmp_path, sequences=["00", "01"], depth="files", flow="files")
    assert reader.sequences == ds.sequences and reader.pairs == ds.pairs
    for sequence in ds.sequences:
        np.testing.assert_allclose(reader.trajectory(sequence), ds.trajectory(sequence), atol=1e-10)
    for index in range(len(ds)):
        written, read = ds[index], reader[index]
        quantized = torch.round(written["image"] * 255) / 255
        torch.testing.assert_close(read["image"], quantized, atol=1e-6, rtol=0)
        torch.testing.assert_close(read["depth"], written["depth"], atol=0, rtol=0)
        torch.testing.assert_close(read["depth_next"], written["depth_next"], atol=0, rtol=0)
        assert torch.equal(read["valid"], written["valid"])
        valid = written["valid"].expand(2, -1, -1)
        torch.testing.assert_close(read["flow"][valid], written["flow"][valid], atol=0, rtol=0)
        torch.testing.assert_close(read["camera_matrix"], written["camera_matrix"], atol=1e-5, rtol=0)
        torch.testing.assert_close(read["T_rel"], written["T_rel"], atol=1e-6, rtol=0)
        assert read["sequence"] == written["sequence"] and read["frame"] == written["frame"]
    times = np.loadtxt(tmp_path / "sequences" / "00" / "times.txt")
    np.testing.assert_allclose(times, np.arange(4) / 10.0)
    assert not list(tmp_path.rglob(".*tmp*"))  # no temporary files left behind


def test_write_kitti_refuses_to_overwrite(tmp_path):
    ds = SyntheticDataset("indoor", num_sequences=1, sequence_length=2, image_size=(8, 8))
    write_kitti(tmp_path, ds)
    with pytest.raises(FileExistsError, match="sequences/00"):
        write_kitti(tmp_path, ds)
    write_kitti(tmp_path, ds, overwrite=True)
    with pytest.raises(KeyError, match="'07'"):
        write_kitti(tmp_path / "other", ds, sequences=["07"])


# -- bad arguments ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scene": "beach"}, "scene"),
        ({"image_size": (0, 5)}, "image_size"),
        ({"image_size": (10,)}, "image_size"),
        ({"sequence_length": 1}, "sequence_length"),
        ({"num_sequences": 0}, "num_sequences"),
        ({"stride": 5, "sequence_length": 5}, "stride"),
        ({"step": 0}, "step"),
        ({"seed": -1}, "seed"),
        ({"depth_holes": 1.5}, "depth_holes"),
        ({"depth_noise": -0.1}, "depth_noise"),
        ({"brightness": -1}, "brightness"),
        ({"white_balance": -0.1}, "white_balance"),
        ({"motion_blur": 1.5}, "motion_blur"),
        ({"depth_range": (3.0, 1.0)}, "depth_range"),
        ({"depth_range": 4.0}, "depth_range"),
        ({"projector_baseline": -0.1}, "projector_baseline"),
        ({"moving_objects": -1}, "moving_objects"),
        ({"camera_matrix": torch.eye(4)}, "camera_matrix"),
        ({"camera_matrix": torch.tensor([[1.0, 0, 0], [0, 1, 0], [1, 0, 1]])}, "camera_matrix"),
        # skew: the renderer's rays are x = (u - cx) / fx, so it would be ignored
        ({"camera_matrix": torch.tensor([[50.0, 1, 20], [0, 50, 20], [0, 0, 1]])}, "camera_matrix"),
        ({"fps": 0.0}, "fps"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SyntheticDataset(**kwargs)


def test_bad_access_raises():
    ds = SyntheticDataset("indoor", num_sequences=1, sequence_length=3, image_size=(8, 8))
    with pytest.raises(IndexError, match="out of range"):
        ds[2]
    with pytest.raises(KeyError, match="'05'"):
        ds.trajectory("05")
    with pytest.raises(IndexError, match="frame 3"):
        ds.render("00", 3)
    with pytest.raises(TypeError, match="flow_estimator"):
        SyntheticDataset(flow_estimator="dis")
    with pytest.raises(TypeError, match="SyntheticDataset"):
        write_kitti("/tmp/unused", object())


def test_pair_flow_bad_shapes_raise():
    depth = torch.ones(1, 4, 5)
    K = torch.eye(3)
    with pytest.raises(ValueError, match="depth must be"):
        pair_flow(depth[0], depth[0], torch.eye(4)[None], K)
    with pytest.raises(ValueError, match="depth_next"):
        pair_flow(depth, torch.ones(1, 4, 6), torch.eye(4)[None], K)
    with pytest.raises(ValueError, match="T_rel"):
        pair_flow(depth, depth, torch.eye(4), K)
    with pytest.raises(ValueError, match="camera_matrix"):
        pair_flow(depth, depth, torch.eye(4)[None], torch.eye(4))
    with pytest.raises(ValueError, match="moving_ids"):
        pair_flow(depth, depth, torch.eye(4)[None], K, moving_ids=[3])


def test_ray_grid_pixel_centres():
    K = torch.tensor([[10.0, 0.0, 1.5], [0.0, 20.0, 0.5], [0.0, 0.0, 1.0]])
    rays = ray_grid(2, 4, K)
    torch.testing.assert_close(rays[0, 0], torch.tensor([-0.15, -0.05, 0.05, 0.15]))
    torch.testing.assert_close(rays[1, :, 0], torch.tensor([-0.025, 0.025]))
    torch.testing.assert_close(rays[2], (rays[0] ** 2 + rays[1] ** 2 + 1).rsqrt())


def test_rendering_under_inference_mode_matches_grad_mode():
    """Lightning renders validation samples under torch.inference_mode: the ray-tile cache must cope."""
    from movo.data import SyntheticDataset

    dataset = SyntheticDataset("outdoor", num_sequences=1, sequence_length=4, image_size=(24, 80), seed=3)
    with torch.inference_mode():
        fresh = SyntheticDataset("outdoor", num_sequences=1, sequence_length=4, image_size=(24, 80), seed=3)
        inside = fresh[1]
        inside_again = fresh[2]
    outside = dataset[1]
    # equal up to float rounding: the fused kernels may run as different compiled graphs (static shapes
    # at first, dynamic ones once a shape has changed), which round a few values differently in the last
    # place
    for key in ("image", "image_next", "depth", "flow"):
        torch.testing.assert_close(inside[key].clone(), outside[key], rtol=2e-5, atol=1e-4)
    assert torch.isfinite(inside_again["depth"]).all()
