"""Names of the entries of a training batch, written once."""


class BatchKey:
    IMAGE = "image"  # float [num_rays, 3] in [0, 1]; gray photos hold their luminance in all channels
    IS_GRAY = "is_gray"  # bool [num_rays]: the ray's photo carries no scene color
    IMAGE_INDEX = "image_index"  # long [num_rays]: index of the ray's photo in its split
