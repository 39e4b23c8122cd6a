"""movo.vo.DirectMethod: keyframe tracking, its fallbacks, and exact resumes."""

import numpy as np
import pytest
import torch

import movo
from movo.data import SyntheticDataset
from movo.geometry import accumulate_poses, inverse_pose, pose_from_vector, pose_to_vector
from movo.metrics import ate
from movo.vo import DirectMethod, build_method, relative_poses
from movo.vo.frames import collate_pairs
from tests.geometry.test_direct import K, render


def _poses(steps: int, motion: list[float]) -> torch.Tensor:
    step = pose_from_vector(torch.tensor([motion], dtype=torch.float64))
    return accumulate_poses(step.expand(steps, 4, 4))  # (steps + 1, 4, 4): T_w_c of each frame


class PlaneSequence:
    """Frames of the closed-form textured plane along a camera path, with image noise: every pair's
    alignment has an error of its own, which a frame-to-frame chain accumulates."""

    sequences = ["plane"]
    flow_estimator = None  # its pairs carry their own (useless) flow

    def __init__(
        self, poses: torch.Tensor, noise: float = 0.02, seed: int = 0, brightness: float = 0.0
    ) -> None:
        self.poses = poses
        generator = torch.Generator().manual_seed(seed)
        self.frames = []
        for T in poses:
            image, depth = render(T)
            image = image + noise * torch.randn(image.shape, generator=generator, dtype=image.dtype)
            if brightness:  # auto exposure: a gain and a bias of its own per frame
                gain, bias = brightness * torch.randn(2, generator=generator, dtype=image.dtype)
                image = (1 + gain) * image + bias / 4
            self.frames.append((image[0].float(), depth[0].float()))

    def num_frames(self, sequence: str) -> int:
        return len(self.poses)

    def timestamps(self, sequence: str) -> None:
        return None

    def make_sample(self, sequence: str, frame: int, frame_next: int) -> dict:
        (image, depth), (image_next, depth_next) = self.frames[frame], self.frames[frame_next]
        flow = torch.zeros(2, *image.shape[-2:])  # a useless flow: the start is the identity
        return {
            "image": image,
            "image_next": image_next,
            "depth": depth,
            "depth_next": depth_next,
            "camera_matrix": K[0].float(),
            "flow": flow,
            "valid": depth > 0,
            "frame": frame,
        }


class IdentityStart:
    name = "identity"

    def __call__(self, batch):
        return torch.eye(4, dtype=torch.float64).expand(batch["image"].shape[0], 4, 4).clone()

    def config(self):
        return {}


def _run(method, dataset, **options):
    return relative_poses(dataset, "plane", method, None, prefetch=0, **options)


@pytest.mark.parametrize("fuse", [True, False])
def test_keyframes_reduce_the_drift_of_a_noisy_sequence(fuse):
    # a slow, steady motion: the keyframe stays in view for the whole sequence
    poses = _poses(12, [0.004, 0.0, 0.002, 0.0, 0.002, 0.0])
    dataset = PlaneSequence(poses)
    errors = {}
    for keyframes in (True, False):
        method = DirectMethod(IdentityStart(), keyframes=keyframes, fuse=fuse)
        T_rel = _run(method, dataset)
        estimate = accumulate_poses(torch.from_numpy(T_rel)).numpy()
        errors[keyframes] = np.linalg.norm(estimate[-1, :3, 3] - poses[-1, :3, 3].numpy())
        if keyframes:
            assert method.events["keyframes"] == 1  # 5 cm and 1.4 deg in all: no new keyframe needed
    assert errors[True] < 0.7 * errors[False]


def test_brightness_estimation_removes_the_drift_of_exposure_changes():
    poses = _poses(8, [0.004, 0.0, 0.002, 0.0, 0.002, 0.0])
    dataset = PlaneSequence(poses, noise=0.005, brightness=0.05, seed=1)
    errors = {}
    for brightness in (True, False):
        estimate = accumulate_poses(
            torch.from_numpy(_run(DirectMethod(IdentityStart(), brightness=brightness), dataset))
        )
        errors[brightness] = float((estimate[:, :3, 3] - poses[:, :3, 3]).norm(dim=1).max())
    assert errors[True] < 0.3 * errors[False]


