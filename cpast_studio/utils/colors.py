"""Colors shared by data loading, losses, pictures and evaluation (torch-free to import)."""

LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)
"""Rec. 709 luminance weights of (R, G, B), as the paper (its eq. 5)."""


def luminance(rgb):  # torch tensor [..., 3] -> [...]
    """The paper's g(C): what a gray photo records of the color C."""
    return (rgb * rgb.new_tensor(LUMINANCE_WEIGHTS)).sum(dim=-1)

COLORED_THRESHOLD = 0.1
"""L1 chromaticity distance from gray above which a ground-truth color counts as colored (mesh
evaluation). In sRGB, as photos and meshes store colors, the generated scenes' stone stays within
0.07 of gray; the chapel's green copper spire is 0.13 away and the theater's red dome 0.40."""
