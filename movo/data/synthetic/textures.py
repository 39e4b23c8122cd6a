"""Procedural textures of the synthetic generator: a seeded bank of periodic, mip-mapped RGB textures.

:class:`TextureBank` makes the textures (periodic random fields with a ``1/f**beta`` spectrum, some with
tile or brick lines) and packs every mip level of every texture into one 6-channel atlas image, so that
a trilinear lookup of any number of points in any textures is one ``grid_sample``. :func:`atlas_grid`
turns texture coordinates and mip levels into that lookup's grid. Nothing here knows about scenes or rays.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["TextureBank", "atlas_grid"]


class TextureBank:
    """A bank of periodic RGB textures with mip-maps, generated deterministically from a seed.

    Each texture is a periodic random field with a ``1/f**beta`` amplitude spectrum (a sum of sinusoids
    with integer frequencies, so it tiles seamlessly), coloured between two random colours, plus a small
    independent per-channel field; every second texture gets a tile/brick grid of darker lines. That gives
    detail at every scale for a flow estimator and no seams.

    Args:
        num_textures: number of textures.
        size: texels per side of level 0, a power of two.
        seed: random seed; the same seed gives the same bank.

    Example:
        >>> bank = TextureBank(num_textures=2, size=64, seed=0)
        >>> bank.levels
        7
    """

    def __init__(self, num_textures: int = 12, size: int = 256, seed: int = 0) -> None:
        if num_textures < 1:
            raise ValueError(f"num_textures must be >= 1, got {num_textures}")
        if size < 4 or size & (size - 1):
            raise ValueError(f"size must be a power of two >= 4, got {size}")
        self.num_textures = num_textures
        self.size = size
        self.levels = int(math.log2(size)) + 1
        gen = torch.Generator().manual_seed(int(seed))
        textures = torch.stack([self._make_texture(i, gen) for i in range(num_textures)])  # T x 3 x S x S
        pyramid = [textures]
        for _ in range(1, self.levels):
            pyramid.append(F.avg_pool2d(pyramid[-1], 2))
        # one atlas image holding every level of every texture: level l in its own band of rows, texture i
        # in its own band of columns at every level (so its column origin does not depend on the level);
        # each tile carries a copy of its last row and column before its first and of its first after its
        # last, so that bilinear sampling of a coordinate wrapped into [-0.5, side - 0.5) never needs the
        # other side of the tile. Channels 3-5 of a level-l texel hold level l + 1 at its centre (bilinear,
        # periodic; the last level holds itself): one bilinear lookup at level l then gives both levels of
        # a trilinear lookup, level l + 1 interpolated through the level-l grid (which rounds off its
        # bilinear kinks between texel centres, a small extra blur)
        heights = [(size >> level) + 2 for level in range(self.levels)]
        atlas = torch.zeros(6, sum(heights), num_textures * (size + 2))
        top = 0
        for level, images in enumerate(pyramid):
            side = size >> level
            if level + 1 < self.levels:  # level l + 1 at the level-l texel centres i / 2 - 1/4
                coarse = pyramid[level + 1]
                coarse = torch.cat([coarse[:, :, -1:], coarse, coarse[:, :, :1]], dim=2)
                coarse = torch.cat([coarse[:, :, :, -1:], coarse, coarse[:, :, :, :1]], dim=3)
                upsampled = F.interpolate(coarse, scale_factor=2, mode="bilinear", align_corners=False)
                images = torch.cat([images, upsampled[:, :, 2 : side + 2, 2 : side + 2]], dim=1)
            else:
                images = torch.cat([images, images], dim=1)
            wrapped = torch.cat([images[:, :, -1:], images, images[:, :, :1]], dim=2)
            wrapped = torch.cat([wrapped[:, :, :, -1:], wrapped, wrapped[:, :, :, :1]], dim=3)
            for i in range(num_textures):  # T x 6 x (side + 2) x (side + 2) tiles
                left = i * (size + 2)
                atlas[:, top : top + side + 2, left : left + side + 2] = wrapped[i]
            top += side + 2
        self.atlas = atlas[None].contiguous(memory_format=torch.channels_last)  # 1 x 6 x Ha x Wa

    def _make_texture(self, index: int, gen: torch.Generator) -> torch.Tensor:
        size = self.size
        freq_y = torch.fft.fftfreq(size, d=1.0 / size).abs()
        freq_x = torch.fft.rfftfreq(size, d=1.0 / size)
        radius = torch.sqrt(freq_y[:, None] ** 2 + freq_x[None, :] ** 2)
        beta = 0.6 + 0.5 * torch.rand((), generator=gen).item()
        amplitude = torch.where(radius > 0, radius.clamp(min=1.0) ** -beta, torch.zeros_like(radius))

        def field(channels: int) -> torch.Tensor:
            phase = torch.rand(channels, *radius.shape, generator=gen) * (2 * math.pi)
            magnitude = amplitude * torch.randn(channels, *radius.shape, generator=gen).abs()
            noise = torch.fft.irfft2(torch.polar(magnitude, phase), s=(size, size))
            return noise / noise.std(dim=(-2, -1), keepdim=True).clamp(min=1e-12)

        luminance = field(1)  # 1 x S x S, unit variance
        colour_a = 0.25 + 0.6 * torch.rand(3, 1, 1, generator=gen)
        colour_b = 0.25 + 0.6 * torch.rand(3, 1, 1, generator=gen)
        mix = torch.sigmoid(1.5 * luminance)
        image = colour_a * mix + colour_b * (1 - mix) + 0.05 * field(3)
        image = image + 0.08 * luminance
        if index % 2 == 1:  # tiles or bricks: straight dark lines, periodic by construction
            cells = int(2 ** torch.randint(1, 4, (), generator=gen).item())
            step = size // cells
            coords = torch.arange(size)
            rows = (coords % step) < max(1, step // 16)
            shift = (coords // step % 2 * (step // 2))[:, None] if index % 4 == 1 else 0
            cols = ((coords[None, :] + shift) % step) < max(1, step // 16)
            image = torch.where(rows[:, None] | cols, image * 0.55, image)
        return image.clamp(0.0, 1.0).float()

    def sample(
        self, texture: torch.Tensor, u: torch.Tensor, v: torch.Tensor, level: torch.Tensor
    ) -> torch.Tensor:
        """Trilinear, wrapping lookup.

        Args:
            texture: (P,) or (B, P) texture index (integer values, any dtype).
            u: (P,) or (B, P) float texture coordinate along the columns, in level-0 texels.
            v: (P,) or (B, P) float texture coordinate along the rows, in level-0 texels.
            level: (P,) or (B, P) float mip level (0 = full resolution); clamped to the available levels.

        Returns:
            (3, P) or (B, 3, P) RGB in [0, 1]: a batch comes out channels second, as images do.
        """
        if u.dim() == 1:
            return self.sample(texture[None], u[None], v[None], level[None])[0]
        grid, frac = atlas_grid(texture, u, v, level, *self.grid_constants())
        colour = self.lookup(grid)
        return torch.lerp(colour[:, :3], colour[:, 3:], frac.unsqueeze(1))

    def grid_constants(self) -> tuple[int, int, float, float]:
        """Texels per side, levels, and the scales from atlas pixels to ``grid_sample``'s [-1, 1]."""
        _, _, atlas_height, atlas_width = self.atlas.shape
        return self.size, self.levels, 2.0 / (atlas_width - 1), 2.0 / (atlas_height - 1)

    def lookup(self, grid: torch.Tensor) -> torch.Tensor:
        """Bilinear lookup of the 6-channel atlas at (B, P, 2) ``grid_sample`` coordinates (from
        :func:`atlas_grid`): (B, 6, P), level l in channels 0-2 and level l + 1 in channels 3-5."""
        # one batch entry per row of points, all reading the one atlas (expanded, not copied)
        atlas = self.atlas.expand(grid.shape[0], -1, -1, -1)
        colour = F.grid_sample(atlas, grid.unsqueeze(1), mode="bilinear", align_corners=True)
        return colour.view(grid.shape[0], 6, -1)


