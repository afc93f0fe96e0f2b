"""Choosing images by name: the train/eval split and the user's gray/color overrides."""

from __future__ import annotations

from typing import List, Optional, Sequence

import numpy as np

from cpast_studio.utils.errors import CpastUserError


def check_names_exist(names: Sequence[str], model_names: Sequence[str], option: str, source: str) -> None:
    """Every name given in a config list must be an image of the model (catches typos)."""
    unknown = sorted(set(names) - set(model_names))
    if unknown:
        examples = ", ".join(list(model_names)[:3])
        raise CpastUserError(f"{source}: {option} names images not in the COLMAP model: {', '.join(unknown)} (names look like: {examples}).")


def eval_positions(model_names: Sequence[str], eval_image_names: Sequence[str], eval_every_n: int, source: str) -> np.ndarray:
    """Positions (into model_names) of the eval images, sorted: the named ones if any, else
    every n-th image starting with the first (nerfstudio's interval split), else none."""
    if eval_image_names:
        check_names_exist(eval_image_names, model_names, "eval_image_names", source)
        wanted = set(eval_image_names)
        return np.array([i for i, name in enumerate(model_names) if name in wanted], dtype=np.int64)
    if eval_every_n < 0 or eval_every_n == 1:
        raise CpastUserError(f"{source}: eval_every_n must be 0 (no eval images) or at least 2, got {eval_every_n}.")
    if eval_every_n == 0:
        return np.zeros(0, dtype=np.int64)
    return np.arange(0, len(model_names), eval_every_n, dtype=np.int64)


def train_subset_positions(model_names: Sequence[str], train_image_names: Sequence[str], source: str) -> Optional[np.ndarray]:
    """Positions of the images named for training, or None (all non-eval images train)."""
    if not train_image_names:
        return None
    check_names_exist(train_image_names, model_names, "train_image_names", source)
    wanted = set(train_image_names)
    return np.array([i for i, name in enumerate(model_names) if name in wanted], dtype=np.int64)


def split_positions(num_images: int, eval_indices: np.ndarray, split: str, source: str, train_subset: Optional[np.ndarray] = None) -> np.ndarray:
    """Positions of the images of `split`. With no eval images, 'val' and 'test' get the first
    training image, so evaluation code still has one view to render (its metrics are then
    training-view metrics). `train_subset` restricts training to those positions."""
    is_eval = np.zeros(num_images, dtype=bool)
    is_eval[eval_indices] = True
    is_train = ~is_eval
    if train_subset is not None:
        is_train &= np.isin(np.arange(num_images), train_subset)
    train = np.flatnonzero(is_train)
    if len(train) == 0:
        raise CpastUserError(f"{source}: every image is an eval image; leave some for training.")
    if split == "train":
        return train
    if split not in ("val", "test"):
        raise CpastUserError(f"{source}: unknown split {split!r} (train, val or test).")
    return np.flatnonzero(is_eval) if is_eval.any() else train[:1]


def gray_flags_with_overrides(
    detected: Sequence[bool], model_names: Sequence[str], gray_names: Sequence[str], color_names: Sequence[str], source: str
) -> List[bool]:
    """Detected flags, with the user's gray_image_names / color_image_names forced."""
    check_names_exist(gray_names, model_names, "gray_image_names", source)
    check_names_exist(color_names, model_names, "color_image_names", source)
    both = sorted(set(gray_names) & set(color_names))
    if both:
        raise CpastUserError(f"{source}: images listed in both gray_image_names and color_image_names: {', '.join(both)}.")
    flags = list(detected)
    for position, name in enumerate(model_names):
        if name in gray_names:
            flags[position] = True
        elif name in color_names:
            flags[position] = False
    return flags


def subset_of_train(train: np.ndarray, is_gray: np.ndarray, count: int, rng: np.random.Generator, source: str) -> np.ndarray:
    """`count` of the training positions `train`, drawn at random, with at least one color photo
    (is_gray [num_images] False) when the training photos have one; sorted."""
    if count > len(train):
        raise CpastUserError(f"{source}: train_subset {count} is more than the {len(train)} training images.")
    order = rng.permutation(train)
    chosen = order[:count]
    color = order[~is_gray[order]]
    if len(color) and not np.any(~is_gray[chosen]):
        chosen[-1] = color[0]  # the paper's regimes keep a color photo for the color loss
    return np.sort(chosen)


def turned_gray(train: np.ndarray, is_gray: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """round(fraction x the color ones) of the training positions `train`, drawn at random, to be
    read as luminance only; below fraction 1 at least one color photo stays. Sorted."""
    color = train[~is_gray[train]]
    count = int(round(fraction * len(color)))
    if fraction < 1.0:
        count = min(count, len(color) - 1)
    return np.sort(rng.permutation(color)[:max(count, 0)])
