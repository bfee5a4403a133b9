"""Reading a dataset written by `cbl sim dataset`, preprocessed exactly as the pilot does.

docs/CONVENTIONS.md: resize to 320x180 (the simulator renders that size already), channels in BGR
order, scaled to [0, 1], then (x - mean) / std per channel with the ImageNet statistics in BGR
order, NCHW float32. The Rust pilot computes the same values (pilot/src/preprocess.rs; tested
against NumPy to 1e-6).
"""

import csv
import hashlib
import math
from pathlib import Path

import numpy as np
import torch
from PIL import Image

MEAN_BGR = (0.406, 0.456, 0.485)
STD_BGR = (0.225, 0.224, 0.229)
WIDTH, HEIGHT = 320, 180

SUBSET_OF_TARGET = {"angle": "translation", "distance": "rotation"}
LABEL_COLUMN = {"angle": "angle_rad", "distance": "distance"}


def split_dir(root: Path, target: str, split: str) -> Path:
    return root / SUBSET_OF_TARGET[target] / split


def read_rows(root: Path, target: str, split: str):
    with open(split_dir(root, target, split) / "labels.csv", newline="") as f:
        return list(csv.DictReader(f))


def labels_sha256(root: Path, target: str, split: str) -> str:
    return hashlib.sha256((split_dir(root, target, split) / "labels.csv").read_bytes()).hexdigest()


def load_uint8(path: Path) -> np.ndarray:
    """HxWx3 uint8 in BGR order at the network's size."""
    image = Image.open(path).convert("RGB")
    if image.size != (WIDTH, HEIGHT):
        image = image.resize((WIDTH, HEIGHT), Image.BILINEAR)
    return np.asarray(image, dtype=np.uint8)[..., ::-1]


def normalise(batch_uint8: torch.Tensor, gain: torch.Tensor | None = None) -> torch.Tensor:
    """N x H x W x 3 uint8 (BGR) -> N x 3 x H x W float32, normalised; `gain` (N) scales the
    brightness of each image before normalisation (augmentation)."""
    x = batch_uint8.permute(0, 3, 1, 2).float() / 255.0
    if gain is not None:
        x = (x * gain.view(-1, 1, 1, 1)).clamp(0.0, 1.0)
    mean = torch.tensor(MEAN_BGR).view(1, 3, 1, 1)
    std = torch.tensor(STD_BGR).view(1, 3, 1, 1)
    return (x - mean) / std


class CorridorSet:
    """Every image of one split in memory as uint8 (about 170 KiB per image), with labels."""

    def __init__(
        self,
        root: Path,
        target: str,
        split: str,
        limit: int | None = None,
        seed: int = 0,
        corridors: set[int] | None = None,
    ):
        self.target = target
        rows = read_rows(root, target, split)
        if corridors is not None:
            rows = [r for r in rows if int(r["corridor"]) in corridors]
        if limit is not None and limit < len(rows):
            order = np.random.default_rng(seed).permutation(len(rows))[:limit]
            rows = [rows[i] for i in sorted(order)]
        self.rows = rows
        images = split_dir(root, target, split) / "images"
        self.images = torch.from_numpy(np.stack([load_uint8(images / r["file"]) for r in rows]))
        self.labels = torch.tensor([float(r[LABEL_COLUMN[target]]) for r in rows], dtype=torch.float32)
        self.corridors = sorted({int(r["corridor"]) for r in rows})

    def __len__(self):
        return len(self.rows)

    def batches(self, batch_size: int, shuffle: bool, generator: torch.Generator | None = None, augment: bool = False):
        """Batches of (normalised images, labels). With `augment`, half the images are mirrored
        left-right with their labels mirrored exactly (theta -> pi - theta, d -> 1 - d: the
        camera's y and yaw change sign) and every image's brightness is scaled by 0.7-1.3."""
        order = torch.randperm(len(self), generator=generator) if shuffle else torch.arange(len(self))
        for start in range(0, len(self), batch_size):
            idx = order[start : start + batch_size]
            images, labels = self.images[idx], self.labels[idx].clone()
            gain = None
            if augment:
                flip = torch.rand(len(idx), generator=generator) < 0.5
                images = images.clone()
                images[flip] = images[flip].flip(dims=[2])
                mirrored = math.pi - labels if self.target == "angle" else 1.0 - labels
                labels = torch.where(flip, mirrored, labels)
                gain = 0.7 + 0.6 * torch.rand(len(idx), generator=generator)
            yield normalise(images, gain), labels


class Mixture:
    """Several sets as one training set, each repeated a whole number of times per epoch
    (oversampling: a set repeated k times is seen k times an epoch, each time with its own
    augmentation draw). Batches are gathered from the sets' own tensors: nothing is copied
    beyond one batch."""

    def __init__(self, parts: list[tuple["CorridorSet", int]]):
        self.parts = [(s, k) for s, k in parts if k > 0 and len(s) > 0]
        self.target = self.parts[0][0].target
        which, index = [], []
        for i, (s, k) in enumerate(self.parts):
            which += [i] * (len(s) * k)
            index += list(range(len(s))) * k
        self.which = torch.tensor(which)
        self.index = torch.tensor(index)

    def __len__(self):
        return len(self.which)

    def batches(self, batch_size: int, shuffle: bool, generator: torch.Generator | None = None, augment: bool = False):
        """As CorridorSet.batches, over every part."""
        order = torch.randperm(len(self), generator=generator) if shuffle else torch.arange(len(self))
        for start in range(0, len(self), batch_size):
            pick = order[start : start + batch_size]
            images, labels = [], []
            for i, (s, _) in enumerate(self.parts):
                idx = self.index[pick[self.which[pick] == i]]
                images.append(s.images[idx])
                labels.append(s.labels[idx])
            images, labels = torch.cat(images), torch.cat(labels)
            gain = None
            if augment:
                flip = torch.rand(len(labels), generator=generator) < 0.5
                images[flip] = images[flip].flip(dims=[2])
                mirrored = math.pi - labels if self.target == "angle" else 1.0 - labels
                labels = torch.where(flip, mirrored, labels)
                gain = 0.7 + 0.6 * torch.rand(len(labels), generator=generator)
            yield normalise(images, gain), labels
