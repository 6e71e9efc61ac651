"""ResNet-18 (He et al. 2016) with torchvision's module and parameter names.

The module tree mirrors ``torchvision.models.resnet18`` exactly (``conv1``,
``bn1``, ``relu``, ``maxpool``, ``layer1`` .. ``layer4`` of two
:class:`BasicBlock` each, ``downsample.0`` / ``downsample.1`` on the first block
of ``layer2`` .. ``layer4``, ``avgpool``, ``fc``), so a torchvision ImageNet
state dict loads with ``strict=True``: 122 tensors, i.e. 62 parameters (20 conv
weights, 20 BN weight/bias pairs, fc weight and bias) and 60 BN buffers
(running_mean, running_var, num_batches_tracked); files saved before PyTorch
0.4.1 lack the 20 ``num_batches_tracked`` (102 tensors) and load too, as in
PyTorch. See :func:`torchvision_resnet18_shapes`. torchvision itself is not needed.

Inputs are (B, 3, H, W) float tensors normalised with :data:`IMAGENET_MEAN` /
:data:`IMAGENET_STD` (RGB, values in [0, 1] before normalisation).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from bulletrace.files import load_checkpoint_object, verify_checkpoint

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

# (planes, stride of the first block) of layer1 .. layer4.
_STAGES = ((64, 1), (128, 2), (256, 2), (512, 2))


def conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    """3x3 convolution, padding 1, no bias (as in torchvision)."""
    return nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """Two 3x3 conv-BN layers with an identity (or 1x1 conv-BN) shortcut."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = conv3x3(inplanes, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The block's output: two 3×3 convolutions plus the (projected) input."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


def make_layer(inplanes: int, planes: int, stride: int, blocks: int = 2) -> nn.Sequential:
    """One ResNet stage of ``blocks`` BasicBlocks; the first one may downsample."""
    downsample = None
    if stride != 1 or inplanes != planes:
        downsample = nn.Sequential(
            nn.Conv2d(inplanes, planes, kernel_size=1, stride=stride, bias=False), nn.BatchNorm2d(planes)
        )
    layers = [BasicBlock(inplanes, planes, stride, downsample)]
    layers += [BasicBlock(planes, planes) for _ in range(1, blocks)]
    return nn.Sequential(*layers)


def init_resnet_weights(module: nn.Module, generator: torch.Generator | None = None) -> None:
    """Torchvision's ResNet initialisation: Kaiming-normal (fan_out) convs, BN (1, 0).

    Linear layers get PyTorch's default uniform(+-1/sqrt(fan_in)) for weight and bias.
    ``generator`` makes the draw reproducible without touching the global RNG.
    """
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu", generator=generator)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            bound = 1.0 / m.in_features**0.5
            nn.init.uniform_(m.weight, -bound, bound, generator=generator)
            if m.bias is not None:
                nn.init.uniform_(m.bias, -bound, bound, generator=generator)


class ResNet18(nn.Module):
    """ResNet-18 classifier; (B, 3, H, W) normalised RGB -> (B, num_classes) logits."""

    def __init__(self, num_classes: int = 1000, generator: torch.Generator | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1: nn.Sequential
        self.layer2: nn.Sequential
        self.layer3: nn.Sequential
        self.layer4: nn.Sequential
        inplanes = 64
        for i, (planes, stride) in enumerate(_STAGES, start=1):
            setattr(self, f"layer{i}", make_layer(inplanes, planes, stride))
            inplanes = planes
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(512, num_classes)
        init_resnet_weights(self, generator)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, 1000) class scores, as torchvision's ResNet-18."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.fc(torch.flatten(self.avgpool(x), 1))


def resnet18(num_classes: int = 1000, generator: torch.Generator | None = None) -> ResNet18:
    """A freshly initialised ResNet-18 (torchvision layout)."""
    return ResNet18(num_classes, generator)


