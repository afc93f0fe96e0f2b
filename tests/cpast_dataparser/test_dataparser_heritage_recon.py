"""The COLMAP dataparser on a Heritage-Recon scene folder (the generated one of tests/conftest.py):
the layout found from its files, the tsv's split by file name, the scene sphere of config.yaml,
masks from the semantic maps' labels, bad or partial files, and the paper's input regimes."""

import csv
import json
import shutil

import numpy as np
import pytest
import yaml

from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_dataparser.image_selection import subset_of_train, turned_gray
from cpast_studio.data.image_dataset import load_split_images
from cpast_studio.utils.errors import CpastUserError

RAY_MASK_IDS = (12, 20, 127, 116)  # person, car, bicycle, minibike in ADE20K's order


def outputs(data, split="train", **options):
    return ColmapDataParserConfig(data=data, **options).setup().get_dataparser_outputs(split)


def tsv_rows(scene):
    with open(scene / "theater.tsv", newline="", encoding="utf-8") as file:
        return list(csv.DictReader(file, delimiter="\t"))


@pytest.fixture
def scene_copy(heritage_scene, tmp_path):
    """A copy to break, without the ground truths (the dataparser does not read them)."""
    return shutil.copytree(heritage_scene, tmp_path / "scene", ignore=shutil.ignore_patterns("theater.ply", "gt_mesh.ply"))


def test_layout_found_from_the_files_and_split_by_file_name(heritage_scene, capsys):
    rows = tsv_rows(heritage_scene)
    train = outputs(heritage_scene)
    evaluation = outputs(heritage_scene, "test")
    selection = train.metadata["image_selection"]
    left_out = json.loads((heritage_scene / "scene.json").read_text(encoding="utf-8"))["heritage_recon_left_out"]

    assert sorted(p.name for p in train.image_filenames) == sorted(r["filename"] for r in rows if r["split"] == "train")
    assert [p.name for p in evaluation.image_filenames] == [r["filename"] for r in rows if r["split"] == "test"]
    assert all(p.parent == heritage_scene / "dense" / "images" for p in train.image_filenames)
    assert selection["layout"] == "heritage-recon" and selection["left_out"] == [left_out]
    out = capsys.readouterr().out
    assert "1 image(s) of the model are not in the tsv, left out" in out and "4 training and 1 eval images" in out


def test_colmap_layout_forced_ignores_the_tsv(heritage_scene):
    train = outputs(heritage_scene, layout="colmap", images_path="dense/images")
    assert len(train.image_filenames) == 6 and train.metadata["image_selection"]["layout"] == "colmap"
    assert all(mask is None for mask in train.mask_filenames)


def test_scene_sphere_is_config_yamls(heritage_scene):
    config = yaml.safe_load((heritage_scene / "config.yaml").read_text())
    train = outputs(heritage_scene)
    assert train.world_to_normalized(np.array([config["origin"]])) == pytest.approx(np.zeros((1, 3)), abs=1e-9)
    assert train.dataparser_scale == pytest.approx(1 / config["radius"])
    assert outputs(heritage_scene, scene_radius=50.0).dataparser_scale == pytest.approx(1 / 50.0)  # by hand wins


def test_semantic_maps_mask_the_ray_mask_labels(heritage_scene):
    """The loaded photos keep exactly the pixels not labelled person, car, bicycle or minibike."""
    masked_somewhere = False
    for split in ("train", "test"):
        split_outputs = outputs(heritage_scene, split)
        assert split_outputs.mask_ignored_labels == RAY_MASK_IDS
        for name, image, mask_path in zip(split_outputs.image_filenames, load_split_images(split_outputs, split), split_outputs.mask_filenames):
            assert mask_path == heritage_scene / "semantic_maps" / f"{name.name.split('.')[0]}.npz"
            labels = np.load(mask_path)["arr_0"]
            assert image.num_masked == np.isin(labels, RAY_MASK_IDS).sum()  # photos below max_image_size: not resized
            masked_somewhere |= image.num_masked > 0
    assert masked_somewhere

    train = outputs(heritage_scene)

    sky = load_split_images(outputs(heritage_scene, mask_labels=["sky"]), "train")
    assert all(image.num_masked == (np.load(path)["arr_0"] == 2).sum() for image, path in zip(sky, train.mask_filenames))
    assert all(mask is None for mask in outputs(heritage_scene, mask_labels=[]).mask_filenames)


