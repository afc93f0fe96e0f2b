"""The loaders read cached arrays and label maps from a thread pool; numpy parses each .npy
header with ast.literal_eval, which CPython 3.11 cannot run in two threads at once (CI failed
with "AST constructor recursion depth mismatch"). These reads must never parse concurrently."""

import ast
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from cpast_studio.data import load_cache
from cpast_studio.data.image_io import read_image_size, read_mask


@pytest.fixture
def parses_at_once(monkeypatch):
    """Wrap ast.literal_eval so it records the most parses running at the same time."""
    original = ast.literal_eval
    lock, running, most = threading.Lock(), [0], [0]

    def slow_literal_eval(text):
        with lock:
            running[0] += 1
            most[0] = max(most[0], running[0])
        time.sleep(0.01)  # hold the parse long enough for another thread to try one
        try:
            return original(text)
        finally:
            with lock:
                running[0] -= 1

    monkeypatch.setattr(ast, "literal_eval", slow_literal_eval)
    return most


def _read_in_threads(read, count=16):
    with ThreadPoolExecutor(max_workers=4) as pool:
        return list(pool.map(lambda _: read(), range(count)))


def test_cached_arrays_are_read_one_header_at_a_time(tmp_path, parses_at_once):
    path = tmp_path / "entry.npz"
    load_cache.write_arrays(path, image=np.full((32, 48, 3), 7, np.uint8), gray=np.array(True))
    results = _read_in_threads(lambda: load_cache.read_arrays(path))
    assert all(result["image"].shape == (32, 48, 3) and int(result["image"][0, 0, 0]) == 7 for result in results)
    assert parses_at_once[0] == 1


def test_label_maps_are_read_one_header_at_a_time(tmp_path, parses_at_once):
    path = tmp_path / "labels.npz"
    labels = np.zeros((20, 30), np.int64)
    labels[:5] = 11  # a "person" band to mask out
    np.savez_compressed(path, arr_0=labels)
    masks = _read_in_threads(lambda: read_mask(path, ignored_labels=[11]))
    sizes = _read_in_threads(lambda: read_image_size(path))
    assert all(int(mask.sum()) == 15 * 30 for mask in masks)
    assert set(sizes) == {(30, 20)}
    assert parses_at_once[0] == 1