def torchvision_resnet18_shapes(num_classes: int = 1000) -> dict[str, tuple[int, ...]]:
    """Every state-dict key of torchvision's resnet18 with its tensor shape, built from the architecture.

    122 entries: conv1/bn1, 8 blocks x (conv1, bn1, conv2, bn2), 3 downsample (conv, bn), fc;
    each of the 20 BNs contributes weight, bias, running_mean, running_var and num_batches_tracked
    (shape ()), i.e. 102 entries without the num_batches_tracked.
    """
    shapes: dict[str, tuple[int, ...]] = {}

    def bn(prefix: str, c: int) -> None:
        for k in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"{prefix}.{k}"] = (c,)
        shapes[f"{prefix}.num_batches_tracked"] = ()

    shapes["conv1.weight"] = (64, 3, 7, 7)
    bn("bn1", 64)
    cin = 64
    for i, (planes, stride) in enumerate(_STAGES, start=1):
        for b in range(2):
            p = f"layer{i}.{b}"
            block_in = cin if b == 0 else planes
            shapes[f"{p}.conv1.weight"] = (planes, block_in, 3, 3)
            bn(f"{p}.bn1", planes)
            shapes[f"{p}.conv2.weight"] = (planes, planes, 3, 3)
            bn(f"{p}.bn2", planes)
            if b == 0 and (stride != 1 or cin != planes):
                shapes[f"{p}.downsample.0.weight"] = (planes, cin, 1, 1)
                bn(f"{p}.downsample.1", planes)
        cin = planes
    shapes["fc.weight"] = (num_classes, 512)
    shapes["fc.bias"] = (num_classes,)
    return shapes


def _as_state_dict(path_or_dict: str | Path | Mapping[str, Any]) -> dict[str, torch.Tensor]:
    if isinstance(path_or_dict, (str, Path)):
        sd, where = load_checkpoint_object(path_or_dict, "a ResNet-18 state dict (.pth)")
        if isinstance(sd, Mapping):  # a foreign file (ImageNet weights): no checksum to check, finite weights
            inner = sd.get("state_dict", sd)
            verify_checkpoint({}, where, None, "a ResNet-18 state dict",
                              weights={k: v for k, v in inner.items() if isinstance(v, torch.Tensor)})
    else:
        sd = path_or_dict
    if not isinstance(sd, Mapping):
        raise ValueError(f"expected a state dict (mapping of names to tensors), got {type(sd).__name__}")
    # Common wrappers: {'state_dict': ...} and DataParallel's 'module.' prefix.
    if "state_dict" in sd and isinstance(sd["state_dict"], Mapping):
        sd = sd["state_dict"]
    sd = dict(sd)
    if sd and all(k.startswith("module.") for k in sd):
        sd = {k[len("module."):]: v for k, v in sd.items()}
    return sd


def _fmt(keys: Iterable[str], limit: int = 20) -> str:
    keys = sorted(keys)
    more = f" ... (+{len(keys) - limit} more)" if len(keys) > limit else ""
    return ", ".join(keys[:limit]) + more


def load_torchvision_state_dict(
    model: nn.Module,
    path_or_dict: str | Path | Mapping[str, Any],
    strict: bool = True,
    ignore_prefixes: Iterable[str] = (),
) -> tuple[list[str], list[str]]:
    """Load a torchvision-format state dict (file or mapping) into ``model``.

    Args:
        model: a module with torchvision's names (e.g. :class:`ResNet18`, or an
            encoder holding a subset of its modules).
        path_or_dict: ``.pth`` file of a state dict (``torch.load``-able with
            ``weights_only=True``) or the mapping itself; a ``{'state_dict': ...}``
            wrapper and a ``module.`` prefix on every key are accepted.
        strict: raise when a key of the model is missing from the file or a key of
            the file is not in the model (after ``ignore_prefixes``).
        ignore_prefixes: file keys starting with one of these are dropped first
            (e.g. ``('layer3.', 'layer4.', 'fc.')`` for a truncated encoder).

    Returns:
        (missing keys, unexpected keys); both empty after a strict load.

    Raises:
        KeyError: strict and keys are missing or unexpected (both listed).
        ValueError: a tensor's shape differs from the model's (every mismatch listed).
    """
    sd = _as_state_dict(path_or_dict)
    prefixes = tuple(ignore_prefixes)
    if prefixes:
        sd = {k: v for k, v in sd.items() if not k.startswith(prefixes)}
    own = model.state_dict()
    # PyTorch's BatchNorm fills in a missing num_batches_tracked itself (pre-0.4.1 files lack it).
    missing = sorted(k for k in set(own) - set(sd) if not k.endswith("num_batches_tracked"))
    unexpected = sorted(set(sd) - set(own))
    if strict and (missing or unexpected):
        raise KeyError(
            f"state dict does not match {type(model).__name__}: "
            f"{len(missing)} missing key(s) [{_fmt(missing)}]; {len(unexpected)} unexpected key(s) [{_fmt(unexpected)}]"
        )
    bad = [
        f"{k}: file {tuple(sd[k].shape)} vs model {tuple(own[k].shape)}"
        for k in own
        if k in sd and tuple(torch.as_tensor(sd[k]).shape) != tuple(own[k].shape)
    ]
    if bad:
        raise ValueError(f"state dict shapes do not match {type(model).__name__}: " + "; ".join(bad[:20]))
    model.load_state_dict({k: v for k, v in sd.items() if k in own}, strict=False)
    return missing, unexpected
