"""Fine-tunes a shipped model (v2) on the simulated dataset plus frames mined by `cbl mine`, and
exports the result (v3) with the same metadata the pilot reads.

    python training/finetune.py --data DATASET --mined MINED --target angle \\
        --init samples/models/angle_v2.onnx --out out/angle_v3.onnx [--mined-repeat 2]

Start: the weights of the --init ONNX file. Its exporter folded every batch normalisation into
the convolution before it, so the network is rebuilt in that folded form (convolution with
bias, ReLU) and the ONNX initialisers are loaded into it; ONNX Runtime's output of --init and
PyTorch's output of the loaded network are compared on test images before training (the
largest difference is printed and must stay below 1e-4).

Data: the dataset's training corridors less its validation corridors (the same seeded choice as
train.py), plus the mined set's `SPLIT=train` frames **oversampled**: each mined frame is seen
--mined-repeat times an epoch (each time with its own mirror and brightness draw when
--augment). A few mined corridors (--mined-val-corridors, seeded) are held out of training to
validate on. Every epoch is scored on both validation sets; the exported epoch is the one with
the lowest sum of the two validation MAEs (epoch 0, the start, is a candidate too: if no epoch
beats it, the start is exported unchanged and the report says so). The dataset's test corridors
are reported only.

Optimiser as train.py: MAE loss, SGD momentum 0.9, weight decay; a learning rate that is
divided by 5 at --lr-drops. Seeds are fixed; on CPU with the same --threads the run repeats.
"""

import argparse
import json
import math
import random
import time
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper
from torch import nn

from data import CorridorSet, Mixture, labels_sha256, read_rows
from nets import CblNet
from train import evaluate, onnx_vs_torch, pilot_metadata, save_onnx


def folded(model: CblNet) -> CblNet:
    """`model` with every Conv-BatchNorm pair of its backbone as one convolution with bias (the
    form the ONNX exporter writes)."""
    for block in model.backbone:
        conv, _bn, relu = block[0], block[1], block[2]
        fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding, bias=True)
        block[0], block[1] = fused, nn.Identity()
        assert isinstance(relu, nn.ReLU)
    return model


def load_onnx(model: CblNet, path: Path) -> dict:
    """Loads the initialisers of `path` into the folded `model`: named ones (head, fc) by name,
    the exporter's anonymous ones (the folded backbone) in graph order. Returns the metadata."""
    proto = onnx.load(str(path))
    weights = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in proto.graph.initializer}
    state = model.state_dict()
    named = {k: v for k, v in weights.items() if k in state}
    anonymous = [weights[n.input[i]] for n in proto.graph.node if n.op_type == "Conv" for i in (1, 2)
                 if n.input[i] not in state]
    backbone = [k for k in state if k.startswith("backbone.") and k.split(".")[-1] in ("weight", "bias")]
    if len(anonymous) != len(backbone):
        raise SystemExit(f"{path}: {len(anonymous)} unnamed convolution tensors, the network has {len(backbone)}")
    for k, v in zip(backbone, anonymous):
        if state[k].shape != v.shape:
            raise SystemExit(f"{path}: {k} is {tuple(v.shape)} in the file, {tuple(state[k].shape)} in the network")
        named[k] = v
    missing = set(state) - set(named)
    if missing:
        raise SystemExit(f"{path}: no weights for {sorted(missing)}")
    model.load_state_dict(named)
    return {p.key: p.value for p in proto.metadata_props}


