"""The renderer's parts: labels of hits, ray grids, the slab test, the sensor model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from movo.data.synthetic.raycast import FAR, cast_rays, decode_label, encode_label, ray_grid
from movo.data.synthetic.render import render_views
from movo.data.synthetic.scene import indoor_scene
from movo.data.synthetic.sensor import BRIGHTNESS, DEPTH_NOISE, frame_generator, sensor_depth, sensor_image
from movo.data.synthetic.textures import TextureBank


def test_labels_round_trip_exactly_for_every_face_of_many_surfaces():
    # every face code of surfaces up to 2**20 (labels exact in float32): a decode that rounds instead of
    # flooring gives faces 3-5 to the next surface, one that forgets the face gives 0 for all
    surface = torch.arange(0.0, 2.0**20, 37.0).repeat_interleave(6)
    face = torch.arange(6.0).repeat(surface.numel() // 6)
    label = encode_label(surface, face)
    assert torch.equal(label, surface * 6 + face)
    decoded_surface, decoded_face = decode_label(label)
    assert torch.equal(decoded_surface, surface)
    assert torch.equal(decoded_face, face)


def test_convention_ray_grid_matches_a_float64_transcription():
    K = torch.tensor([[31.7, 0.0, 20.3], [0.0, 29.1, 11.9], [0.0, 0.0, 1.0]])
    rays = ray_grid(24, 40, K)
    k = K.double()
    v, u = torch.meshgrid(torch.arange(24.0).double(), torch.arange(40.0).double(), indexing="ij")
    x, y = (u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1]
    expected = torch.stack([x, y, 1 / torch.sqrt(x**2 + y**2 + 1)]).float()
    torch.testing.assert_close(rays, expected, rtol=0, atol=1e-7)


def test_ray_grid_refuses_a_skewed_camera_matrix():
    with pytest.raises(ValueError, match="camera_matrix"):
        ray_grid(4, 4, torch.tensor([[10.0, 1.0, 2.0], [0.0, 10.0, 2.0], [0.0, 0.0, 1.0]]))


def _room():
    scene = indoor_scene(np.random.default_rng(0), TextureBank(2, 16, seed=0))
    K = torch.tensor([[20.0, 0.0, 15.5], [0.0, 20.0, 11.5], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[1, 3] = -0.8  # 0.8 m above the floor, at the room centre, looking along +z
    return scene, K, T


def test_cast_rays_labels_the_faces_rays_hit():
    # from the room centre looking along +z, the centre ray leaves the room through its +z wall (face
    # code 2 * 2 + 1 of surface 2, the room) unless furniture stands in front of it; the floor is face
    # 2 * 1 + 1 (local y > 0 is down, the floor), the ceiling 2 * 1 + 0
    scene, K, T = _room()
    rays = ray_grid(24, 32, K)
    best, label, _ = cast_rays(scene, T[None], K, rays, [0.0])
    surface, face = decode_label(label[0])
    assert bool((best < FAR).all())  # inside a room every ray hits
    bottom, top = face[-1][surface[-1] == 2], face[0][surface[0] == 2]
    assert bottom.numel() and bool((bottom == 3).all()), bottom
    assert top.numel() and bool((top == 2).all()), top
    centre = surface[11:13, 15:17] == 2
    assert bool((face[11:13, 15:17][centre] == 5).all())


def test_render_views_refuses_rays_of_another_size():
    scene, K, T = _room()
    with pytest.raises(ValueError, match="rays"):
        render_views(scene, T[None], K, (24, 32), rays=ray_grid(24, 30, K))


def test_sensor_model_is_a_copy_without_noise_and_repeatable_with_it():
    depth = torch.linspace(0.5, 20.0, 16 * 24).view(1, 16, 24)
    exact = sensor_depth(depth, frame_generator([0, 1, 2], 3, DEPTH_NOISE))
    assert torch.equal(exact, depth) and exact.data_ptr() != depth.data_ptr()
    noisy = sensor_depth(depth, frame_generator([0, 1, 2], 3, DEPTH_NOISE), noise=0.01, holes=0.3)
    again = sensor_depth(depth, frame_generator([0, 1, 2], 3, DEPTH_NOISE), noise=0.01, holes=0.3)
    other = sensor_depth(depth, frame_generator([0, 1, 2], 4, DEPTH_NOISE), noise=0.01, holes=0.3)
    assert torch.equal(noisy, again) and not torch.equal(noisy, other)
    # holes are whole 4x4 blocks
    blocks = (noisy == 0).view(4, 4, 6, 4).permute(0, 2, 1, 3).reshape(24, 16)
    assert bool((blocks.all(1) | ~blocks.any(1)).all()) and 0 < int(blocks.all(1).sum()) < 24
    image = torch.full((3, 4, 4), 0.5)
    assert torch.equal(sensor_image(image, frame_generator([0], 0, BRIGHTNESS)), image)
    changed = sensor_image(image, frame_generator([0], 0, BRIGHTNESS), brightness=0.3)
    assert not torch.equal(changed, image) and bool((changed == changed[0, 0, 0]).all())
