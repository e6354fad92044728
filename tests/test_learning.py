"""The learner: executed-head loss, rotation relabelling, dense = patch scores, determinism."""

import math

import cv2
import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from selfsup_grasp.core.angles import angle_bin
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learners.pinto_gupta.graspnet import CONV_CHUNK, GraspNet, executed_head_loss, load_alexnet_convs
from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy
from selfsup_grasp.perception.patches import distinct_patches, extract_patch, patches

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out


def test_loss_touches_only_the_executed_head():
    torch.manual_seed(0)
    net = GraspNet("small").eval()  # no dropout: one deterministic pass
    x = torch.rand(1, 3, 48, 48)
    executed = 7
    loss = executed_head_loss(net(x), torch.tensor([executed]), torch.tensor([1.0]))
    loss.backward()
    grad = net.fc8.weight.grad
    assert grad[executed].abs().sum() > 0
    others = [b for b in range(18) if b != executed]
    assert torch.count_nonzero(grad[others]) == 0 and torch.count_nonzero(net.fc8.bias.grad[others]) == 0


def bar_image(theta: float, size: int = 200) -> np.ndarray:
    """A white bar on black along world angle theta (image v points to world -y)."""
    image = np.zeros((size, size, 3), np.uint8)
    c = (size - 1) / 2
    d = np.array([math.cos(theta), -math.sin(theta)]) * 60
    ends = [tuple(np.round([c - d[0], c - d[1]]).astype(int)), tuple(np.round([c + d[0], c + d[1]]).astype(int))]
    cv2.line(image, *ends, (255, 255, 255), 5)
    return image


def bar_angle(patch: np.ndarray) -> float:
    """World angle of the bar in a patch, from the principal axis of its bright pixels."""
    rows, cols = np.nonzero(patch[..., 0] > 128)
    pts = np.c_[cols - cols.mean(), -(rows - rows.mean())]  # to world axes: x right, y up
    _, vectors = np.linalg.eigh(pts.T @ pts)
    x, y = vectors[:, -1]
    return math.atan2(y, x) % math.pi


@pytest.mark.parametrize("theta, turn", [(0.2, 0.5), (1.0, 2.0), (2.8, 1.3), (0.7, 4.0)])
def test_rotation_augmentation_relabels_the_angle(theta, turn):
    image = bar_image(theta)
    assert bar_angle(extract_patch(image, 99.5, 99.5, 150, 64)) == pytest.approx(theta, abs=0.03)
    rotated = extract_patch(image, 99.5, 99.5, 150, 64, rotation=turn)
    relabelled = (theta + turn) % math.pi
    got = bar_angle(rotated)
    assert min(abs(got - relabelled), math.pi - abs(got - relabelled)) < 0.04
    assert angle_bin(got + 1e-9) in {angle_bin(relabelled), (angle_bin(relabelled) + 1) % 18,
                                     (angle_bin(relabelled) - 1) % 18}


@pytest.mark.parametrize("preset", ["small", "medium", "paper"])
def test_dense_mode_matches_patch_mode(preset):
    torch.manual_seed(1)
    net = GraspNet(preset).eval()
    rng = np.random.default_rng(0)
    size = 480 if preset == "paper" else 160
    rgb = cv2.GaussianBlur(rng.integers(0, 255, (size, size + 40, 3), dtype=np.uint8), (5, 5), 0)
    with torch.no_grad():  # make the scores vary: a random net's fc8 is tiny
        net.fc8.weight.mul_(300)
    policy = CnnPolicy(net, patch_px=net.preset.input_px * 1.37)
    centres, dense = policy.dense_map(rgb)
    pick = rng.choice(len(centres), 6, replace=False)
    patch_scores = policy.score_patches(rgb, centres[pick])
    assert dense.std() > 1e-3
    assert np.abs(patch_scores - dense[pick]).max() < 2e-3


