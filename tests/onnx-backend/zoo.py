#!/usr/bin/env python3
"""Exports the networks people bring as CBL regressors and writes them as backend cases.

    zoo.py OUT_DIR            (needs torch, torchvision, onnxruntime: not in the test venv)

Each network of torchvision (ResNet-18, DenseNet-121, MobileNetV2, MobileNetV3-Small,
EfficientNet-B0, SqueezeNet 1.1, ShuffleNetV2, Inception v3's blocks through GoogLeNet, VGG-11)
and a small vision transformer, with random weights (seeded) and a one-value head, is exported
by `torch.onnx.export` (TorchScript exporter, opset 17) for a 1×3×180×320 frame, the camera's
size, as a user exports theirs; its reference output is ONNX Runtime's. The case layout is
generate.py's, so `onnx_backend OUT_DIR --only light` runs them through the exact engine at
rtol 1e-3 / atol 1e-6 (the engines differ in summation order, never in what they compute).
"""

import json
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime
import torch
import torchvision
from onnx import numpy_helper


class TinyViT(torch.nn.Module):
    """A small vision transformer: 20×20 patches, a class token, 4 layers of 4 heads."""

    def __init__(self, dim=96, layers=4, heads=4):
        super().__init__()
        self.patch = torch.nn.Conv2d(3, dim, 20, 20)
        self.cls = torch.nn.Parameter(torch.randn(1, 1, dim) * 0.02)
        self.pos = torch.nn.Parameter(torch.randn(1, 1 + 9 * 16, dim) * 0.02)
        layer = torch.nn.TransformerEncoderLayer(dim, heads, dim * 2, dropout=0.0,
                                                 activation="gelu", batch_first=True,
                                                 norm_first=True)
        self.encoder = torch.nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = torch.nn.LayerNorm(dim)
        self.head = torch.nn.Linear(dim, 1)

    def forward(self, x):
        x = self.patch(x).flatten(2).transpose(1, 2)
        x = torch.cat([self.cls.expand(x.shape[0], -1, -1), x], dim=1) + self.pos
        x = self.encoder(x)
        return self.head(self.norm(x[:, 0]))


def networks():
    tv = torchvision.models
    yield "resnet18", tv.resnet18(num_classes=1)
    yield "densenet121", tv.densenet121(num_classes=1)
    yield "mobilenet_v2", tv.mobilenet_v2(num_classes=1)
    yield "mobilenet_v3_small", tv.mobilenet_v3_small(num_classes=1)
    yield "efficientnet_b0", tv.efficientnet_b0(num_classes=1)
    yield "squeezenet1_1", tv.squeezenet1_1(num_classes=1)
    yield "shufflenet_v2_x1_0", tv.shufflenet_v2_x1_0(num_classes=1)
    yield "googlenet", tv.googlenet(num_classes=1, aux_logits=False, init_weights=True)
    vgg = tv.vgg11_bn(num_classes=1)
    # Its 7×7 adaptive pooling does not export for a 180×320 frame: pooled to 1×1 instead.
    vgg.avgpool = torch.nn.AdaptiveAvgPool2d(1)
    vgg.classifier = torch.nn.Linear(512, 1)
    yield "vgg11_bn", vgg
    yield "tiny_vit", TinyViT()


def exercised(net):
    """Random batch-norm statistics and a unit-scale head, so that no network's output is ~0
    (torchvision's initialisation makes some heads output 1e-12, which any engine matches)."""
    g = torch.Generator().manual_seed(2)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.uniform_(0.5, 1.5, generator=g)
                m.bias.normal_(0.0, 0.1, generator=g)
                m.running_mean.normal_(0.0, 0.1, generator=g)
                m.running_var.uniform_(0.5, 1.5, generator=g)
        heads = [m for m in net.modules() if isinstance(m, torch.nn.Linear) and m.out_features == 1]
        for m in heads:
            m.weight.normal_(0.0, 1.0 / m.in_features ** 0.5, generator=g)
    return net


def main() -> int:
    out = Path(sys.argv[1])
    torch.manual_seed(0)
    frame = torch.rand(1, 3, 180, 320, generator=torch.Generator().manual_seed(1))
    for name, net in networks():
        net = exercised(net).eval()
        case = out / "light" / f"test_zoo_{name}"
        (case / "test_data_set_0").mkdir(parents=True, exist_ok=True)
        path = case / "model.onnx"
        torch.onnx.export(net, (frame,), str(path), opset_version=17, dynamo=False,
                          input_names=["image"], output_names=["angle"])
        model = onnx.load(str(path))
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        (want,) = session.run(None, {"image": frame.numpy()})
        (case / "test_data_set_0" / "input_0.pb").write_bytes(
            numpy_helper.from_array(frame.numpy(), "image").SerializeToString())
        (case / "test_data_set_0" / "output_0.pb").write_bytes(
            numpy_helper.from_array(want, "angle").SerializeToString())
        (case / "case.json").write_text(json.dumps({"rtol": 1e-3, "atol": 1e-6,
                                                    "kind": "light"}) + "\n")
        ops = sorted({n.op_type for n in model.graph.node})
        print(f"{name}: {path.stat().st_size >> 20} MiB, {ops}", file=sys.stderr)
    (out / "node").mkdir(exist_ok=True)
    (out / "onnx-version").write_text(onnx.__version__ + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