def atlas_grid(
    texture: torch.Tensor,
    u: torch.Tensor,
    v: torch.Tensor,
    level: torch.Tensor,
    size: int,
    levels: int,
    to_x: float,
    to_y: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Atlas coordinates of a trilinear lookup (see :meth:`TextureBank.sample`).

    Args:
        texture: (B, P) texture index (integer values, float dtype).
        u: (B, P) texture coordinate along the columns, in level-0 texels (any value: it wraps); the
            function may overwrite its wrapped copy, not ``u`` itself.
        v: (B, P) likewise along the rows.
        level: (B, P) mip level, clamped to ``[0, levels - 1]``.
        size, levels, to_x, to_y: the bank's :meth:`TextureBank.grid_constants`.

    Returns:
        The (B, P, 2) ``grid_sample`` grid of level floor(l) (for :meth:`TextureBank.lookup`) and the
        (B, P) fraction of level l + 1 to blend in.
    """
    level = level.clamp(0.0, levels - 1.0)
    base = level.floor()
    frac = level - base
    # level-0 coordinates wrapped into [0, size) once; at level l the texel centres sit at integer + 0.5
    # level-l texels, so the level-l coordinate u 2**-l - 0.5 lies in [-0.5, side - 0.5), inside the
    # tile and its copies. Atlas column of level-l texel 0 of texture i: i (size + 2) + 1; atlas row:
    # top[l] + 1 with top[l] = sum over j < l of (size / 2**j + 2) = 2 size (1 - 2**-l) + 2 l (exact)
    u = u - torch.floor(u * (1.0 / size)).mul_(size)  # (remainder is slower)
    v = v - torch.floor(v * (1.0 / size)).mul_(size)
    scale = torch.exp2(base.neg())
    column = torch.mul(texture, (size + 2) * to_x).add_(0.5 * to_x - 1.0)  # i (size + 2) + 0.5
    row = torch.mul(base, 2.0 * to_y).add_((2.0 * size + 0.5) * to_y - 1.0)  # top[l] + 0.5 + 2 size 2**-l
    grid_x = torch.addcmul(column, u.mul_(to_x), scale)
    grid_y = torch.addcmul(row, v.mul_(to_y).sub_(2.0 * size * to_y), scale)
    return torch.stack([grid_x, grid_y], dim=-1), frac
