"""ADE20K's 150 classes (SceneParsing), in label order: label i of a segmentation map made by an
ADE20K model (mmsegmentation's DeepLabV3 in NeuralRecon-W's prepare_semantic_maps.py) is
CLASSES[i]. So person is 12, car 20, minibike 116, bicycle 127."""

from __future__ import annotations

from typing import List, Sequence

from cpast_studio.utils.errors import CpastUserError

CLASSES = (
    "wall", "building", "sky", "floor", "tree", "ceiling", "road", "bed", "windowpane", "grass", "cabinet",
    "sidewalk", "person", "earth", "door", "table", "mountain", "plant", "curtain", "chair", "car", "water",
    "painting", "sofa", "shelf", "house", "sea", "mirror", "rug", "field", "armchair", "seat", "fence", "desk",
    "rock", "wardrobe", "lamp", "bathtub", "railing", "cushion", "base", "box", "column", "signboard",
    "chest of drawers", "counter", "sand", "sink", "skyscraper", "fireplace", "refrigerator", "grandstand",
    "path", "stairs", "runway", "case", "pool table", "pillow", "screen door", "stairway", "river", "bridge",
    "bookcase", "blind", "coffee table", "toilet", "flower", "book", "hill", "bench", "countertop", "stove",
    "palm", "kitchen island", "computer", "swivel chair", "boat", "bar", "arcade machine", "hovel", "bus",
    "towel", "light", "truck", "tower", "chandelier", "awning", "streetlight", "booth", "television receiver",
    "airplane", "dirt track", "apparel", "pole", "land", "bannister", "escalator", "ottoman", "bottle",
    "buffet", "poster", "stage", "van", "ship", "fountain", "conveyer belt", "canopy", "washer", "plaything",
    "swimming pool", "stool", "barrel", "basket", "waterfall", "tent", "bag", "minibike", "cradle", "oven",
    "ball", "food", "step", "tank", "trade name", "microwave", "pot", "animal", "bicycle", "lake",
    "dishwasher", "screen", "blanket", "sculpture", "hood", "sconce", "vase", "traffic light", "tray",
    "ashcan", "fan", "pier", "crt screen", "plate", "monitor", "bulletin board", "shower", "radiator", "glass",
    "clock", "flag",
)


def label_ids(names: Sequence[str], source: str) -> List[int]:
    """The ADE20K label of each class name (case and spaces around it ignored)."""
    ids = []
    for name in names:
        key = name.strip().lower()
        if key not in CLASSES:
            raise CpastUserError(f"{source}: mask_labels: {name!r} is not an ADE20K class (e.g. person, car, bicycle, minibike)")
        ids.append(CLASSES.index(key))
    return ids
