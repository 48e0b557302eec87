"""Belief encoder, point decoder, Gaussian-splat renderer, IoU and image loss (pebs.modules.belief)."""

import pytest
import torch
from tensordict import TensorDict

from pebs.modules.belief import (
    BeliefEncoder,
    GaussianSplatRenderer,
    PointDecoder,
    belief_image_loss,
    belief_iou,
    make_belief_module,
)

AGENT = "evader"


def _pixel_centres(resolution: int, dtype=torch.float64) -> torch.Tensor:
    return (torch.arange(resolution, dtype=dtype) + 0.5) / resolution


def _dense_render(renderer: GaussianSplatRenderer, points, weights) -> torch.Tensor:
    """Reference: builds the full [.., N, R, R] stack of splats (what the renderer avoids)."""
    c = _pixel_centres(renderer.resolution, points.dtype)
    y, x = torch.meshgrid(c, c, indexing="ij")  # y[i, j] = row centre, x[i, j] = column centre
    dx = x - points[..., 0, None, None]
    dy = y - points[..., 1, None, None]
    splats = torch.exp(-(dx**2 + dy**2) / (2 * renderer.sigma**2))  # [.., N, R, R]
    return 1 - torch.exp(-(weights[..., None, None] * splats).sum(-3))


# ---------------------------------------------------------------- encoder and pipeline


@pytest.mark.parametrize("resolution", [64, 128])
@pytest.mark.parametrize("batch", [(2,), (2, 3)])
def test_encoder_shapes(resolution, batch):
    encoder = BeliefEncoder(resolution, belief_dim=128, channels=8)
    pixels = torch.randint(0, 2, (*batch, 3, resolution, resolution), dtype=torch.uint8)
    assert encoder(pixels).shape == (*batch, 128)


def test_encoder_uint8_equals_float_and_batch_dims_are_independent():
    torch.manual_seed(0)
    encoder = BeliefEncoder(64, belief_dim=32, channels=8)
    pixels = torch.randint(0, 2, (2, 3, 3, 64, 64), dtype=torch.uint8)
    from_uint8 = encoder(pixels)
    torch.testing.assert_close(from_uint8, encoder(pixels.float()))
    # [B, T] input equals the flattened [B * T] input, image by image
    torch.testing.assert_close(from_uint8.flatten(0, 1), encoder(pixels.flatten(0, 1)))
    torch.testing.assert_close(from_uint8[1, 2], encoder(pixels[1, 2]))


def test_encoder_equals_an_nchw_instance_norm_reference():
    """The channels-last encoder with ChannelNorm computes what conv + InstanceNorm2d(affine)
    + ReLU compute on NCHW tensors, values and gradients; the parameter names are the
    InstanceNorm2d ones, so checkpoints of either load into the other."""
    torch.manual_seed(0)
    encoder = BeliefEncoder(64, belief_dim=16, channels=8)
    layers = []
    for k in range(4):
        layers += [
            torch.nn.Conv2d(3 if k == 0 else 8, 8, 4, stride=2, padding=1),
            torch.nn.InstanceNorm2d(8, affine=True),
            torch.nn.ReLU(),
        ]
    reference = torch.nn.ModuleDict({"conv": torch.nn.Sequential(*layers), "head": torch.nn.Linear(8 * 4 * 4, 16)})
    reference.load_state_dict(encoder.state_dict())  # strict: the same keys
    with torch.no_grad():  # a trained-looking affine part, not the ones / zeros it starts with
        for norm in (m for m in encoder.conv if not isinstance(m, (torch.nn.Conv2d, torch.nn.ReLU))):
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.uniform_(-0.5, 0.5)
    reference.load_state_dict(encoder.state_dict())
    pixels = torch.randint(0, 2, (5, 3, 64, 64), dtype=torch.uint8)
    out = encoder(pixels)
    expected = reference["head"](reference["conv"](pixels.float()).flatten(1))
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
    out.square().sum().backward()
    expected.square().sum().backward()
    for (name, a), b in zip(encoder.named_parameters(), reference.parameters()):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-4, atol=1e-5, msg=name)


def test_encoder_rejects_a_wrong_resolution_with_a_clear_message():
    encoder = BeliefEncoder(64, channels=8)
    with pytest.raises(ValueError, match="resolution"):
        encoder(torch.zeros(1, 3, 128, 128, dtype=torch.uint8))


