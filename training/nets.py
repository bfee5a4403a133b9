"""The paper's network shape (Table 1): a backbone whose last layers are replaced by the
"augmented" convolution layers (1x1, 5x5, 1x1), then one fully connected layer to one output.

Backbones:
  small-16, small-32  a compact strided CNN (base width 16 or 32), stride 32 like the paper's
                      backbones, sized for training on 2 CPU cores; the augmented head is scaled
                      down with it (channels 256-64-16 instead of 1024-128-16)
  densenet161         torchvision's DenseNet-161 features (2208 channels) with the paper's head
                      Conv2d(2208, 1024, 1x1), Conv2d(1024, 128, 5x5), Conv2d(128, 16, 1x1)
Weights start from scratch: no pretrained weights can be fetched here.
"""

import math

import torch
from torch import nn

from data import HEIGHT, WIDTH


def conv_bn_relu(cin, cout, k, stride):
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def small_backbone(width: int) -> tuple[nn.Module, int]:
    w = width
    layers = nn.Sequential(
        conv_bn_relu(3, w, 5, 4),  # 80 x 45
        conv_bn_relu(w, 2 * w, 3, 2),  # 40 x 23
        conv_bn_relu(2 * w, 2 * w, 3, 1),
        conv_bn_relu(2 * w, 4 * w, 3, 2),  # 20 x 12
        conv_bn_relu(4 * w, 4 * w, 3, 1),
        conv_bn_relu(4 * w, 8 * w, 3, 2),  # 10 x 6
        conv_bn_relu(8 * w, 8 * w, 3, 1),
    )
    return layers, 8 * w


def densenet161_backbone() -> tuple[nn.Module, int]:
    from torchvision.models import densenet161

    features = densenet161(weights=None).features
    return nn.Sequential(features, nn.ReLU(inplace=True)), 2208


class CblNet(nn.Module):
    """Backbone -> augmented convolutions (1x1, 5x5, 1x1) -> flatten -> one linear output."""

    def __init__(self, backbone: str, target_mean: float):
        super().__init__()
        if backbone == "densenet161":
            self.backbone, channels = densenet161_backbone()
            head = (1024, 128, 16)
        elif backbone.startswith("small-"):
            self.backbone, channels = small_backbone(int(backbone.split("-")[1]))
            head = (256, 64, 16)
        else:
            raise ValueError(f"unknown backbone {backbone!r}")
        self.head = nn.Sequential(
            nn.Conv2d(channels, head[0], 1),
            nn.ReLU(inplace=True),
            nn.Conv2d(head[0], head[1], 5),
            nn.ReLU(inplace=True),
            nn.Conv2d(head[1], head[2], 1),
            nn.ReLU(inplace=True),
        )
        with torch.no_grad():
            flat = self.head(self.backbone(torch.zeros(1, 3, HEIGHT, WIDTH))).numel()
        self.fc = nn.Linear(flat, 1)
        self.flat_features = flat
        self._init_added_layers(target_mean)

    def _init_added_layers(self, target_mean: float):
        # The added layers: He (Kaiming) normal weights and zero biases for the convolutions; the
        # output layer starts near zero with its bias at the target's mean, so training starts
        # from the constant baseline.
        for m in self.head.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.fc.weight, std=1e-3)
        nn.init.constant_(self.fc.bias, target_mean)

    def forward(self, x):
        return self.fc(torch.flatten(self.head(self.backbone(x)), 1))


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


TARGET_MEAN = {"angle": math.pi / 2, "distance": 0.5}