@pytest.mark.parametrize("preset", ["small", "medium"])
def test_the_fast_inference_path_gives_forwards_bits(preset):
    """uint8 patches by the table lookup and the strided max-pools give exactly `forward` of
    pixels / 255 in the layout the policy had (channels last); `patches` gives `extract_patch`'s,
    repeated (centre, turn) pairs among them."""
    torch.manual_seed(2)
    net = GraspNet(preset).eval()
    rng = np.random.default_rng(3)
    image = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), (5, 5), 0)
    centres, turns = rng.uniform(-5, 165, (40, 2)), rng.uniform(-3.2, 3.2, 40)
    centres, turns = np.r_[centres, centres[:9]], np.r_[turns, turns[:5], -turns[5:9]]  # a repeat is cropped once
    batch = patches(image, centres, 57.3, net.preset.input_px, turns)
    one_by_one = [extract_patch(image, u, v, 57.3, net.preset.input_px, r) for (u, v), r in zip(centres, turns)]
    assert np.array_equal(batch, np.stack(one_by_one))
    px = net.preset.input_px
    assert patches(image, np.zeros((0, 2)), 57.3, px).shape == (0, px, px, 3)  # none asked, none made
    with torch.inference_mode():
        slow = net(torch.from_numpy(batch).permute(0, 3, 1, 2).float().div_(255.0))
        assert torch.equal(net.logits_of_pixels(batch), slow)
        distinct, inverse = distinct_patches(image, centres, 57.3, net.preset.input_px, turns)
        assert len(distinct) == 44 and np.array_equal(distinct[inverse], batch)
        assert torch.equal(net.logits_of_pixels(distinct, inverse), slow)  # convolved once, the fc on all 49
        each_seven = torch.cat([net(torch.from_numpy(part).permute(0, 3, 1, 2).float().div_(255.0))
                                for part in np.split(batch, 7)])
        assert torch.equal(net.logits_of_pixels(distinct, inverse, batch=7), each_seven)
        one_patch = distinct[:1]
        alone = net(torch.from_numpy(np.repeat(one_patch, 3, axis=0)).permute(0, 3, 1, 2).float().div_(255.0))
        assert torch.equal(net.logits_of_pixels(one_patch, np.zeros(3, np.intp)), alone)
        pool, x = net.features[2], torch.randn(5, 12, 23, 22)
        assert isinstance(pool, torch.nn.MaxPool2d) and torch.equal(pool(x), torch.nn.functional.max_pool2d(x, 3, 2))


def test_patches_convolved_in_chunks_give_the_same_bits():
    """Scoring convolves `CONV_CHUNK` patches at a time (issue 49: 2.8x faster): the same bits
    as one pass over all of them."""
    torch.manual_seed(4)
    net = GraspNet("small").eval()
    pixels = np.random.default_rng(5).integers(0, 255, (CONV_CHUNK * 2 + 37, 48, 48, 3), dtype=np.uint8)
    with torch.inference_mode():
        whole = net(torch.from_numpy(pixels).permute(0, 3, 1, 2).float().div_(255.0))
        assert torch.equal(net.logits_of_pixels(pixels), whole)


@pytest.mark.parametrize("heads, precision, tolerance, lattice", [
    ("shared", "float32", 2e-3, None), ("shared", "bfloat16", 2e-2, None), ("shared", "float32", 2e-3, 2),
    ("18", "float32", 2e-3, None), ("18", "bfloat16", 2e-2, None)])
def test_dense_maps_score_the_patches(heads, precision, tolerance, lattice):
    """Dense mode: each crop's lattice centre scores as its patch does (the shared head's turned
    to each bin, the 18 heads' unturned), points between lattice centres read the maps, and the
    decision lies in the region; refined points score exactly on their own patches."""
    torch.manual_seed(6)
    net = GraspNet("small", heads=heads).eval()
    with torch.no_grad():  # scores that vary, not saturated
        net.fc8.weight.mul_(10)
    rng = np.random.default_rng(7)
    image = cv2.GaussianBlur(rng.integers(0, 255, (150, 200, 3), dtype=np.uint8), (5, 5), 0)
    region = np.zeros(image.shape[:2], bool)
    region[50:90, 70:140] = True
    policy = CnnPolicy(net, patch_px=64.6, mode="dense", precision=precision, lattice=lattice)
    policy.reset(0)
    maps = policy.turned_maps(image, region)
    lattice = maps.centres().reshape(len(maps.crops), -1, 2)
    assert maps.probabilities.std() > 1e-3 and len(maps.crops) == (18 if heads == "shared" else 1)
    lattice = np.broadcast_to(lattice, (18, *lattice.shape[1:]))
    for b in (0, 4, 11):
        pick = lattice[b][rng.choice(lattice.shape[1], 8, replace=False)]
        exact = policy.score_patches(image, pick, np.array([b]))[:, 0]
        assert np.abs(maps.scores(pick)[:, b] - exact).max() < tolerance
    between = lattice[3][:2].mean(axis=0, keepdims=True)  # halfway to the next lattice point
    assert np.min(maps.scores(lattice[3][:2])[:, 3]) - 1e-6 <= maps.scores(between)[0, 3] \
        <= np.max(maps.scores(lattice[3][:2])[:, 3]) + 1e-6
    centres, scores = policy.candidates(region, image)
    u, v = np.round(centres).astype(int).T
    assert len(centres) > (100 if heads == "shared" else 50) and region[v, u].all()
    assert scores.shape == (len(centres), 18)
    policy.refine_lattice = True  # the 16 best (centre, bin) pairs: 8 points half a step away each
    policy.reset(0)
    more, more_scores = policy.candidates(region, image)
    assert np.array_equal(more[:len(centres)], centres) and 16 < len(more) - len(centres) <= 128
    added, added_scores = more[len(centres):], more_scores[len(centres):]
    own = np.argmax(added_scores - policy._maps.scores(added) != 0, axis=1)  # the bin scored on its patch
    exact = np.array([policy.score_patches(image, c[None], np.array([b]))[0, 0] for c, b in zip(added[:6], own[:6])])
    assert np.abs(added_scores[np.arange(6), own[:6]] - exact).max() < 1e-5