@pytest.mark.parametrize("resolution", [64, 128])
@pytest.mark.parametrize("batch", [(2,), (2, 2)])
def test_belief_module_keys_and_shapes(resolution, batch):
    module = make_belief_module(AGENT, resolution, belief_dim=128, n_points=32, channels=8)
    pixels = torch.randint(0, 2, (*batch, 3, resolution, resolution), dtype=torch.uint8)
    td = TensorDict({AGENT: TensorDict({"pixels": pixels}, batch)}, batch)
    module(td)
    assert td[AGENT, "belief"].shape == (*batch, 128)
    assert td[AGENT, "belief_points"].shape == (*batch, 32, 2)
    assert td[AGENT, "belief_weights"].shape == (*batch, 32)
    image = td[AGENT, "belief_image"]
    assert image.shape == (*batch, resolution, resolution)
    assert image.dtype == torch.float32
    assert image.min() >= 0 and image.max() <= 1
    assert module.out_keys == [
        (AGENT, "belief"),
        (AGENT, "belief_points"),
        (AGENT, "belief_weights"),
        (AGENT, "belief_image"),
    ]
    assert module[0].out_keys == [(AGENT, "belief")]  # the encoder alone, for acting


def test_free_space_mask_zeroes_walls_and_keeps_the_free_space():
    torch.manual_seed(0)
    masked = make_belief_module(AGENT, 64, belief_dim=16, channels=4)
    plain = make_belief_module(AGENT, 64, belief_dim=16, channels=4, mask_free=False)
    plain.load_state_dict(masked.state_dict())
    pixels = torch.randint(0, 2, (3, 3, 64, 64), dtype=torch.uint8)
    td = TensorDict({AGENT: TensorDict({"pixels": pixels}, [3])}, [3])
    with torch.no_grad():
        a = masked(td.clone())[AGENT, "belief_image"]
        b = plain(td.clone())[AGENT, "belief_image"]
    free = pixels[:, 0].bool()
    assert (a[~free] == 0).all()
    assert torch.equal(a[free], b[free])
    assert (b[~free] > 0).any()  # the splats do spill over walls unmasked


def test_decoder_ranges_and_spread_initial_layout():
    decoder = PointDecoder(belief_dim=16, n_points=32, max_weight=2.0)
    points, weights = decoder(torch.randn(5, 4, 16) * 10)
    assert points.shape == (5, 4, 32, 2) and weights.shape == (5, 4, 32)
    assert (points >= 0).all() and (points <= 1).all()
    assert (weights >= 0).all() and (weights <= 2).all()
    start, _ = decoder(torch.zeros(16))
    distances = torch.cdist(start, start) + torch.eye(32)
    assert distances.min() > 0.05  # spread over the canvas, not piled up
    assert len(list(decoder.children())) == 1  # one linear layer


# ---------------------------------------------------------------- renderer


def test_renderer_sigma_scales_with_resolution():
    assert GaussianSplatRenderer(128).sigma_px == 8.0
    assert GaussianSplatRenderer(64).sigma_px == 4.0
    assert GaussianSplatRenderer(64).sigma == GaussianSplatRenderer(128).sigma == 1 / 16


def test_renderer_gradcheck_float64():
    torch.manual_seed(0)
    renderer = GaussianSplatRenderer(8, sigma_px=1.5)
    points = torch.rand(2, 3, 2, dtype=torch.float64, requires_grad=True)
    weights = torch.rand(2, 3, dtype=torch.float64, requires_grad=True) * 2
    assert torch.autograd.gradcheck(renderer, (points, weights))
    assert torch.autograd.gradgradcheck(renderer, (points, weights))


@pytest.mark.parametrize("resolution,sigma_px", [(8, 1.5), (16, None)])
def test_separable_renderer_equals_dense_reference(resolution, sigma_px):
    torch.manual_seed(1)
    renderer = GaussianSplatRenderer(resolution, sigma_px=sigma_px)
    points = torch.rand(3, 2, 5, 2, dtype=torch.float64)
    weights = torch.rand(3, 2, 5, dtype=torch.float64) * 2
    torch.testing.assert_close(renderer(points, weights), _dense_render(renderer, points, weights), rtol=0, atol=1e-13)
    # no weights means all weights 1
    torch.testing.assert_close(renderer(points), renderer(points, torch.ones(3, 2, 5, dtype=torch.float64)))


def test_renderer_output_stays_in_unit_interval():
    renderer = GaussianSplatRenderer(32)
    points = torch.cat([torch.rand(4, 16, 2), torch.full((4, 16, 2), 0.5)], 1)  # half piled up
    for scale in (0.0, 1e-3, 1.0, 100.0):
        image = renderer(points, torch.full((4, 32), scale))
        assert image.min() >= 0 and image.max() <= 1
    assert renderer(points, torch.zeros(4, 32)).abs().max() == 0