def _out_and_back(steps: int, motion: list[float], cycles: int) -> torch.Tensor:
    """A camera path that goes ``steps`` frames one way and the same way back to its start, ``cycles``
    times."""
    out = pose_from_vector(torch.tensor([motion], dtype=torch.float64)).expand(steps, 4, 4)
    return accumulate_poses(torch.cat([out, inverse_pose(out)] * cycles))


@pytest.mark.parametrize(
    "motion",
    [[0.03, 0.0, 0.0, 0.0, 0.004, 0.0], [0.0, 0.0, 0.0, 0.0, 0.04, 0.0]],
    ids=["sideways", "turning"],
)
def test_revisiting_an_earlier_keyframe_lowers_the_drift(motion):
    # back and forth twice in front of the plane (24 cm or 18 deg each way): a new keyframe every 7 frames
    # or so, and each one on the way back overlaps a keyframe of the way out, which carries less drift
    # (no exposure changes here: the brightness estimation is off, as the gain it would estimate is noise)
    poses = _out_and_back(8, motion, cycles=2)
    errors = {True: 0.0, False: 0.0}
    for seed in range(4):
        dataset = PlaneSequence(poses, noise=0.05, seed=seed)
        for revisit in (True, False):
            method = DirectMethod(IdentityStart(), revisit=revisit, brightness=False)
            estimate = accumulate_poses(torch.from_numpy(_run(method, dataset)))
            errors[revisit] += float((estimate[:, :3, 3] - poses[:, :3, 3]).norm(dim=1).mean())
            assert (method.events["revisits"] > 0) == revisit
    assert errors[True] < 0.97 * errors[False]  # measured: 0.94-0.95 times


def test_several_earlier_keyframes_are_revisited(monkeypatch):
    # the same path: each keyframe of the second cycle overlaps several of the first; fusing up to
    # REVISIT_COUNT (3) of them measures more and drifts no more than fusing the nearest alone
    poses = _out_and_back(8, [0.0, 0.0, 0.0, 0.0, 0.04, 0.0], cycles=2)
    results = {}
    for count in (1, 3):
        monkeypatch.setattr(movo.vo.direct, "REVISIT_COUNT", count)
        error, revisits = 0.0, 0
        for seed in range(4):
            method = DirectMethod(IdentityStart(), brightness=False)
            estimate = accumulate_poses(
                torch.from_numpy(_run(method, PlaneSequence(poses, noise=0.05, seed=seed)))
            )
            error += float((estimate[:, :3, 3] - poses[:, :3, 3]).norm(dim=1).mean())
            revisits += method.events["revisits"]
        results[count] = (error, revisits)
    assert results[3][1] > 1.5 * results[1][1]  # measured: 24 against 12
    assert results[3][0] <= results[1][0]


def test_a_long_lived_keyframe_stays_rigid():
    # 60 noisy pairs of a slow motion in one keyframe: each alignment starts from the previous pose in it,
    # and its rounding error must not build up into a pose that is no rotation (PairError)
    poses = _poses(60, [0.0005, 0.0, 0.0, 0.0, 0.0002, 0.0])
    method = DirectMethod(IdentityStart(), revisit=False)
    T_rel = torch.from_numpy(_run(method, PlaneSequence(poses, noise=0.05)))
    assert method.events["keyframes"] == 1
    R = T_rel[:, :3, :3]
    identity = torch.eye(3, dtype=R.dtype).expand_as(R)
    torch.testing.assert_close(R.transpose(1, 2) @ R, identity, atol=1e-9, rtol=0)


