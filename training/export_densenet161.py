"""Exports the paper's DenseNet-161 configuration (Table 1: DenseNet-161 features, then
Conv2d(2208, 1024, 1x1), Conv2d(1024, 128, 5x5), Conv2d(128, 16, 1x1), then one fully connected
layer) to ONNX, untrained, so the pilot's latency for it can be measured:

    python training/export_densenet161.py OUT.onnx
    cargo run --release -p pilot --example pilot_bench -- OUT.onnx OUT.onnx 10 3

The file is about 120 MB: it is not committed.
"""

import sys
from pathlib import Path

import onnx
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from data import HEIGHT, MEAN_BGR, STD_BGR, WIDTH  # noqa: E402
from nets import TARGET_MEAN, CblNet, parameter_count  # noqa: E402


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "densenet161_cbl.onnx")
    torch.manual_seed(0)
    model = CblNet("densenet161", TARGET_MEAN["angle"]).eval()
    print(f"DenseNet-161 CBL network: {parameter_count(model) / 1e6:.1f} M parameters, head input {model.flat_features}")
    torch.onnx.export(
        model,
        (torch.zeros(1, 3, HEIGHT, WIDTH),),
        str(out),
        input_names=["image"],
        output_names=["angle"],
        dynamic_axes={"image": {0: "N"}, "angle": {0: "N"}},
        opset_version=17,
        dynamo=False,
    )
    proto = onnx.load(str(out))
    for key, value in {
        "input_width": str(WIDTH),
        "input_height": str(HEIGHT),
        "channel_order": "BGR",
        "mean": ",".join(map(str, MEAN_BGR)),
        "std": ",".join(map(str, STD_BGR)),
        "model_version": "densenet161-untrained",
        "backbone": "densenet161",
    }.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(proto, str(out))
    print(f"wrote {out} ({out.stat().st_size / 1e6:.0f} MB)")


if __name__ == "__main__":
    main()
