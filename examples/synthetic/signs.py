"""Signs on a building's large walls: enamel plaques, painted shop signs and bill posters.

Each wall is divided into cells of SIGN_CELL metres (along the wall, up); a cell holds a sign
with a chance that falls with its height, chosen from a few lettered textures drawn once with
OpenCV. Whether a cell has one, which and where in the cell are random per cell and wall, so a
sign is a function of the surface point like the stone around it.
"""

from functools import lru_cache

import cv2
import numpy as np

from .materials import cell_noise, horizontal_coordinate

SIGN_CELL = (6.0, 4.0)  # metres along the wall and up
SIGN_CHANCE = (0.5, 0.3, 0.1)  # chance of a sign in the lowest cell, the next one, and any higher
LETTERING = ("MAIRIE", "CAFE DU COMMERCE", "PHARMACIE", "DEFENSE D'AFFICHER", "HOTEL DES POSTES", "BOULANGERIE",
             "RUE DE LA REPUBLIQUE", "ENTREE", "GRAND BAZAR", "TABAC", "ANNO 1887", "CHAUSSURES", "BANQUE",
             "NOUVEAUTES", "LOI DU 29 JUILLET 1881", "ECOLE DE GARCONS")
LINE_PIXELS = 64  # texture pixels of one line of lettering


@lru_cache(maxsize=1)
def sign_textures():
    """[(albedo [h, w, 3] in 0..1, width / height)]: one sign per lettering, in three styles."""
    textures = []
    for index, text in enumerate(LETTERING):
        style = index % 3
        font = (cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX, cv2.FONT_HERSHEY_COMPLEX)[index % 3]
        (text_width, _), _ = cv2.getTextSize(text, font, 1.6, 3)
        lines = 2 if style == 2 else 1  # posters: lettering over a picture
        height, width = LINE_PIXELS * lines + 24, text_width + 40
        paper, ink = ((210, 204, 190), (26, 30, 64)) if style != 1 else ((30, 28, 26), (216, 204, 158))
        image = np.empty((height, width, 3), np.uint8)  # drawn in 8 bits, as cv2.putText needs
        image[:] = paper
        cv2.rectangle(image, (4, 4), (width - 5, height - 5), ink, 3)
        cv2.putText(image, text, (20, 12 + LINE_PIXELS - 14), font, 1.6, ink, 3, cv2.LINE_AA)
        if lines == 2:
            cv2.rectangle(image, (20, LINE_PIXELS + 10), (width // 2, height - 16), ink, -1)
            cv2.circle(image, (3 * width // 4, LINE_PIXELS + 40), 22, ink, -1)
        textures.append((cv2.GaussianBlur(image.astype(np.float32) / 255, (0, 0), 1.0), width / height))
    return textures


def paint_signs(rgb, points, normals, wall_key):
    """rgb [num, 3] with the signs of the cells its points [num, 3] fall in; normals [num, 3],
    wall_key [num] (integer per wall and scene)."""
    along = horizontal_coordinate(points, normals)
    cell_along, cell_up = np.floor(along / SIGN_CELL[0]), np.floor(points[:, 2] / SIGN_CELL[1])
    cells = np.stack([cell_along, cell_up, wall_key], 1)
    chance = np.asarray(SIGN_CHANCE)[np.clip(cell_up, 0, 2).astype(int)]
    has_sign = (np.abs(normals[:, 2]) < 0.3) & (cell_up >= 0) & (cell_noise(cells) < chance)
    textures = sign_textures()
    which = np.minimum((cell_noise(cells + [0, 0, 1 << 20]) * len(textures)).astype(int), len(textures) - 1)
    shift_along, shift_up = cell_noise(cells + [0, 0, 2 << 20]) - 0.5, cell_noise(cells + [0, 0, 3 << 20]) - 0.5
    for index in np.unique(which[has_sign]):
        rows = np.flatnonzero(has_sign & (which == index))
        texture, aspect = textures[index]
        height = np.minimum(0.7 + 0.5 * cell_noise(cells[rows] + [0, 0, 4 << 20]), 0.9 * SIGN_CELL[0] / aspect)
        width = height * aspect
        center_along = (cell_along[rows] + 0.5) * SIGN_CELL[0] + (SIGN_CELL[0] - width) * 0.8 * shift_along[rows]
        center_up = cell_up[rows] * SIGN_CELL[1] + 2.2 + 1.2 * shift_up[rows]
        s = (along[rows] - center_along) / width + 0.5
        t = 0.5 - (points[rows, 2] - center_up) / height
        inside = (s >= 0) & (s < 1) & (t >= 0) & (t < 1)
        rgb[rows[inside]] = bilinear(texture, s[inside], t[inside])
    return rgb


def bilinear(texture, s, t):
    """texture [h, w, 3] at (s, t) [num] each in [0, 1) (s across, t down): [num, 3]."""
    height, width = texture.shape[:2]
    x, y = s * (width - 1), t * (height - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, width - 1), np.minimum(y0 + 1, height - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    top = texture[y0, x0] * (1 - fx) + texture[y0, x1] * fx
    bottom = texture[y1, x0] * (1 - fx) + texture[y1, x1] * fx
    return top * (1 - fy) + bottom * fy
