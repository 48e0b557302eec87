"""PEBS belief networks: image encoder F, point decoder D, Gaussian-splat renderer R.

Paper §V.B–C, SPEC §7. For one player group ``agent`` ("pursuer" or "evader"):

    (agent, "pixels")  uint8 [.., 3, R, R]  --F-->  (agent, "belief")         float [.., belief_dim]
    (agent, "belief")                        --D-->  (agent, "belief_points")  float [.., N, 2]
                                                     (agent, "belief_weights") float [.., N]
    points, weights                          --R-->  (agent, "belief_image")   float [.., R, R]

The image channels are [free space, own position, contaminated region] with values {0, 1}.
The belief is supervised by ``belief_image_loss(belief_image, pixels[..., 2, :, :])``.

Canvas convention (SPEC §1): points are (x, y) in the unit square; pixel (row i, column j)
has its centre at x = (j + 0.5) / R, y = (i + 0.5) / R, so rows follow y and columns follow x.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn

#: Gaussian standard deviation in pixels at R = 128 (paper §V.C); scaled with R.
SIGMA_PX_AT_128 = 8.0


def _flatten_batch(x: torch.Tensor, event_dims: int) -> tuple[torch.Tensor, torch.Size]:
    """Fold all leading dims of ``x`` into one; returns the folded tensor and the leading shape."""
    batch_shape = x.shape[: x.ndim - event_dims]
    return x.reshape(-1, *x.shape[x.ndim - event_dims :]), batch_shape


class ChannelNorm(nn.Module):
    """Instance norm with a learned scale and shift per channel: ``InstanceNorm2d(channels,
    affine=True)`` (same parameters, ``weight`` and ``bias``, same initialisation), computed as
    a group norm with one group per channel.

    Why not ``InstanceNorm2d``: it runs as a batch norm over a [1, B * C, H, W] view, which
    copies a channels-last input back to NCHW and its gradient again; the CPU group-norm
    kernel keeps channels-last tensors as they are.

    Input and output: [B, C, H, W] float.
    """

    def __init__(self, channels: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.group_norm(x, x.shape[-3], self.weight, self.bias, self.eps)


class BeliefEncoder(nn.Module):
    """CNN F: player image -> belief vector b (paper §V.B, §V.E).

    Four conv layers (``channels`` each, kernel 4, stride 2, padding 1: every layer halves the
    side), each followed by an instance norm with affine parameters (:class:`ChannelNorm`) and
    ReLU, then flatten and one linear layer to ``belief_dim``.

    The convolutions run on channels-last tensors: on the CPU (oneDNN) a forward and backward
    pass of the four layers take about half the time they take on NCHW tensors at R = 64,
    batch 64 (docs/speed.md, Training). The numbers are the NCHW ones up to float rounding.

    Args:
        resolution: canvas side R in pixels (64 and 128 are the presets; any R >= 32 works).
        in_channels: image channels (3: free space, own position, contaminated region).
        belief_dim: size of b.
        channels: conv channels per layer.

    Input: ``pixels`` [.., in_channels, R, R], uint8 or float. Values are occupancies in {0, 1}
    (uint8 is cast, **not** divided by 255), i.e. already in [0, 1].
    Output: b [.., belief_dim] float32 (or the module's dtype).
    """

    def __init__(
        self,
        resolution: int,
        in_channels: int = 3,
        belief_dim: int = 128,
        channels: int = 32,
    ) -> None:
        super().__init__()
        if resolution < 32:  # the last layer's instance norm needs at least 2x2 pixels
            raise ValueError(f"BeliefEncoder needs resolution >= 32 (four stride-2 layers), got {resolution}.")
        self.resolution = resolution
        self.in_channels = in_channels
        layers: list[nn.Module] = []
        c_in = in_channels
        for _ in range(4):
            layers += [
                nn.Conv2d(c_in, channels, kernel_size=4, stride=2, padding=1),
                ChannelNorm(channels),
                nn.ReLU(),
            ]
            c_in = channels
        self.conv = nn.Sequential(*layers)
        side = resolution
        for _ in range(4):  # conv output size: floor((side + 2*1 - 4) / 2) + 1
            side = (side - 2) // 2 + 1
        self.flat_features = channels * side * side
        self.head = nn.Linear(self.flat_features, belief_dim)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        if pixels.shape[-3:] != (self.in_channels, self.resolution, self.resolution):
            raise ValueError(
                f"BeliefEncoder expects images [.., {self.in_channels}, {self.resolution}, "
                f"{self.resolution}], got {tuple(pixels.shape)}; check the env resolution."
            )
        x, batch_shape = _flatten_batch(pixels, 3)
        x = x.to(self.head.weight.dtype)  # uint8 {0, 1} -> float in [0, 1]
        x = self.conv(x.contiguous(memory_format=torch.channels_last))
        x = x.flatten(1)  # in (channel, row, column) order whatever the memory layout
        b = self.head(x)
        return b.reshape(*batch_shape, b.shape[-1])  # reshape, not unflatten: unbatched input has ()


def _halton(n: int, base: int) -> torch.Tensor:
    """First ``n`` terms (from index 1) of the van der Corput sequence in ``base``: evenly spread in (0, 1)."""
    out = []
    for index in range(1, n + 1):
        f, r, k = 1.0, 0.0, index
        while k > 0:
            f /= base
            r += f * (k % base)
            k //= base
        out.append(r)
    return torch.tensor(out)


class PointDecoder(nn.Module):
    """Decoder D: belief -> N weighted points on the canvas (one linear layer, paper §V.E).

    One ``nn.Linear(belief_dim, 3 * N)``; per point: (x, y) = sigmoid(.) in (0, 1)^2 canvas
    coordinates (x along columns, y along rows), and a splat weight
    w = max_weight * sigmoid(.) in (0, max_weight) used by :class:`GaussianSplatRenderer`.

    The bias starts at a Halton layout (x, y in [0.05, 0.95]) with w = max_weight / 2, so the
    points start spread over the canvas rather than piled at its centre; a point far from
    every target pixel gets almost no gradient, so a spread start matters.

    Input: b [.., belief_dim]. Output: (points [.., N, 2], weights [.., N]).
    """

    def __init__(self, belief_dim: int = 128, n_points: int = 32, max_weight: float = 2.0) -> None:
        super().__init__()
        self.n_points = n_points
        self.max_weight = max_weight
        self.linear = nn.Linear(belief_dim, 3 * n_points)
        with torch.no_grad():
            layout = 0.05 + 0.9 * torch.stack([_halton(n_points, 2), _halton(n_points, 3)], -1)
            bias = torch.cat([torch.logit(layout), torch.zeros(n_points, 1)], -1)  # [N, 3]
            self.linear.bias.copy_(bias.flatten())

    def forward(self, belief: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.linear(belief).unflatten(-1, (self.n_points, 3))
        points = torch.sigmoid(out[..., :2])
        weights = self.max_weight * torch.sigmoid(out[..., 2])
        return points, weights


class GaussianSplatRenderer(nn.Module):
    """Renderer R: weighted points -> contamination image in [0, 1] (paper §V.C, eq. 2).

    Each point n is an isotropic Gaussian radial basis function g_n (peak 1) with
    sigma = 8 px at R = 128, scaled with R (so sigma = 1/16 of the canvas side at any R).
    The splats are summed with the weights (paper eq. 2), then squashed:

        s(i, j)     = sum_n w_n * exp(-(y_i - y_n)^2 / 2 sigma^2) * exp(-(x_j - x_n)^2 / 2 sigma^2)
        image(i, j) = 1 - exp(-s(i, j))          (computed as -expm1(-s))

    with x_j = (j + .5) / R, y_i = (i + .5) / R (rows follow y, columns follow x).

    Why this weighting: the sum is separable, so s is one einsum of two [.., N, R] tensors and
    no [.., N, R, R] tensor is ever built. 1 - exp(-s) maps s >= 0 into [0, 1), is smooth and
    strictly increasing everywhere (no clamp, so no dead gradients), and equals the soft union
    1 - prod_n exp(-w_n g_n) of per-point occupancies. Because overlapping splats add up and
    then saturate, neighbouring points merge into one flat plateau near 1, so 32 points can
    cover a large region (half the polygon); with w_n <= 2 an isolated point is above 0.5 out
    to 1.46 sigma. Weights near 0 switch points off, so small regions stay small.

    Args:
        resolution: canvas side R in pixels.
        sigma_px: Gaussian sigma in pixels at this R; default 8 * R / 128.

    Input: points [.., N, 2] (x, y) in canvas units, weights [.., N] >= 0 (None: all 1).
    Output: image [.., R, R] in [0, 1], dtype of ``points``.
    """

    def __init__(self, resolution: int, sigma_px: float | None = None) -> None:
        super().__init__()
        self.resolution = resolution
        self.sigma_px = SIGMA_PX_AT_128 * resolution / 128 if sigma_px is None else sigma_px
        self.sigma = self.sigma_px / resolution  # in canvas units
        centres = (torch.arange(resolution, dtype=torch.float64) + 0.5) / resolution
        self.register_buffer("centres", centres, persistent=False)

    def axis_profiles(self, coordinate: torch.Tensor) -> torch.Tensor:
        """exp(-(c_k - coordinate)^2 / 2 sigma^2) for every pixel centre c_k: [.., N] -> [.., N, R]."""
        d = self.centres.to(coordinate.dtype) - coordinate.unsqueeze(-1)
        return torch.exp(-0.5 * (d / self.sigma) ** 2)

    def density(self, points: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
        """Summed weighted splats s >= 0 before the squash: [.., N, 2], [.., N] -> [.., R, R]."""
        gx = self.axis_profiles(points[..., 0])  # [.., N, R] over columns
        gy = self.axis_profiles(points[..., 1])  # [.., N, R] over rows
        if weights is not None:
            gy = gy * weights.unsqueeze(-1)
        return torch.einsum("...ni,...nj->...ij", gy, gx)

    def forward(self, points: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
        return -torch.expm1(-self.density(points, weights))


def belief_iou(rendered: torch.Tensor, target: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """IoU of ``rendered > threshold`` against the boolean ``target`` mask, per image.

    rendered [.., R, R] float, target [.., R, R] (bool, or {0, 1} of any dtype) -> [..] float.
    Two empty masks give IoU 1.
    """
    predicted = rendered > threshold
    target = target.bool()
    intersection = (predicted & target).sum((-2, -1))
    union = (predicted | target).sum((-2, -1))
    iou = intersection.float() / union.clamp_min(1).float()
    return torch.where(union == 0, torch.ones_like(iou), iou)


def belief_image_loss(rendered: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean per-pixel binary cross-entropy between the rendered belief and I(C_t).

    rendered [.., R, R] in [0, 1]; target [.., R, R] contaminated mask ({0, 1} or bool).
    Returns a scalar.

    Why BCE rather than MSE: the target is a binary mask, and BCE is its Bernoulli
    log-likelihood. With the renderer's 1 - exp(-s) squash, a free pixel costs exactly s
    (a constant push on stray splat mass) and an uncovered contaminated pixel costs
    -log(1 - exp(-s)) ~ -log s, a strong pull, where MSE's pull is bounded: missing a place
    where the opponent may be is the error that matters. Computed in float32 outside autocast
    (BCE is unsafe in half precision).
    """
    with torch.autocast(device_type=rendered.device.type, enabled=False):
        return F.binary_cross_entropy(rendered.float(), target.float())


class FreeSpaceMask(nn.Module):
    """Belief image times the free-space channel I(W): the opponent is never inside a wall.

    Input: image [.., R, R] in [0, 1], pixels [.., 3, R, R] (channel 0 = I(W)).
    Output: image [.., R, R], zero outside W.

    Why: a Gaussian of sigma = 8 px at R = 128 is wider than many corridors (>= 3 px), so
    unmasked splats spill over walls and cap the IoU on complex polygons; the player sees
    I(W) anyway, so masking costs the belief nothing. Measured offline (R = 64, 2,000
    updates, states of random players, unseen 15-20 reflex polygons): held-out IoU 0.36
    unmasked, 0.63 masked.
    """

    def forward(self, image: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
        return image * pixels[..., 0, :, :].to(image.dtype)


def make_belief_module(
    agent: str,
    resolution: int,
    belief_dim: int = 128,
    n_points: int = 32,
    channels: int = 32,
    max_weight: float = 2.0,
    mask_free: bool = True,
) -> TensorDictSequential:
    """Belief pipeline F -> D -> R (-> mask) for one player group, as a TensorDictSequential.

    Reads ``(agent, "pixels")`` [.., 3, R, R] (uint8 {0, 1} or float) and writes
    ``(agent, "belief")`` [.., belief_dim], ``(agent, "belief_points")`` [.., N, 2],
    ``(agent, "belief_weights")`` [.., N] and ``(agent, "belief_image")`` [.., R, R] in [0, 1],
    multiplied by I(W) when ``mask_free`` (:class:`FreeSpaceMask`).
    ``module[0]`` is the encoder alone (for acting, where no image is needed).
    """
    encoder = TensorDictModule(
        BeliefEncoder(resolution, belief_dim=belief_dim, channels=channels),
        in_keys=[(agent, "pixels")],
        out_keys=[(agent, "belief")],
    )
    decoder = TensorDictModule(
        PointDecoder(belief_dim, n_points, max_weight=max_weight),
        in_keys=[(agent, "belief")],
        out_keys=[(agent, "belief_points"), (agent, "belief_weights")],
    )
    renderer = TensorDictModule(
        GaussianSplatRenderer(resolution),
        in_keys=[(agent, "belief_points"), (agent, "belief_weights")],
        out_keys=[(agent, "belief_image")],
    )
    if not mask_free:
        return TensorDictSequential(encoder, decoder, renderer)
    mask = TensorDictModule(
        FreeSpaceMask(), in_keys=[(agent, "belief_image"), (agent, "pixels")], out_keys=[(agent, "belief_image")]
    )
    return TensorDictSequential(encoder, decoder, renderer, mask)