def test_the_pair_schedule_is_for_pairs_the_keyframe_refines(monkeypatch):
    poses = _poses(6, [0.0, 0.0, 0.0, 0.0, 0.03, 0.0])
    dataset = PlaneSequence(poses, noise=0.0)
    calls = []
    align = movo.vo.direct.align_rgbd

    def recording(*args, **kwargs):
        calls.append(kwargs.get("iterations"))
        return align(*args, **kwargs)

    method = DirectMethod(IdentityStart(), keyframe_angle=4.0, revisit=False, pair_iterations=(1, 1, 1))
    monkeypatch.setattr(movo.vo.direct, "align_rgbd", recording)
    _run(method, dataset)
    # per pair, its own alignment then the keyframe's (the default schedule, None); a pair whose frame t
    # is the keyframe (frames 0 and 3: 5.2 deg after 0) is aligned on its own only, with the full schedule
    reduced, full = (1, 1, 1), None
    assert calls == [full, reduced, full, reduced, full, full, reduced, full, reduced, full]
    assert method.config()["pair_iterations"] == [1, 1, 1]
    with pytest.raises(ValueError, match="pair_iterations"):
        DirectMethod(pair_iterations=(1, 2))


def test_a_new_keyframe_when_the_motion_since_it_is_large():
    poses = _poses(6, [0.0, 0.0, 0.0, 0.0, 0.03, 0.0])  # 1.7 deg per frame, 10 deg in all
    method = DirectMethod(IdentityStart(), keyframe_angle=4.0)
    T_rel = _run(method, PlaneSequence(poses, noise=0.0))
    # the start frame, then one after every 4 deg: after frames 3 and 5 (5.2 deg and 3.4 deg since)
    assert method.events["keyframes"] == 3
    truth = pose_to_vector(inverse_pose(poses[:-1]) @ poses[1:])
    assert torch.allclose(pose_to_vector(torch.from_numpy(T_rel)), truth, atol=1e-4)