@pytest.mark.parametrize("breakage, problem", [
    (lambda s: (s / "config.yaml").unlink(), "config.yaml: not found"),
    (lambda s: shutil.copy(s / "theater.tsv", s / "other.tsv"), "exactly one <scene>.tsv"),
    (lambda s: (s / "theater.tsv").write_text("name\tsplit\nimg_000.jpg\ttrain\n"), "needs tab-separated columns filename and split"),
    (lambda s: (s / "theater.tsv").write_text("filename\tid\tsplit\tdataset\nimg_000.jpg\t0\tval\ttheater\n"), "line 2: needs a filename and a split of train or test"),
    (lambda s: (s / "theater.tsv").write_text("filename\tsplit\nnot_there.jpg\ttrain\n"), "none of its filenames is an image of the model"),
    (lambda s: (s / "config.yaml").write_text("{origin: [0, 0], radius: 2}"), "origin must be 3 finite numbers"),
    (lambda s: np.savez_compressed(s / "semantic_maps" / "img_002.npz", np.zeros((10, 50), np.int64)), "semantic map is 50x10 pixels"),
    (lambda s: (s / "semantic_maps" / "img_002.npz").write_bytes(b"not a zip"), "not a label map"),
])
def test_bad_or_partial_files_name_the_file(scene_copy, breakage, problem):
    breakage(scene_copy)
    with pytest.raises(CpastUserError, match=problem):
        outputs(scene_copy)


def test_unknown_mask_label_and_forced_layout_without_its_files(heritage_scene, tmp_path):
    with pytest.raises(CpastUserError, match="'persons' is not an ADE20K class"):
        outputs(heritage_scene, mask_labels=["persons"])
    workspace = shutil.copytree(heritage_scene / "dense", tmp_path / "workspace")
    with pytest.raises(CpastUserError, match="exactly one <scene>.tsv"):
        outputs(workspace, layout="heritage-recon")


def test_missing_semantic_maps_warn_and_mask_nothing_there(scene_copy, capsys):
    shutil.rmtree(scene_copy / "semantic_maps")
    train = outputs(scene_copy)
    assert all(mask is None for mask in train.mask_filenames)
    assert "semantic_maps: not found, so nothing is masked in 5 of 5 photos" in capsys.readouterr().err


def test_train_subset_and_gray_fraction_draw_with_their_seed(heritage_scene):
    """The paper's regimes on the 4 training photos (all color): 2 of them, and of those round(0.5 x 2)
    read as gray; the same seed draws the same names, and the record says which."""
    first = outputs(heritage_scene, train_subset=2, gray_fraction=0.5, selection_seed=3)
    again = outputs(heritage_scene, train_subset=2, gray_fraction=0.5, selection_seed=3)
    selection = first.metadata["image_selection"]
    assert len(first.image_filenames) == 2 and [p.name for p in again.image_filenames] == selection["train"]
    assert first.metadata["is_gray"].tolist().count(True) == 1 == len(selection["turned_gray"])
    assert selection["gray"] == selection["turned_gray"] and set(selection["gray"]) <= set(selection["train"])
    draws = {tuple(outputs(heritage_scene, train_subset=2, selection_seed=seed).metadata["image_selection"]["train"]) for seed in range(6)}
    assert len(draws) > 1
    assert outputs(heritage_scene, gray_fraction=0.9).metadata["is_gray"].tolist().count(False) == 1  # 0.9 x 4, one kept
    assert outputs(heritage_scene, gray_fraction=1.0).metadata["is_gray"].all()
    assert not outputs(heritage_scene, "test", gray_fraction=1.0).metadata["is_gray"].any()  # eval photos stay as they are
    with pytest.raises(CpastUserError, match="train_subset 5 is more than the 4 training images"):
        outputs(heritage_scene, train_subset=5)
    with pytest.raises(CpastUserError, match="gray_fraction must be in"):
        outputs(heritage_scene, gray_fraction=1.5)


def test_a_subset_keeps_a_color_photo_when_there_is_one():
    is_gray = np.ones(40, dtype=bool)
    is_gray[[7, 31]] = False
    train = np.arange(2, 40)
    for seed in range(20):
        chosen = subset_of_train(train, is_gray, 3, np.random.default_rng(seed), "test")
        assert len(set(chosen.tolist())) == 3 and set(chosen.tolist()) <= set(train.tolist()) and not is_gray[chosen].all()
    assert turned_gray(train, is_gray, 0.9, np.random.default_rng(0)).tolist() in ([7], [31])  # round(1.8) = 2, one kept
    assert turned_gray(train, is_gray, 0.0, np.random.default_rng(0)).tolist() == []