@pytest.mark.parametrize("row,col", [(2, 5), (6, 1), (0, 7)])
def test_point_at_a_pixel_centre_peaks_there(row, col):
    """x follows columns, y follows rows: a point at ((col + .5) / R, (row + .5) / R)."""
    resolution = 8
    renderer = GaussianSplatRenderer(resolution, sigma_px=1.0)
    point = torch.tensor([[(col + 0.5) / resolution, (row + 0.5) / resolution]])
    image = renderer(point)
    assert divmod(int(image.argmax()), resolution) == (row, col)
    assert image[row, col] == pytest.approx(1 - torch.exp(torch.tensor(-1.0)).item())


def test_far_points_switch_off_with_zero_weight():
    renderer = GaussianSplatRenderer(16)
    points = torch.tensor([[0.2, 0.2], [0.8, 0.8]])
    image = renderer(points, torch.tensor([1.0, 0.0]))
    assert image[3, 3] > 0.5 and image[12, 12] < 1e-6


# ---------------------------------------------------------------- IoU and loss


def test_belief_iou_on_hand_made_masks():
    target = torch.zeros(4, 4, dtype=torch.bool)
    target[:2, :] = True  # 8 pixels
    half = torch.zeros(4, 4)
    half[:2, :2] = 0.9  # 4 pixels, all inside the target
    overlap = torch.zeros(4, 4)
    overlap[1:3, :] = 0.7  # 8 pixels, 4 of them in the target
    rendered = torch.stack([target.float(), half, overlap, 1 - target.float(), torch.full((4, 4), 0.5)])
    iou = belief_iou(rendered, target.expand(5, 4, 4))
    torch.testing.assert_close(iou, torch.tensor([1.0, 0.5, 4 / 12, 0.0, 0.0]))
    # both empty -> 1; threshold is strict and adjustable; {0, 1} uint8 targets work
    empty = torch.zeros(2, 3, 4, 4)
    torch.testing.assert_close(belief_iou(empty, empty.bool()), torch.ones(2, 3))
    assert belief_iou(half, target.to(torch.uint8), threshold=0.95) == 0.0


def test_belief_image_loss_is_mean_binary_cross_entropy():
    torch.manual_seed(0)
    rendered = torch.rand(2, 3, 8, 8)
    target = torch.rand(2, 3, 8, 8) > 0.5
    expected = -(target * rendered.log() + (~target) * (1 - rendered).log()).mean()
    torch.testing.assert_close(belief_image_loss(rendered, target), expected)
    assert belief_image_loss(target.float(), target) == 0


@pytest.mark.slow  # an optimisation
def test_encoder_decoder_renderer_fit_a_rectangle():
    """A few Adam steps on one fixed image: the rendered belief matches its contaminated channel."""
    torch.manual_seed(0)
    resolution = 32
    c = _pixel_centres(resolution, torch.float32)
    y, x = torch.meshgrid(c, c, indexing="ij")
    free = (x > 0.05) & (x < 0.95) & (y > 0.05) & (y < 0.95)
    own = (x - 0.8) ** 2 + (y - 0.2) ** 2 < 0.05**2
    contaminated = (x > 0.15) & (x < 0.6) & (y > 0.3) & (y < 0.85)  # wider than tall: x is columns
    pixels = torch.stack([free, own, contaminated]).to(torch.uint8)[None]
    module = make_belief_module(AGENT, resolution, belief_dim=32, channels=16)
    td = TensorDict({AGENT: TensorDict({"pixels": pixels}, [1])}, [1])
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-3)
    losses = []
    for _ in range(80):
        image = module(td.clone())[AGENT, "belief_image"]
        loss = belief_image_loss(image, contaminated[None])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    image = module(td.clone())[AGENT, "belief_image"].detach()
    assert losses[-1] < 0.3 * losses[0]
    assert belief_iou(image, contaminated[None]).item() > 0.8


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_belief_module_runs_on_cuda():
    module = make_belief_module(AGENT, 64, channels=8).cuda()
    pixels = torch.randint(0, 2, (2, 3, 3, 64, 64), dtype=torch.uint8, device="cuda")
    td = TensorDict({AGENT: TensorDict({"pixels": pixels}, [2, 3])}, [2, 3], device="cuda")
    image = module(td)[AGENT, "belief_image"]
    loss = belief_image_loss(image, pixels[..., 2, :, :])
    loss.backward()
    assert image.device.type == "cuda" and torch.isfinite(loss)
