"""COLMAP dataparser for cpast: cameras, photos, masks, gray flags and points from a COLMAP dataset.

The config (`colmap_dataparser_config`) is torch-free; the parser itself is imported on setup()."""