def test_alexnet_state_dict_loads_from_a_local_file(tmp_path):
    net = GraspNet("paper")
    convs = [m for m in net.features if isinstance(m, torch.nn.Conv2d)]
    state, positions = {}, [0, 3, 6, 8, 10]  # torchvision's layer indices
    for pos, conv in zip(positions, convs):
        state[f"features.{pos}.weight"] = torch.full_like(conv.weight, 0.5)
        state[f"features.{pos}.bias"] = torch.zeros_like(conv.bias)
    state["classifier.1.weight"] = torch.zeros(4096, 9216)
    path = tmp_path / "alexnet.safetensors"  # torchvision's state dict as a user saves it with safetensors
    save_file(state, str(path))
    assert load_alexnet_convs(net, str(path)) == 5
    assert torch.all(convs[2].weight == 0.5)
    with pytest.raises(ValueError, match="use --preset paper"):
        load_alexnet_convs(GraspNet("small"), str(path))
    torch.save(state, tmp_path / "alexnet.pth")  # torchvision's own file is a pickle: refused, with the way out
    with pytest.raises(ConfigError, match="alexnet.pth: this AlexNet weights file is in the old pickle.*convert-model"):
        load_alexnet_convs(net, str(tmp_path / "alexnet.pth"))


def test_heuristic_finds_the_smallest_width_axis():
    from selfsup_grasp.learners.pinto_gupta.baselines import heuristic_axis
    mask = np.zeros((100, 100), bool)
    c = 49.5
    for t in np.linspace(-30, 30, 400):  # a 60 x 10 px bar along world angle 30 deg
        for s in np.linspace(-5, 5, 40):
            a = math.radians(30)
            u = c + t * math.cos(a) - s * math.sin(a)
            v = c - (t * math.sin(a) + s * math.cos(a))
            mask[int(round(v)), int(round(u))] = True
    axis, width = heuristic_axis(mask, 50, 50, metres_per_px=0.001)
    assert axis == pytest.approx(math.radians(120), abs=0.05)  # across the bar
    assert width == pytest.approx(0.011, abs=0.003)
    assert heuristic_axis(mask, 5, 5, 0.001) is None


KEPT_MEMORY_SCORES = """
import hashlib, sys
import numpy as np, torch
from selfsup_grasp.core.memory import keep_freed_memory
from selfsup_grasp.learners.pinto_gupta.graspnet import GraspNet
print(keep_freed_memory() if sys.argv[1] == "kept" else "default")
torch.manual_seed(2)
net = GraspNet("small").eval()
pixels = np.random.default_rng(3).integers(0, 256, (400, 48, 48, 3), dtype=np.uint8)
with torch.inference_mode():
    digests = {hashlib.sha256(net.logits_of_pixels(pixels).numpy().tobytes()).hexdigest() for _ in range(2)}
print(*digests)
"""


def test_kept_freed_memory_changes_no_score():
    """The command's process and its workers keep freed memory for reuse (`core.memory`): the
    net's pass over 400 patches, repeated as a policy repeats it, gives the bits of a process
    that does not."""
    import subprocess
    import sys

    kept, default = (subprocess.run([sys.executable, "-c", KEPT_MEMORY_SCORES, mode], capture_output=True, text=True,
                                    check=True).stdout.split() for mode in ("kept", "default"))
    assert kept[0] == "True" and default[0] == "default"
    assert len(kept) == 2 and kept[1:] == default[1:]
