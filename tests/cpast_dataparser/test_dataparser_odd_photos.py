"""A workspace whose photos come in every odd form an archive holds loads end to end: names with
spaces and accents, 16-bit, palette and RGBA PNGs, CMYK and EXIF-rotated JPEGs, gray stored as
RGB, a sepia scan; gray flags are right and the loaded pixels are at the camera's size."""

import numpy as np
from PIL import Image

from colmap_scene import SceneSpec, make_dataset
from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.image_dataset import load_split_images
from synthetic_photos import gray_building_red_dome, gray_photo, sepia_print, stone_under_blue_sky

ODD_PHOTOS = {  # name -> (how it is written, is gray)
    "scan 16-bit é.png": ("gray16", True),
    "palette.png": ("palette", False),
    "alpha channel.png": ("rgba", False),
    "cmyk.jpg": ("cmyk", False),
    "exif rotated.jpg": ("exif", True),
    "gray as rgb.png": ("gray_rgb", True),
    "sepia scan.jpg": ("sepia", True),
}


def write_odd_photo(path, kind: str, seed: int) -> None:
    gray = gray_photo(seed)
    if kind == "gray16":
        Image.fromarray(gray.astype(np.uint16) * 257).save(path)
    elif kind == "palette":
        Image.fromarray(gray_building_red_dome(seed)).quantize(128).save(path)
    elif kind == "rgba":
        color = stone_under_blue_sky(seed)
        Image.fromarray(np.dstack([color, np.full(gray.shape, 200, np.uint8)])).save(path)
    elif kind == "cmyk":
        Image.fromarray(stone_under_blue_sky(seed)).convert("CMYK").save(path, quality=95)
    elif kind == "exif":  # stored as the camera sees it; the tag would turn it upright
        exif = Image.Exif()
        exif[0x0112] = 6
        Image.fromarray(gray).convert("RGB").save(path, exif=exif.tobytes(), quality=95)
    elif kind == "gray_rgb":
        Image.fromarray(np.repeat(gray[..., None], 3, axis=2)).save(path)
    elif kind == "sepia":
        Image.fromarray(sepia_print(seed)).save(path, quality=92)


def test_odd_photos_load_with_the_right_gray_flags(tmp_path):
    names = list(ODD_PHOTOS)
    # 80 x 60 cameras; the 320 x 240 photos are uniformly larger copies, which COLMAP allows.
    root, *_ = make_dataset(tmp_path / "archive é", SceneSpec(num_images=len(names), names=names))
    for seed, (name, (kind, _)) in enumerate(ODD_PHOTOS.items()):
        write_odd_photo(root / "images" / name, kind, seed)
    outputs = ColmapDataParserConfig(data=root, eval_every_n=0).setup().get_dataparser_outputs("train")
    assert [path.name for path in outputs.image_filenames] == names
    assert outputs.metadata[MetadataKey.IS_GRAY].tolist() == [is_gray for _, is_gray in ODD_PHOTOS.values()]
    for name, image in zip(names, load_split_images(outputs, "odd photos")):
        assert image.rgb.shape == (60, 80, 3) and image.rgb.dtype == np.uint8, name
        chroma = np.ptp(image.rgb.astype(int), axis=2).mean()
        if ODD_PHOTOS[name][1]:
            assert chroma == 0, name  # gray photos (sepia included) carry luminance only
        else:
            assert chroma > 5, name
        assert image.rgb.std() > 10, name  # real content, not a blank decode