def export(model, args, meta_in: dict, report: dict, test_set) -> float:
    meta = pilot_metadata(args.target, args.version, meta_in.get("backbone", "small-16")) | {
        "training_set": f"{args.data} ({report['train_images']} images, labels sha256 {report['train_labels_sha256']}) "
        f"+ mined {args.mined} ({report['mined_images']} frames x {args.mined_repeat}, labels sha256 {report['mined_labels_sha256']})",
        "training": f"fine-tuned from {Path(args.init).name} ({meta_in.get('model_version', '?')}): MAE, SGD momentum 0.9 "
        f"lr {args.lr} weight decay {args.weight_decay}, {report['epochs']} epochs (epoch {report['chosen_epoch']} kept: "
        f"lowest dataset + mined validation MAE), seed {args.seed}{', mirror + brightness augmentation' if args.augment else ''}",
        "test_mae": f"{report['best']['test']['mae']:.6f}",
    }
    return save_onnx(model, args.out, args.target, meta, test_set)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, help="the dataset written by `cbl sim dataset`")
    ap.add_argument("--mined", required=True, type=Path, help="a dataset written by `cbl mine` (its train split)")
    ap.add_argument("--target", required=True, choices=["angle", "distance"])
    ap.add_argument("--init", required=True, type=Path, help="the ONNX model to start from (v2)")
    ap.add_argument("--out", required=True, help="ONNX file to write")
    ap.add_argument("--version", default="", help="model_version metadata (default: file stem)")
    ap.add_argument("--mined-repeat", type=int, default=2, help="how many times an epoch each mined frame is seen")
    ap.add_argument("--mined-val-corridors", type=int, default=4, help="mined corridors held out to validate on")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--lr-drops", default="2", help="comma-separated epochs after which the learning rate is divided by 5")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--val-corridors", type=int, default=6, help="dataset training corridors held out (as train.py)")
    ap.add_argument("--no-augment", dest="augment", action="store_false")
    args = ap.parse_args()
    args.version = args.version or Path(args.out).stem
    torch.manual_seed(args.seed)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.set_num_threads(args.threads)

    t0 = time.time()
    train_corridors = sorted({int(r["corridor"]) for r in read_rows(args.data, args.target, "train")})
    val_corridors = set(random.Random(args.seed).sample(train_corridors, args.val_corridors))
    base = CorridorSet(args.data, args.target, "train", None, args.seed, set(train_corridors) - val_corridors)
    val = CorridorSet(args.data, args.target, "train", None, args.seed, val_corridors)
    test = CorridorSet(args.data, args.target, "test")
    mined_corridors = sorted({int(r["corridor"]) for r in read_rows(args.mined, args.target, "train")})
    mined_val_corridors = set(random.Random(args.seed).sample(mined_corridors, min(args.mined_val_corridors, len(mined_corridors) - 1)))
    mined = CorridorSet(args.mined, args.target, "train", None, args.seed, set(mined_corridors) - mined_val_corridors)
    mined_val = CorridorSet(args.mined, args.target, "train", None, args.seed, mined_val_corridors)
    train = Mixture([(base, 1), (mined, args.mined_repeat)])
    print(f"{len(base)} dataset + {len(mined)} mined x {args.mined_repeat} training images, validation {len(val)} "
          f"dataset + {len(mined_val)} mined (corridors {sorted(mined_val_corridors)}), {len(test)} test; "
          f"loaded in {time.time() - t0:.0f} s", flush=True)

    model = folded(CblNet(meta_backbone(args.init), 0.0))
    meta_in = load_onnx(model, args.init)
    start_diff = onnx_vs_torch(args.init, model, test, batches=2)
    print(f"{args.init.name} loaded: ONNX Runtime vs PyTorch max |diff| {start_diff:.2e}", flush=True)
    if start_diff > 1e-4:
        raise SystemExit(f"{args.init}: the loaded network does not reproduce the file ({start_diff:.2e})")

    unit, scale = ("°", 180 / math.pi) if args.target == "angle" else ("", 1.0)

    def score(epoch, train_mae, lr, seconds):
        entry = {"epoch": epoch, "train_mae": train_mae, "lr": lr, "seconds": seconds,
                 "val": evaluate(model, val)[1], "mined_val": evaluate(model, mined_val)[1], "test": evaluate(model, test)[1]}
        entry["selection"] = entry["val"]["mae"] + entry["mined_val"]["mae"]
        print(f"epoch {epoch:2d}  train MAE {train_mae * scale:.4f}{unit}  val MAE {entry['val']['mae'] * scale:.4f}{unit}  "
              f"mined val MAE {entry['mined_val']['mae'] * scale:.4f}{unit}  test MAE {entry['test']['mae'] * scale:.4f}{unit}  "
              f"lr {lr:.1e}  {seconds:.0f} s", flush=True)
        return entry

    history = [score(0, float("nan"), args.lr, 0.0)]
    best, best_state = history[0], {k: v.clone() for k, v in model.state_dict().items()}
    opt = torch.optim.SGD(model.parameters(), lr=args.lr, momentum=0.9, weight_decay=args.weight_decay)
    drops = {int(e) for e in args.lr_drops.split(",") if e.strip()}
    gen = torch.Generator().manual_seed(args.seed)
    loss_fn = torch.nn.L1Loss()
    for epoch in range(1, args.epochs + 1):
        model.train()
        start, total, n = time.time(), 0.0, 0
        for x, y in train.batches(args.batch, shuffle=True, generator=gen, augment=args.augment):
            loss = loss_fn(model(x).squeeze(1), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(y)
            n += len(y)
        lr = opt.param_groups[0]["lr"]
        if epoch in drops:
            for group in opt.param_groups:
                group["lr"] *= 0.2
        entry = score(epoch, total / n, lr, time.time() - start)
        history.append(entry)
        if entry["selection"] < best["selection"]:
            best, best_state = entry, {k: v.clone() for k, v in model.state_dict().items()}
    model.load_state_dict(best_state)
    report = {
        "target": args.target,
        "init": str(args.init),
        "init_model_version": meta_in.get("model_version", ""),
        "init_onnx_vs_pytorch_max_abs_diff": start_diff,
        "train_images": len(base),
        "train_labels_sha256": labels_sha256(args.data, args.target, "train"),
        "validation_corridors": sorted(val_corridors),
        "mined_images": len(mined),
        "mined_repeat": args.mined_repeat,
        "mined_labels_sha256": labels_sha256(args.mined, args.target, "train"),
        "mined_validation_corridors": sorted(mined_val_corridors),
        "mined_validation_images": len(mined_val),
        "test_images": len(test),
        "epochs": args.epochs,
        "chosen_epoch": best["epoch"],
        "start": history[0],
        "best": best,
        "history": history,
        "seconds": time.time() - t0,
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    if best["epoch"] == 0:
        print("no epoch beat the start on validation: the start is exported unchanged", flush=True)
    report["onnxruntime_vs_pytorch_max_abs_diff"] = export(model, args, meta_in, report, test)
    Path(args.out).with_suffix(".json").write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}: epoch {best['epoch']}, validation MAE {best['val']['mae'] * scale:.4f}{unit} "
          f"(start {history[0]['val']['mae'] * scale:.4f}{unit}), mined validation {best['mined_val']['mae'] * scale:.4f}{unit} "
          f"(start {history[0]['mined_val']['mae'] * scale:.4f}{unit}), test {best['test']['mae'] * scale:.4f}{unit} "
          f"(start {history[0]['test']['mae'] * scale:.4f}{unit}), {report['seconds'] / 60:.1f} min", flush=True)


def meta_backbone(path: Path) -> str:
    proto = onnx.load(str(path), load_external_data=False)
    return {p.key: p.value for p in proto.metadata_props}.get("backbone", "small-16")


if __name__ == "__main__":
    main()