def test_resume_equals_an_uninterrupted_run():
    poses = _poses(9, [0.004, 0.001, 0.002, 0.001, 0.002, 0.0])
    dataset = PlaneSequence(poses)
    full = _run(DirectMethod(IdentityStart(), keyframe_interval=4), dataset, batch_size=3)
    for done in (1, 4, 6):
        method = DirectMethod(IdentityStart(), keyframe_interval=4)
        assert method.resume_frame(done) == (done // 4) * 4
        resumed = _run(method, dataset, done=full[:done], batch_size=2)
        np.testing.assert_array_equal(resumed, full)


def test_a_failed_start_takes_the_previous_motion():
    poses = _poses(3, [0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    dataset = PlaneSequence(poses, noise=0.0)
    pairs = [dataset.make_sample("plane", t, t + 1) for t in range(3)]
    pairs[2]["valid"] = torch.zeros_like(pairs[2]["valid"])  # the flow solve has no pixel: identity
    method = DirectMethod()  # the least-squares start on flow
    for pair in pairs[:2]:
        pair["flow"], _ = movo.geometry.rigid_flow(
            pair["depth"][None], inverse_pose(poses[0:1]) @ poses[1:2], K.float()
        )
        pair["flow"] = pair["flow"][0].float()
    method(collate_pairs(pairs[:2]))
    assert method.events["constant_velocity_starts"] == 0
    T = method(collate_pairs(pairs[2:]))
    assert method.events["constant_velocity_starts"] == 1
    assert abs(float(T[0, 0, 3]) - 0.01) < 1e-4


def test_by_name_and_on_a_synthetic_sequence():
    method = build_method("direct")
    assert isinstance(method, DirectMethod) and method.config()["start"]["method"] == "least_squares"
    ds = SyntheticDataset("indoor", sequence_length=6, image_size=(60, 80), seed=3)
    trajectory = movo.odometry(ds, method, flow=None)
    assert ate(ds.trajectory(ds.sequences[0]), trajectory.poses, align="se3").rmse < 2e-3


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("keyframe_angle", 0.0),
        ("keyframe_baseline", -1.0),
        ("min_inlier_fraction", 1.5),
        ("keyframe_interval", 0),
        ("levels", 0),
    ],
)
def test_bad_options_are_named(option, value):
    with pytest.raises(ValueError, match=option):
        DirectMethod(**{option: value})


class _Depth:
    sequences = ["a"]

    def __init__(self, mode):
        self.mode = mode

    def depth_mode(self, sequence):
        return self.mode


@pytest.mark.parametrize(("mode", "iterations"), [("stereo", (10, 10, 6, 3)), ("files", None), (None, None)])
def test_recommended_method_by_depth_source(mode, iterations):
    method = movo.vo.recommended_method(_Depth(mode), "a")
    assert isinstance(method, DirectMethod) and method.keyframes and method.fuse
    assert method.alignment.get("iterations") == iterations  # None: align_rgbd's default
    assert method.alignment["brightness"] is (mode != "stereo")  # chosen on synthetic validation
    # a reader without depth modes (TUM: a depth sensor): the sensor settings
    assert (
        "iterations"
        not in movo.vo.recommended_method(SyntheticDataset("indoor", sequence_length=3), "00").alignment
    )


def test_the_stereo_settings_converge_on_exact_driving_pairs():
    # 1 m forward per frame from the identity: the 4-level pyramid of STEREO_SETTINGS reaches the truth
    ds = SyntheticDataset("outdoor", sequence_length=4, image_size=(96, 320), seed=90003)
    settings = {k: movo.vo.direct.STEREO_SETTINGS[k] for k in ("levels", "iterations")}
    for index in range(3):
        s = ds[index]
        result = movo.geometry.align_rgbd(
            s["image"][None],
            s["image_next"][None],
            s["depth"][None],
            s["camera_matrix"][None],
            depth_next=s["depth_next"][None],
            **settings,
        )
        error = pose_to_vector(inverse_pose(s["T_rel"][None].double()) @ result.T_rel)[0]
        assert float(s["T_rel"][:3, 3].norm()) > 1.0
        assert float(error[:3].norm()) < 1e-3 and float(error[3:].norm()) < 1e-4


def test_odometry_without_a_method_runs_the_recommended_one():
    ds = SyntheticDataset("indoor", sequence_length=4, image_size=(48, 64), seed=5)
    default = movo.odometry(ds, flow=None)
    named = movo.odometry(ds, DirectMethod(), flow=None)
    np.testing.assert_array_equal(default.poses, named.poses)
    with pytest.raises(ValueError, match="name the method"):
        movo.odometry(ds, checkpoint="x.ckpt", flow=None)


@pytest.mark.parametrize("keyframes", [True, False])
def test_an_alignment_far_from_its_start_is_not_taken(keyframes, monkeypatch):
    # a diverged alignment (here: 20 cm and 8 deg away from a start that moved 1 cm) can keep many
    # inlier pixels; the method keeps the start instead and counts the event
    poses = _poses(2, [0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    dataset = PlaneSequence(poses, noise=0.0)
    pairs = [dataset.make_sample("plane", t, t + 1) for t in range(2)]
    start = poses[1:2]

    class Start:
        name = "fixed"

        def __call__(self, batch):
            return start.clone()

        def config(self):
            return {}

    method = DirectMethod(Start(), keyframes=keyframes)
    wild = pose_from_vector(torch.tensor([[0.2, 0.0, 0.0, 0.0, 0.14, 0.0]], dtype=torch.float64))

    def diverge(*args, **kwargs):
        return movo.geometry.RGBDAlignment(
            wild, torch.zeros(1), torch.ones(1), torch.ones(1), torch.eye(6)[None], torch.ones(1, 2)
        )

    monkeypatch.setattr(method, "_align", diverge)
    T = method(collate_pairs(pairs))
    assert torch.equal(T, start.expand(2, 4, 4))
    assert method.events["implausible_alignments"] == 2  # each pair's own alignment
    # with keyframes, the second pair's alignment with the keyframe (frame 0) fails too
    assert method.events["failed_keyframe_alignments"] == (1 if keyframes else 0)


def test_fusion_is_the_information_weighted_mean():
    from movo.vo.direct import _fuse

    a = pose_from_vector(torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64))
    b = pose_from_vector(torch.tensor([[0.02, 0.0, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64))
    eye = torch.eye(6, dtype=torch.float64)[None]
    assert torch.allclose(_fuse(a, eye, b, eye)[0, :3, 3], torch.tensor([0.01, 0, 0], dtype=torch.float64))
    assert torch.allclose(
        _fuse(a, 3 * eye, b, eye)[0, :3, 3], torch.tensor([0.005, 0, 0], dtype=torch.float64)
    )
    assert torch.equal(_fuse(a, 0 * eye, b, eye), b)  # no information: the other estimate
